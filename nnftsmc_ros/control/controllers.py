"""
The six control laws: TSMC, NTSMC, RBF-SMC, NNFTSMC, DDPG-NNFTSMC, TDE-NNFTSMC, for n joints.

One interface for all (:class:`ControlLaw`)::

    law = make_law('nnftsmc', nominal, dt)
    tau = law.compute(t, q, dq, qd, dqd, ddqd)   # tuple of n torques, N m
    law.s, law.diagnostics()                     # sliding variables (n) and the rest

Errors follow eq. 4-5: e1 = q - q_d (rad), e2 = dq - dq_d (rad/s), per joint.  Every law
uses only the nominal model (eq. 2): its sliding surfaces and reaching terms are per joint
(elementwise), and the joints are coupled only through the nominal inverse dynamics

    tau = bias~(q, dq) + M~(q) v - kd s   (+ the law's own per-joint terms),

v the law's per-joint acceleration command.  ``nominal`` is either a
:class:`~nnftsmc_ros.arm.robot_model.RobotModel` (any arm: ``mass_matrix``, ``bias``; for
URDF arms bias~ = C0 dq + G0) or the paper arm's closed-form :class:`.dynamics.NominalModel`
(``terms``: M~ and C~ dq of eq. 28-29, bias~ = C~ dq, gravity left in D).  The closed form is
the paper arm's specialised fast path (:func:`model_torque`, kept because its measured
ticks/s are needed, doc/n_joints.md); both give the same torque to rounding.

The per-joint arithmetic (:func:`tsmc_joint`, :func:`ntsmc_joint`, :func:`rbf_joint`,
:func:`nnftsmc_joint`) is written once with an ``ops`` namespace (see :mod:`.dynamics`): it
runs on floats (one arm per tick, a loop over the joints) and on numpy arrays (many arms at
once, :func:`nnftsmc_batch` and :func:`nnftsmc_arrays`).

Gains: every gain is one number (all joints) or a list of n numbers (one per joint;
:func:`validate_gains`), except the RBF network's structure (:data:`SHARED_GAINS`).  Defaults:
:data:`DEFAULT_GAINS` for the paper's arm, :data:`ROBOT_GAINS` on top for the URDF arms
(:func:`default_gains`).

Table 3 readings (the extracted table lists more symbols than values; see the README's
"Deviations from the paper"):

- NNFTSMC / DDPG-NNFTSMC: alpha = beta = 10, gamma = 25/11, eta = 21/11, kd = 160,
  Lambda = 2, epsilon = 0.1.
- TSMC (alpha, beta, gamma, delta, phi) = (0.75, 0.9, 1.2, -0.1, 160), read into the standard
  form of Man, Paplinski & Wu (1994), s = e2 + beta sig(e1)^(q/p): q/p = alpha = 0.75,
  beta = 0.9, switching gain gamma = 1.2 rad/s^2, kd = phi = 160; delta has no counterpart.
- NTSMC (alpha, beta, gamma, delta, phi, epsilon, mu) = (0.75, 0.9, 1.1, 0.1, 160, 22/11,
  25/11), read into Feng, Yu & Man (2002), s = e1 + (1/beta) sig(e2)^(p/q): beta = 0.9,
  p/q = gamma = 1.1, switching gain epsilon = 22/11 = 2 rad/s^2, kd = phi = 160; alpha,
  delta and mu have no counterpart.
- RBF-SMC: Liu's adaptive RBF sliding mode controller (s = e2 + Lambda e1, Gaussian RBF
  network f^ = W^T h(x) over x = [e1, e2, q_d, dq_d, ddq_d] (5 n inputs), adaptive law
  dW/dt = -Gamma h s^T, robust term): Lambda = epsilon = 5, Gamma = mu = 10, robust gain =
  phi = 0.1, with Liu's 7 nodes, centres in [-1.5, 1.5] and width 10, and Kv = 50 N m s/rad
  (not in Table 3).
"""

import math
import numbers
from operator import mul, sub
import struct
import time

import numpy as np

from .saturation import check_saturation, limit_torque
from ..arm.dynamics import ARRAY_OPS, SCALAR_OPS
from ..arm.limits import parse_torque_limit
from ..learning.compensator import tde_estimate, tde_estimate_joints

LAW_NAMES = ('tsmc', 'ntsmc', 'rbf_smc', 'nnftsmc', 'ddpg_nnftsmc', 'tde_nnftsmc')

#: The blocks of the signal vector handed to a DDPG-NNFTSMC compensator each tick, in order;
#: each block holds one value per joint (:func:`signal_names`).
SIGNAL_BLOCKS = ('q', 'dq', 'qd', 'dqd', 'ddqd', 'e1_', 'e2_', 's', 'tau_prev', 'tau_base')


def signal_names(n):
    """
    Return the names of the signal vector of an n-joint arm: 10 blocks of n (joints 1..n).

    For n = 2 this is the paper arm's layout ``q1, q2, dq1, dq2, ..., tau_base2``
    (:data:`SIGNAL_NAMES`, which the shipped checkpoint's compensator reads).
    """
    return tuple(f'{block}{j + 1}' for block in SIGNAL_BLOCKS for j in range(n))


#: Layout of the signal vector of the paper's two-joint arm.
SIGNAL_NAMES = signal_names(2)

#: Default gains per law (config/controller.yaml mirrors these; a test checks it).
DEFAULT_GAINS = {
    'tsmc': {'beta': 0.9, 'q_over_p': 0.75, 'switching_gain': 1.2, 'kd': 160.0,
             'e1_floor': 1e-3},
    'ntsmc': {'beta': 0.9, 'p_over_q': 1.1, 'switching_gain': 22.0 / 11.0, 'kd': 160.0},
    'rbf_smc': {'lambda': 5.0, 'adaptation_gain': 10.0, 'robust_gain': 0.1, 'kv': 50.0,
                'nodes': 7, 'center_range': 1.5, 'width': 10.0},
    'nnftsmc': {'alpha': 10.0, 'beta': 10.0, 'gamma': 25.0 / 11.0, 'eta': 21.0 / 11.0,
                'kd': 160.0, 'Lambda': 2.0, 'epsilon': 0.1, 'switching_boundary': 0.0,
                'e2_boundary': 0.0},
    'ddpg_nnftsmc': {'alpha': 10.0, 'beta': 10.0, 'gamma': 25.0 / 11.0, 'eta': 21.0 / 11.0,
                     'kd': 160.0, 'Lambda': 0.0, 'epsilon': 0.0, 'switching_boundary': 0.0,
                     # Boundary layer on sig(e2)^(2-eta) (rad/s), a documented deviation: the
                     # learned compensator is trained with it (doc/ddpg.md).
                     'e2_boundary': 0.05},
}

# Constraints per gain: (lower bound, lower bound inclusive?, upper bound exclusive or None).
_RULES = {
    'beta': (0.0, False, None), 'q_over_p': (0.0, False, 1.0), 'p_over_q': (1.0, False, 2.0),
    'switching_gain': (0.0, True, None), 'kd': (0.0, True, None), 'e1_floor': (0.0, False, None),
    'lambda': (0.0, False, None), 'adaptation_gain': (0.0, True, None),
    'robust_gain': (0.0, True, None), 'kv': (0.0, True, None), 'nodes': (1.0, True, None),
    'center_range': (0.0, False, None), 'width': (0.0, False, None),
    'alpha': (0.0, False, None), 'gamma': (1.0, False, None), 'eta': (1.0, False, 2.0),
    'Lambda': (0.0, True, None), 'epsilon': (0.0, True, None),
    'switching_boundary': (0.0, True, None), 'e2_boundary': (0.0, True, None),
}


#: Stability bounds per law and gain, {gain: (lowest, highest)} (inclusive; None: no bound),
#: on top of ``_RULES``.  Measured with ``python -m nnftsmc_ros.control.gain_sweep --check
#: test/data/unseen/*.yaml`` (headless, dt = 1 ms, one gain varied, the others at their
#: defaults; doc/ros_graph.md "Gain bounds"): each bound is the "nice" value nearest to 0.8 x
#: the first unstable value on the default scenario (1.25 x below the default) that is stable
#: on the default and all six unseen scenarios; stable = every tick finite, |e1| < 2 pi rad,
#: |tau| < 1e4 N m (the controller's default ``fault_torque``).  Two are not stability edges:
#: ``rbf_smc.nodes`` <= 200 keeps one tick at p99 ~95 us (7 nodes: 28 us; 1e6 nodes: 78 ms),
#: and ``gamma`` <= 10 keeps |e1|^gamma (eq. 11) finite for every admissible state
#: (|e1| <= 1e3 rad: 1e30; the shipped scenarios are stable up to gamma = 1000 only because
#: their |e1| stays below 1 rad).
GAIN_BOUNDS = {
    'tsmc': {'beta': (None, 30.0), 'switching_gain': (None, 250.0), 'kd': (None, 200.0)},
    'ntsmc': {'beta': (0.8, 300.0), 'switching_gain': (None, 250.0), 'kd': (None, 160.0)},
    'rbf_smc': {'lambda': (None, 150.0), 'adaptation_gain': (None, 30000.0),
                'robust_gain': (None, 6000.0), 'kv': (None, 200.0), 'nodes': (None, 200)},
    'nnftsmc': {'alpha': (0.02, None), 'beta': (1.0, 500.0), 'gamma': (None, 10.0),
                'kd': (None, 1000.0), 'Lambda': (None, 250.0), 'epsilon': (None, 250.0)},
    'ddpg_nnftsmc': {'alpha': (0.02, None), 'beta': (3.0, 500.0), 'gamma': (None, 10.0),
                     'kd': (None, 800.0), 'Lambda': (None, 250.0), 'epsilon': (None, 250.0)},
}
#: Bounds on sums of gains that act as one (eq. 12's switching gain Lambda + epsilon): the
#: largest sums measured stable above (nnftsmc: epsilon = 250 with Lambda = 2).
GAIN_SUM_BOUNDS = {'nnftsmc': ((('Lambda', 'epsilon'), 252.0),),
                   'ddpg_nnftsmc': ((('Lambda', 'epsilon'), 250.0),)}


#: Gains that describe the RBF network as a whole: one number, never a list per joint.
SHARED_GAINS = ('nodes', 'center_range', 'width')


def _is_list(value):
    """Return whether a gain value is a per-joint list (list, tuple, array; not a string)."""
    return (not isinstance(value, (str, bytes, dict)) and hasattr(value, '__len__')
            and hasattr(value, '__iter__'))


def _check_gain(law, label, key, value, upper):
    """Return one gain value as a float, or raise ValueError naming ``law.label``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f'{law}.{label} must be a number, got {value!r}')
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f'{law}.{label} must be finite, got {value!r}')
    low, inclusive, high = _RULES[key]
    if value < low or (value == low and not inclusive) or (high is not None and value >= high):
        bound = f'{"[" if inclusive else "("}{low}, {high if high is not None else "inf"})'
        raise ValueError(f'{law}.{label} = {value} is outside {bound}')
    lo, hi = upper.get(key, (None, None))
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ValueError(f'{law}.{label} = {value:g} is outside '
                         f'[{lo if lo is not None else 0:g}, '
                         f'{hi if hi is not None else math.inf:g}], the range measured to '
                         'keep the loop stable (doc/ros_graph.md, "Gain bounds")')
    if key == 'nodes' and value != math.floor(value):
        raise ValueError(f'{law}.{label} must be a whole number, got {value!r}')
    return value


def _check_length(law, key, values, n):
    """Raise a one-line ValueError unless a per-joint list has n entries (n None: any > 0)."""
    if (n is not None and len(values) != n) or not values:
        want = f'{n}' if n is not None else 'one or more'
        raise ValueError(f'{law}.{key}: expected one number or a list of {want} numbers (one '
                         f'per joint), got {len(values)}')


def validate_gains(law, gains=None, bounds=None, n=None, defaults=None):
    """
    Return the law's full gain dict with ``gains`` applied, or raise ValueError.

    Each gain is one number (every joint) or a list of ``n`` numbers (one per joint; n None:
    any length, checked when the law is built), except :data:`SHARED_GAINS`.  Unknown laws or
    keys, non-numbers, non-finite values and values outside the law's admissible range (e.g.
    1 < eta < 2 for eq. 11) are refused with the reason, per joint, and so are values outside
    the stability bounds ``bounds`` ({gain: (lowest, highest)}, default :data:`GAIN_BOUNDS`
    ``[law]`` and :data:`GAIN_SUM_BOUNDS`, per joint; e.g. ``nnftsmc.kd`` <= 1000,
    ``rbf_smc.nodes`` <= 200), and a list whose length is not n.  ``nodes`` must be a whole
    number.  ``defaults``: the law's defaults (default :data:`DEFAULT_GAINS` ``[law]``, the
    paper arm's; :func:`default_gains` for another arm).  Lists come back as lists of floats.
    """
    upper = GAIN_BOUNDS.get(law, {}) if bounds is None else bounds
    if law not in DEFAULT_GAINS:
        raise ValueError(f'unknown control law {law!r}; expected one of {", ".join(LAW_NAMES)}')
    merged = dict(DEFAULT_GAINS[law] if defaults is None else defaults)
    for key, value in (gains or {}).items():
        if key not in merged:
            raise ValueError(f'{law} has no gain {key!r}; known: {", ".join(sorted(merged))}')
        if not _is_list(value):
            merged[key] = _check_gain(law, key, key, value, upper)
            continue
        if key in SHARED_GAINS:
            raise ValueError(f'{law}.{key} is one number for all joints, got a list {value!r}')
        values = list(value)
        _check_length(law, key, values, n)
        merged[key] = [_check_gain(law, f'{key}[{j}]', key, v, upper)
                       for j, v in enumerate(values)]
    lengths = {}
    for key, value in merged.items():
        if _is_list(value):
            _check_length(law, key, list(value), n)
            lengths[key] = len(value)
    if len(set(lengths.values())) > 1:
        raise ValueError(f'{law}: per-joint gain lists of different lengths '
                         f'{dict(sorted(lengths.items()))}')
    for keys, most in (GAIN_SUM_BOUNDS.get(law, ()) if bounds is None else ()):
        width = max((len(merged[k]) for k in keys if _is_list(merged[k])), default=0)
        for j in range(max(width, 1)):
            total = sum(merged[k][j] if _is_list(merged[k]) else merged[k] for k in keys)
            if total > most:
                where = f' (joint {j + 1})' if width else ''
                raise ValueError(f'{law}: {" + ".join(keys)} = {total:g}{where} is above '
                                 f'{most:g}, the range measured to keep the loop stable '
                                 '(doc/ros_graph.md)')
    if law == 'rbf_smc':
        merged['nodes'] = int(merged['nodes'])
    return merged


def joint_gains(gains, n):
    """Return a validated gain dict as n dicts of floats, one per joint (lists split)."""
    return [{key: (value[j] if _is_list(value) else value) for key, value in gains.items()}
            for j in range(n)]


def default_gains(law, robot=None):
    """
    Return the default gains of ``law`` on the arm named ``robot`` (None: the paper's arm).

    :data:`DEFAULT_GAINS` with the arm's :data:`ROBOT_GAINS` entry on top; a URDF arm
    without an entry of its own (Panda too) gets the ``'urdf'`` entry (doc/n_joints.md).
    """
    merged = dict(DEFAULT_GAINS[law])
    if robot is not None and robot != 'paper_arm':
        merged.update(ROBOT_GAINS.get(robot, ROBOT_GAINS['urdf']).get(law, {}))
    return merged


def sig(x, a, ops=SCALAR_OPS):
    """
    Return |x|^a sgn(x), the sig function of eq. 9.

    Where |x|^a overflows a float (e.g. |x| = 1e140, a = 25/11) the result is +-inf, not an
    OverflowError: the torque then comes out non-finite and the caller's check (the
    controller's fault latch, the headless loop's divergence stop) takes over.
    """
    try:
        return ops.copysign(abs(x) ** a, x)
    except OverflowError:
        return ops.copysign(math.inf, x)


def sig_bl(x, a, phi, ops=SCALAR_OPS):
    """
    Return sig(x)^a with a linear boundary layer of half-width phi (phi = 0: eq. 9 itself).

    For |x| < phi the result is x phi^(a-1), continuous at |x| = phi; it removes the infinite
    slope of sig(x)^a at 0 for a < 1.
    """
    if phi <= 0.0:
        return sig(x, a, ops)
    return sig(x, a, ops) * ops.minimum(1.0, (abs(x) / phi) ** (1.0 - a))


def sat(x, phi, ops=SCALAR_OPS):
    """Return sgn(x) for phi = 0, else the saturation clip(x / phi, -1, 1)."""
    if phi <= 0.0:
        return ops.sgn(x)
    return ops.maximum(-1.0, ops.minimum(1.0, x / phi))


# --- Per-joint kernels: floats (one joint of one arm) or arrays (one joint of many arms). ---

def tsmc_joint(g, e1, e2, ddqd, ops=SCALAR_OPS):
    """
    Return (s, v) of TSMC for one joint: s = e2 + beta sig(e1)^(q/p) and the command.

    v = ddq_d - beta (q/p) max(|e1|, e1_floor)^(q/p-1) e2 - K sgn(s), rad/s^2.
    """
    beta, r = g['beta'], g['q_over_p']
    s = e2 + beta * sig(e1, r, ops)
    v = (ddqd - beta * r * ops.maximum(abs(e1), g['e1_floor']) ** (r - 1.0) * e2
         - g['switching_gain'] * ops.sgn(s))
    return s, v


def ntsmc_joint(g, e1, e2, ddqd, ops=SCALAR_OPS):
    """
    Return (s, v) of NTSMC for one joint: s = e1 + (1/beta) sig(e2)^(p/q) (eq. 10).

    v = ddq_d - beta (q/p) sig(e2)^(2-p/q) - K sgn(s), rad/s^2.
    """
    beta, r = g['beta'], g['p_over_q']
    s = e1 + sig(e2, r, ops) / beta
    v = ddqd - (beta / r) * sig(e2, 2.0 - r, ops) - g['switching_gain'] * ops.sgn(s)
    return s, v


def rbf_joint(g, e1, e2, ddqd, ops=SCALAR_OPS):
    """Return (s, v) of RBF-SMC for one joint: s = e2 + Lambda e1, v = ddq_d - Lambda e2."""
    lam = g['lambda']
    return e2 + lam * e1, ddqd - lam * e2


def nnftsmc_joint(g, e1, e2, ddqd, ops=SCALAR_OPS):
    """
    Return (s, v) of NNFTSMC for one joint (eq. 11, corrected eq. 12).

    s = e1 + (1/alpha) sig(e1)^gamma + (1/beta) sig(e2)^eta                         (eq. 11)
    v = ddq_d - (beta/eta) sig(e2)^(2-eta) (1 + (gamma/alpha)|e1|^(gamma-1))
        - (Lambda + epsilon) sgn(s)                                                   (eq. 12)

    without the printed stand-alone (gamma/alpha) sig(e1)^(gamma-1) term, which eq. 13 does
    not use; the torque is then bias~ + M~ v - kd s.  Optional deviations:
    ``switching_boundary`` replaces sgn(s) by sat(s/phi), and ``e2_boundary`` puts a linear
    boundary layer on sig(e2)^(2-eta).
    """
    alpha, beta, gamma, eta = g['alpha'], g['beta'], g['gamma'], g['eta']
    k_sw = g['Lambda'] + g['epsilon']
    s = e1 + sig(e1, gamma, ops) / alpha + sig(e2, eta, ops) / beta
    v = ddqd - (beta / eta) * sig_bl(e2, 2.0 - eta, g['e2_boundary'], ops) * (
        1.0 + (gamma / alpha) * abs(e1) ** (gamma - 1.0))
    if k_sw > 0.0:
        v = v - k_sw * sat(s, g['switching_boundary'], ops)
    return s, v


# --- The coupling through the nominal model (eq. 2). ---

def coupling(nominal):
    """
    Return f(q, dq, v) = bias~(q, dq) + M~(q) v per joint, N m (a tuple of n floats).

    ``nominal`` with ``terms`` is the paper arm's closed form (eq. 28-29, the specialised
    fast path: plain float arithmetic, no numpy); otherwise a
    :class:`~nnftsmc_ros.arm.robot_model.RobotModel` (``mass_matrix``, ``bias``).
    """
    terms = getattr(nominal, 'terms', None)
    if terms is not None:
        def closed_form(q, dq, v):
            m11, m12, m22, cd1, cd2 = terms(q[1], dq[0], dq[1])
            return cd1 + m11 * v[0] + m12 * v[1], cd2 + m12 * v[0] + m22 * v[1]
        return closed_form
    terms = nominal.mass_and_bias

    def general(q, dq, v):
        mass, bias = terms(q, dq)
        return tuple([b + m for b, m in zip(bias.tolist(), mass.dot(v).tolist())])
    return general


def state_terms(nominal):
    """
    Return f(state) = (M~, bias~) of a state array (2 n,), q then dq.

    The model's own ``state_terms`` (a URDF model: remembered, no conversion) or its
    ``mass_and_bias``.
    """
    terms = getattr(nominal, 'state_terms', None)
    if terms is not None:
        return terms
    n = model_joints(nominal)
    return lambda state: nominal.mass_and_bias(state[:n], state[n:])


def model_torque(nominal, q, dq, v):
    """Return bias~(q, dq) + M~(q) v per joint, N m (:func:`coupling`)."""
    return coupling(nominal)(q, dq, v)


def model_joints(nominal):
    """Return the number of joints of a nominal model (the paper's closed form: 2)."""
    return int(getattr(nominal, 'n', 2))


def model_name(nominal):
    """Return the arm's name of a nominal model ('paper_arm' for the closed form)."""
    return getattr(nominal, 'name', 'paper_arm')


def nnftsmc_kernel(g, nominal, q2, dq1, dq2, e11, e12, e21, e22, ddqd1, ddqd2,
                   ops=SCALAR_OPS):
    """
    Return (tau1, tau2, s1, s2) of the NNFTSMC law on the paper's arm (closed form, eq. 28-29).

    :func:`nnftsmc_joint` per joint, coupled by the closed-form M~, C~ dq; floats or arrays
    of many arms (``ops``); ``g`` holds numbers (a list gain: :func:`joint_gains` first).
    """
    s1, v1 = nnftsmc_joint(g, e11, e21, ddqd1, ops)
    s2, v2 = nnftsmc_joint(g, e12, e22, ddqd2, ops)
    m11, m12, m22, cd1, cd2 = nominal.terms(q2, dq1, dq2, ops)
    kd = g['kd']
    return (cd1 + m11 * v1 + m12 * v2 - kd * s1, cd2 + m12 * v1 + m22 * v2 - kd * s2, s1, s2)


def nnftsmc_arrays(gains, mass, bias, e1, e2, ddqd):
    """
    Return (tau, s) of NNFTSMC for arrays (..., n): one arm or a batch of arms, any n.

    ``mass`` (..., n, n) and ``bias`` (..., n) are M~(q) and bias~(q, dq) of each arm (eq. 2),
    ``e1``, ``e2``, ``ddqd`` the errors (eq. 4-5) and the reference acceleration; ``gains`` a
    validated gain dict (numbers or lists of n).  tau = bias + M v - kd s, N m.
    """
    e1, e2, ddqd = (np.asarray(a, dtype=float) for a in (e1, e2, ddqd))
    n = e1.shape[-1]
    per_joint = joint_gains(gains, n)
    s = np.empty_like(e1)
    v = np.empty_like(e1)
    for j, g in enumerate(per_joint):
        s[..., j], v[..., j] = nnftsmc_joint(g, e1[..., j], e2[..., j], ddqd[..., j], ARRAY_OPS)
    kd = np.array([g['kd'] for g in per_joint])
    tau = np.asarray(bias) + np.einsum('...ij,...j->...i', np.asarray(mass), v) - kd * s
    return tau, s


def parse_joint_limit(value, n, field='torque_limit'):
    """
    Return a torque limit per joint (a tuple of n floats, N m) or None (no limit).

    A number (all joints) or a list of n; the bounds of :func:`.limits.parse_torque_limit`.
    """
    if value is None:
        return None
    if _is_list(value):
        values = [float(v) if isinstance(v, np.floating) else v for v in value]
        if len(values) != n:
            raise ValueError(f'{field}: expected a number or a list of {n} numbers (one per '
                             f'joint), got {len(values)}')
        return tuple(parse_torque_limit(v, f'{field}[{j}]')[0] for j, v in enumerate(values))
    return parse_torque_limit(value, field)[:1] * n


class ControlLaw:
    """
    Base class: state, reference and time in, torque out (N m), diagnostics kept.

    The arrays in and out (q, dq, references, torques, ``s``) have one entry per joint, in
    the model's joint order.  Subclasses give :attr:`joint_law` (s, v of one joint) and add
    their own terms in :meth:`compute`.

    Parameters
    ----------
    nominal : RobotModel or NominalModel
        The nominal model (eq. 2): M~, bias~ of any arm, or the paper arm's closed form.
    dt : float
        Control period, s (used by adaptive laws).
    gains : dict or None
        Overrides of the arm's defaults (:func:`default_gains`); each a number or a list of
        n, validated by :func:`validate_gains`.

    """

    name = ''
    joint_law = None
    _torque_limit = _neg_limit = _limit_arrays = None
    _base_kernel = None  # kernels.base_torque's machine code, bound at the first tick

    @property
    def torque_limit(self):
        """
        Return the plant's torque limit per joint that the law assumes (a tuple, N m), or None.

        None: unknown, no limit; set by :func:`make_law`.  Laws with a time-delay estimate
        use it (see :class:`AppliedTorque`).
        """
        return self._torque_limit

    @torque_limit.setter
    def torque_limit(self, value):
        self._torque_limit = parse_joint_limit(value, self.n)
        self._neg_limit = None if value is None else tuple(-v for v in self._torque_limit)
        self._limit_arrays = np.zeros((2, self.n)) if value is None else np.array(
            [self._neg_limit, self._torque_limit], dtype=np.float64)

    def __init__(self, nominal, dt, gains=None):
        """Validate the gains and reset the law's state."""
        self.nominal = nominal
        self.n = model_joints(nominal)
        self._limit_arrays = np.zeros((2, self.n))  # lower, upper; no limit (make_law sets it)
        self._couple = coupling(nominal)
        self._closed_form = getattr(nominal, 'terms', None) is not None
        self._signals = np.zeros(len(SIGNAL_BLOCKS) * self.n)
        self._kernels = None
        if not self._closed_form and type(self).joint_law is nnftsmc_joint:
            from . import kernels  # numba: URDF arms only (the paper arm never loads it)
            kernels.ensure_warm('law', 'reference')  # the controller's first tick samples it
            self._kernels, self._terms = kernels, state_terms(nominal)
            self._v = np.empty(self.n)
            # q .. ddq_d into the signal vector's buffer: the floats' bytes, no array made
            # (half the cost of the slice assignment: doc/speed.md, "Fourth pass").
            self._pack_state = struct.Struct(f'{5 * self.n}d').pack_into
            self._pack_joints = struct.Struct(f'{self.n}d').pack_into
        self.dt = float(dt)
        self.defaults = default_gains(self.name, model_name(nominal))
        self.set_gains(gains)
        if self._kernels is not None:  # the machine code itself (kernels.entry_point)
            self._surfaces = self._kernels.entry_point(
                self._kernels.nnftsmc_surfaces, self._signals, self._gain_array, self._v)
            self._state_views = (self._signals[:self.n], self._signals[self.n:2 * self.n])
        self.reset()

    @property
    def gains(self):
        """Return the full gain dict (numbers or lists of n); see :meth:`set_gains`."""
        return self._gains

    @gains.setter
    def gains(self, value):
        # Assigning checks the admissible ranges and the lengths, not the stability bounds:
        # the caller has (the node's plan_changes); a test drives a law beyond them.
        self.set_gains(value, bounds={})

    def set_gains(self, gains, bounds=None):
        """
        Validate ``gains`` (:func:`validate_gains` with ``bounds``) and use them from now on.

        ``bounds`` None: the measured stability bounds; ``{}``: none (the gain sweep's way to
        measure them).  The law's state is kept (see :meth:`reset`).
        """
        self._gains = validate_gains(self.name, gains, bounds, self.n, self.defaults)
        self._joint = joint_gains(self._gains, self.n)
        self._kd = tuple(g.get('kd', 0.0) for g in self._joint)
        if self._kernels is not None:
            self._gain_array = self._kernels.nnftsmc_gain_array(self._joint)
        self._derive()

    def _derive(self):
        """Precompute what the law needs from its gains (subclasses)."""

    def reset(self):
        """Forget any internal state (adaptive weights, previous torque)."""
        self.s = (0.0,) * self.n

    def surfaces(self, q, dq, qd, dqd, ddqd):
        """Return (e1, e2, s, v) per joint (lists of floats) from :attr:`joint_law`."""
        law = type(self).joint_law
        e1, e2, s, v = [], [], [], []
        for j, g in enumerate(self._joint):
            a, b = q[j] - qd[j], dq[j] - dqd[j]
            s_j, v_j = law(g, a, b, ddqd[j])
            e1.append(a)
            e2.append(b)
            s.append(s_j)
            v.append(v_j)
        return e1, e2, tuple(s), v

    def compiled_surfaces(self, q, dq, qd, dqd, ddqd, terms=None):
        """
        Return (signal vector, (M~, bias~), M~ v): e1, e2, s filled in, eq. 12's v multiplied.

        The NNFTSMC family on a URDF arm: ``kernels.nnftsmc_surfaces`` (eq. 4-5, 11-12 per
        joint, compiled), the nominal terms of the state (``terms(q, dq)`` of two views of
        the signal vector, e.g. ``UrdfModel.terms_of``; default ``state_terms`` of the state:
        remembered) and numpy's M~ v (OpenBLAS's sums: the floats of :func:`coupling`).
        """
        x, v, n = self._signals, self._v, self.n
        try:
            self._pack_state(x, 0, *q, *dq, *qd, *dqd, *ddqd)
        except struct.error:  # not 5 n numbers: numpy's error, as before
            x[:5 * n] = (*q, *dq, *qd, *dqd, *ddqd)
        self._surfaces(x, self._gain_array, v)
        terms = self._terms(x[:2 * n]) if terms is None else terms(*self._state_views)
        return x, terms, terms[0].dot(v)

    def compiled_base(self, q, dq, qd, dqd, ddqd):
        """
        Return the signal vector (:func:`signal_names`) with e1, e2, s and tau_base filled in.

        :meth:`compiled_surfaces`, then ``kernels.base_torque``: tau_base = bias~ + M~ v - kd
        s, N m (the floats of :meth:`surfaces` and :func:`coupling`); sets :attr:`s`.  The
        tau_prev block is left as it was.
        """
        x, terms, mv = self.compiled_surfaces(q, dq, qd, dqd, ddqd)
        return self._base_from(x, terms[1], mv)

    def _base_from(self, x, bias, mv):
        """Write tau_base into x (``kernels.base_torque``), set :attr:`s`; return x."""
        base = self._base_kernel
        if base is None:  # the nominal terms' types are pinocchio's (kernels.entry_point)
            base = self._base_kernel = self._kernels.entry_point(
                self._kernels.base_torque, x, bias, mv, self._gain_array)
        base(x, bias, mv, self._gain_array)
        self.s = tuple(x[7 * self.n:8 * self.n].tolist())
        return x

    def compute(self, t, q, dq, qd, dqd, ddqd):
        """Return the torque per joint (a tuple, N m): bias~ + M~ v - kd s."""
        if self._kernels is not None:
            return tuple(self.compiled_base(q, dq, qd, dqd, ddqd)[9 * self.n:].tolist())
        _, _, s, v = self.surfaces(q, dq, qd, dqd, ddqd)
        self.s = s
        u = self._couple(q, dq, v)
        return tuple(map(sub, u, map(mul, self._kd, s)))

    def diagnostics(self):
        """Return a dict of the law's last internal signals (at least ``s``)."""
        return {'s': self.s}


class TSMC(ControlLaw):
    """
    Terminal sliding mode control (Man, Paplinski & Wu 1994; the paper's ref. 5).

    Per joint s = e2 + beta sig(e1)^(q/p), 0 < q/p < 1;  ds/dt = de2 + beta (q/p)|e1|^(q/p-1)
    e2, so tau = bias~ + M~ [ddq_d - beta (q/p) |e1|^(q/p-1) e2 - K sgn(s)] - kd s
    (:func:`tsmc_joint`).  The factor |e1|^(q/p-1) is TSMC's singularity at e1 = 0: |e1| is
    floored at ``e1_floor``.
    """

    name = 'tsmc'
    joint_law = staticmethod(tsmc_joint)


class NTSMC(ControlLaw):
    """
    Nonsingular terminal sliding mode control (Feng, Yu & Man 2002; the paper's eq. 10).

    Per joint s = e1 + (1/beta) sig(e2)^(p/q), 1 < p/q < 2, and
    tau = bias~ + M~ [ddq_d - beta (q/p) sig(e2)^(2-p/q) - K sgn(s)] - kd s
    (:func:`ntsmc_joint`).
    """

    name = 'ntsmc'
    joint_law = staticmethod(ntsmc_joint)


class RBFSMC(ControlLaw):
    """
    Liu's adaptive RBF network sliding mode controller (the paper's refs. 5, 19).

    Per joint s = e2 + Lambda e1;  the unknown part f = G + F + tau_d + model error (for the
    paper's arm; the rest of D for a URDF arm) is approximated by a Gaussian RBF network
    f^ = W^T h(x), x = [e1, e2, q_d, dq_d, ddq_d] (5 n inputs, block by block),
    h_i = exp(-||x - c_i||^2 / (2 b^2)), W (nodes, n), with the adaptive law
    dW/dt = -Gamma h s^T (Euler at dt), and

    tau = bias~ + M~ (ddq_d - Lambda e2) + f^ - Kv s - k_r sgn(s).
    """

    name = 'rbf_smc'
    joint_law = staticmethod(rbf_joint)

    def _derive(self):
        """Keep Gamma dt and (Kv, k_r) per joint."""
        g = self._gains
        adapt = g['adaptation_gain']
        self._adapt = (adapt * self.dt if not _is_list(adapt) else
                       np.asarray(adapt, dtype=float) * self.dt)
        self._kv_kr = tuple((j['kv'], j['robust_gain']) for j in self._joint)

    def reset(self):
        """Zero the RBF weights."""
        super().reset()
        g = self.gains
        nodes, n = g['nodes'], self.n
        self.centers = np.tile(
            np.linspace(-g['center_range'], g['center_range'], nodes)[:, None], (1, 5 * n))
        self.inv_2b2 = 1.0 / (2.0 * g['width'] ** 2)
        self.W = np.zeros((nodes, n))
        self.f_hat = (0.0,) * n

    def compute(self, t, q, dq, qd, dqd, ddqd):
        """Return the RBF-SMC torque per joint, N m, and adapt the weights."""
        e1, e2, s, v = self.surfaces(q, dq, qd, dqd, ddqd)
        x = np.array((*e1, *e2, *qd, *dqd, *ddqd))
        d = self.centers - x
        h = np.exp(-np.einsum('ij,ij->i', d, d) * self.inv_2b2)
        f = (self.W.T @ h).tolist()
        if _is_list(self._adapt):
            self.W -= np.outer(h, s) * self._adapt
        else:
            self.W -= self._adapt * np.outer(h, s)
        u = self._couple(q, dq, v)
        sg = SCALAR_OPS.sgn
        self.s = s
        self.f_hat = tuple(f)
        return tuple([u_j + f_j - kv * s_j - kr * sg(s_j)
                      for u_j, f_j, (kv, kr), s_j in zip(u, f, self._kv_kr, s)])

    def diagnostics(self):
        """Return s, the network output f^ (N m) and the weight norm."""
        return {'s': self.s, 'f_hat': self.f_hat, 'weight_norm': float(np.linalg.norm(self.W))}


class NNFTSMC(ControlLaw):
    """The paper's nonlinear nonsingular fast terminal SMC (eq. 11, corrected eq. 12)."""

    name = 'nnftsmc'
    joint_law = staticmethod(nnftsmc_joint)


class AppliedTorque:
    """
    The torque applied over the last tick, for a time-delay estimate of D (eq. 2).

    The estimate D_tde = tau_prev - M~ ddq - bias~ must use the torque the arm actually got.
    Beyond the plant's torque limit the applied torque is the clamped command, not the law's
    output: with the output, D_tde over-estimates D by the clipped excess each tick, the law
    adds it to the next command and the estimate winds up (the command runs away while the
    arm sits at the limit).  So ``tau_prev`` is, in order of preference:

    1. the measured applied torque, handed in by :meth:`set_applied` before the tick (the
       headless loop passes the plant's clamped torque; the controller node passes the
       ``effort`` of the /joint_states message, which arm_sim fills with the torque applied
       over the step that ended at that state);
    2. otherwise the law's own output clamped to :attr:`ControlLaw.torque_limit` (the
       scenario's ``plant.torque_limit``, the clamp the law knows from its scenario);
       with no limit known, the output itself.
    """

    _saturation = 'clamp'

    @property
    def saturation(self):
        """
        Return the output stage at the effort limits, one of ``saturation.SATURATION_MODES``.

        'clamp' (the paper's arm, and the default: the plant clips each joint), 'scale' (the
        nominal acceleration's direction kept) or 'allocate' (the achievable nominal
        acceleration nearest the law's); see :mod:`.saturation`.  Only on URDF arms, and only
        with a known :attr:`torque_limit`; tau_prev is then the torque sent.
        """
        return self._saturation

    @saturation.setter
    def saturation(self, value):
        value = check_saturation(value, f'{self.name}.saturation')
        if value != 'clamp' and self._kernels is None:
            raise ValueError(f'{self.name}.saturation = {value!r} needs a URDF arm (the paper '
                             "arm's closed form keeps 'clamp')")
        self._saturation = value

    def _limited(self, tau, prev, terms):
        """
        Return the torque to send (a tuple, N m) and set tau_prev to it (:mod:`.saturation`).

        ``tau`` the law's output, ``prev`` its clamp (equal to tau when no joint is beyond its
        limit: then tau is sent as it is), ``terms`` this tick's (M~, bias~).
        """
        if self._saturation == 'clamp' or prev == tau:
            self.tau_prev = tuple(prev)
            return tuple(tau)
        lower, upper = self._limit_arrays
        sent = tuple(limit_torque(self._saturation, tau, terms[0], terms[1], lower,
                                  upper).tolist())
        self.tau_prev = sent
        return sent

    def _keep_output(self, tau):
        """Record this tick's output (per joint), clamped to the known limit, as tau_prev."""
        limit = self._torque_limit
        if limit is None:
            self.tau_prev = tau
        else:
            self.tau_prev = tuple(map(min, map(max, tau, self._neg_limit), limit))

    def set_applied(self, *tau):
        """
        Use tau (one value per joint, N m), the torque applied over the last tick, as tau_prev.

        Call it between two ticks (before :meth:`compute`), as ``set_applied(tau1, ...,
        tau_n)`` or ``set_applied(sequence)``.  Non-finite values are ignored (the clamped
        output stays); returns whether the values were taken.
        """
        if len(tau) == 1 and not isinstance(tau[0], numbers.Real):  # one sequence
            tau = tau[0]
        tau = tuple(map(float, tau))
        if len(tau) != self.n or not all(map(math.isfinite, tau)):
            return False
        self.tau_prev = tau
        return True


class DDPGNNFTSMC(AppliedTorque, NNFTSMC):
    """
    DDPG-NNFTSMC: the NNFTSMC law plus a learned compensation torque (section 3.2).

    tau = tau_NNFTSMC(switching gain Lambda + epsilon, default 0: switching term dropped)
          + a,  a = compensator(signals) in N m (one per joint),

    where ``signals`` is a float array laid out as :func:`signal_names` (n) (for the paper's
    arm :data:`SIGNAL_NAMES`).  The compensator is any object with ``reset()`` and
    ``__call__(signals) -> (n,) array``; None gives a = 0.  ``set_compensator`` swaps it
    between two ticks.
    """

    name = 'ddpg_nnftsmc'
    _tick_arguments = _tick_kernel = None

    def __init__(self, nominal, dt, gains=None, compensator=None):
        """Build the law with an optional compensator."""
        self.compensator = compensator
        super().__init__(nominal, dt, gains)
        self.set_compensator(compensator)

    def reset(self):
        """Reset the previous torque and the compensator's state."""
        super().reset()
        self.tau_prev = (0.0,) * self.n
        self.compensation = (0.0,) * self.n
        self.compensator_us = 0.0
        if self.compensator is not None and hasattr(self.compensator, 'reset'):
            self.compensator.reset()

    def set_compensator(self, compensator):
        """
        Swap in a new compensator (None to disable) for the next tick.

        A compensator with a ``bind(nominal, dt)`` method is given the law's nominal model;
        one with ``n_joints`` other than the arm's is refused (ValueError, one line).
        """
        joints = getattr(compensator, 'n_joints', self.n)
        if joints != self.n:
            raise ValueError(f'the compensator has {joints} actors, the arm {self.n} joints')
        if compensator is not None and hasattr(compensator, 'bind'):
            compensator.bind(self.nominal, self.dt)
        self.compensator = compensator
        # A compiled compensator's packed arrays: the law and it in one kernel call per tick.
        self._tick_arguments = self._fresh_terms = self._tick_kernel = None
        if self._kernels is not None:
            self._tick_arguments = getattr(compensator, 'tick_arguments', None)
            if self._tick_arguments is not None:  # it keeps this tick's terms for the next
                self._fresh_terms = getattr(self.nominal, 'terms_of', None)
            self._out = np.empty((4, self.n))  # tau, tau_prev, a (N m), s

    def compute(self, t, q, dq, qd, dqd, ddqd):
        """Return NNFTSMC torque plus the compensation per joint, N m."""
        comp, n = self.compensator, self.n
        if self._kernels is not None:  # a URDF arm: the compiled kernels
            x, terms, mv = self.compiled_surfaces(q, dq, qd, dqd, ddqd, self._fresh_terms)
            if self._tick_arguments is not None:  # a compiled compensator: one kernel call
                arguments = self._tick_arguments(terms)
                if arguments is not None:
                    return self._compiled_tick(x, terms, mv, arguments)
            tau = self._base_from(x, terms[1], mv)[9 * n:].tolist()
            if comp is not None:
                x[8 * n:9 * n] = self.tau_prev
        else:
            e1, e2, s, v = self.surfaces(q, dq, qd, dqd, ddqd)
            self.s = s
            u = self._couple(q, dq, v)
            tau = list(map(sub, u, map(mul, self._kd, s)))
            if comp is not None:
                x = self._signals
                x[:] = (*q, *dq, *qd, *dqd, *ddqd, *e1, *e2, *s, *self.tau_prev, *tau)
        if comp is not None:
            start = time.perf_counter()
            a = comp(x)
            self.compensator_us = (time.perf_counter() - start) * 1e6
            if (self._kernels is not None and type(a) is np.ndarray and a.shape == (n,)
                    and a.dtype == np.float64):
                return self._compiled_output(x, a, terms)
            a = a.tolist() if isinstance(a, np.ndarray) else [float(a_j) for a_j in a]
            if len(a) != self.n or not all(map(math.isfinite, a)):
                a = [0.0] * self.n  # a broken compensator never reaches the arm
            self.compensation = tuple(a)
            tau = [t_j + a_j for t_j, a_j in zip(tau, a)]
        tau = tuple(tau)
        self._keep_output(tau)
        if self._saturation != 'clamp':  # a URDF arm (the setter checks)
            return self._limited(tau, self.tau_prev, terms)
        return tau

    def _compiled_tick(self, x, terms, mv, arguments):
        """
        Return the torque of one compiled tick (N m) from :meth:`compiled_surfaces`' output.

        ``kernels.ddpg_nnftsmc_tick``: tau_base, the compensator's estimate, features and
        actors, tau = tau_base + a and the clamped tau_prev in one call, with the
        compensator's packed arrays (``Compensator.tick_arguments``, handed this tick's
        terms); the floats of the per-kernel path (test_kernels).  compensator_us times it.
        The output stage (:attr:`saturation`) then acts on ticks beyond a limit.
        """
        n = self.n
        out = self._out
        try:
            self._pack_joints(x, 64 * n, *self.tau_prev)  # block 8, 8 bytes per float
        except struct.error:
            x[8 * n:9 * n] = self.tau_prev
        arguments = (x, self._gain_array, terms[1], mv, *arguments,
                     self._torque_limit is not None, self._limit_arrays, out)
        tick = self._tick_kernel
        if tick is None:  # the machine code, bound once per compensator (kernels.entry_point)
            kernels = self._kernels
            tick = self._tick_kernel = kernels.entry_point(kernels.ddpg_nnftsmc_tick, *arguments)
        start = time.perf_counter()
        finite = tick(*arguments)
        self.compensator_us = (time.perf_counter() - start) * 1e6
        tau, prev, a, s = out.tolist()
        self.s = tuple(s)
        self.compensation = tuple(a) if finite else (0.0,) * n
        return self._limited(tau, prev, terms)

    def _compiled_output(self, x, a, terms):
        """Return tau = tau_base + a (``kernels.compensated_torque``) and keep tau_prev."""
        n = self.n
        tau, prev = np.empty(n), np.empty(n)
        limit = self._torque_limit is not None
        if self._kernels.compensated_torque(x, a, limit, *self._limit_arrays, tau, prev):
            self.compensation = tuple(a.tolist())
        else:
            self.compensation = (0.0,) * n  # a broken compensator never reaches the arm
        return self._limited(tau.tolist(), prev.tolist(), terms)

    def forget_estimate(self):
        """
        Forget the compensator's tick memory (time-delay estimate, a_prev), as after a reset.

        For a controller that did not run this law for a while (:mod:`.loop_delay`): no
        estimate then spans the ticks it did not see.
        """
        if self.compensator is not None and hasattr(self.compensator, 'reset'):
            self.compensator.reset()

    def diagnostics(self):
        """Return s, the compensation (N m) and the compensator's compute time (us)."""
        return {'s': self.s, 'compensation': self.compensation,
                'compensator_us': self.compensator_us}


# --- TDE-NNFTSMC: the non-learned expert of the DDPG compensator, as a law of its own. ---

DEFAULT_GAINS['tde_nnftsmc'] = {
    'alpha': 10.0, 'beta': 10.0, 'gamma': 25.0 / 11.0, 'eta': 21.0 / 11.0, 'kd': 160.0,
    'Lambda': 0.0, 'epsilon': 0.0, 'switching_boundary': 0.0, 'e2_boundary': 0.05,
    # Needed compensation a* = D_tde - kv (e2 - e2_ref(e1)) (learning.compensator design),
    # kv and a_max per joint (the paper's arm: joint 1, joint 2).
    'kv': [400.0, 200.0], 'lambda_small': 25.0, 'lambda_large': 1.5, 'e_corner': 0.01,
    'a_max': [400.0, 200.0],
}
_RULES.update({
    'kv': (0.0, True, None), 'lambda_small': (0.0, True, None),
    'lambda_large': (0.0, True, None), 'e_corner': (0.0, False, None),
    'a_max': (0.0, False, None),
})


class TDENNFTSMC(AppliedTorque, NNFTSMC):
    """
    TDE-NNFTSMC: NNFTSMC with a time-delay estimate of D and a designed reaching term.

    The non-learned expert that the DDPG compensator is warm-started on
    (``learning.compensator.needed_compensation`` fed with the time-delay feature), as a law:
    time-delay control with a nonsingular terminal sliding surface, the classical design of
    Jin, Lee, Chang & Choi, "Practical nonsingular terminal sliding-mode control of robot
    manipulators for high-accuracy tracking control", IEEE Trans. Ind. Electron. 56(9),
    3593-3601, 2009.  Per tick and joint j::

        tau   = tau_NNFTSMC(Lambda = epsilon = 0, e2_boundary 0.05 rad/s) + a      (eq. 11-12)
        D_tde = tau_prev - M~(q_prev) (dq - dq_prev)/dt - bias~(q_prev, dq_prev)     (eq. 2)
        a*_j  = D_tde,j - kv_j (e2_j - e2_ref(e1_j))                                 N m
        e2_ref(e1) = -(lambda_l e1 + (lambda_s - lambda_l) e_c tanh(e1 / e_c))        rad/s
        a_j   = a_max_j tanh(a*_j / a_max_j)                                         N m

    with tau_prev the torque applied over the last tick (N m; :class:`AppliedTorque`: the
    measured one if handed in, else the law's output clamped to the known torque limit, so
    that the estimate does not wind up at the limit), on the paper's arm kv = (400, 200)
    N m s/rad, lambda_s = 25 1/s, lambda_l = 1.5 1/s, e_c = 0.01 rad, a_max = (400, 200) N m.
    D_tde = 0 on the first tick after a reset
    (:func:`~nnftsmc_ros.learning.compensator.tde_estimate_joints`).
    With the exact nominal model (rho^ = rho) and a D that is constant over the tick,
    D_tde = D exactly, so the law cancels D (test_tde_nnftsmc_cancels_known_d).
    """

    name = 'tde_nnftsmc'

    def _derive(self):
        """Keep (lambda_s, lambda_l, e_c, a_max, kv) per joint."""
        self._tde = tuple((g['lambda_small'], g['lambda_large'], g['e_corner'], g['a_max'],
                           g['kv']) for g in self._joint)

    def reset(self):
        """Forget the previous tick (torque, q, dq) and the estimate."""
        super().reset()
        self._prev = None
        self.tau_prev = (0.0,) * self.n
        self.d_hat = (0.0,) * self.n
        self.compensation = (0.0,) * self.n

    def compute(self, t, q, dq, qd, dqd, ddqd):
        """Return the TDE-NNFTSMC torque per joint, N m."""
        if self._kernels is not None:  # a URDF arm: e1, e2, s, tau_base compiled
            n = self.n
            x = self.compiled_base(q, dq, qd, dqd, ddqd)
            e1, e2, base = x[5 * n:6 * n].tolist(), x[6 * n:7 * n].tolist(), x[9 * n:].tolist()
            s = self.s
        else:
            e1, e2, s, v = self.surfaces(q, dq, qd, dqd, ddqd)
            self.s = s
            base = list(map(sub, self._couple(q, dq, v), map(mul, self._kd, s)))
        prev = self._prev
        if prev is None:
            d = (0.0,) * self.n
        elif self._closed_form:  # the paper arm's fast path (tde_estimate_joints' first case)
            tp = self.tau_prev
            d = tde_estimate(self.nominal, prev[0][1], prev[1][0], prev[1][1], dq[0], dq[1],
                             tp[0], tp[1], self.dt)
        else:
            d = tde_estimate_joints(self.nominal, prev[0], prev[1], dq, self.tau_prev, self.dt)
        self._prev = (tuple(q), tuple(dq))
        self.d_hat = d
        tanh = math.tanh
        a, tau = [], []
        for (ls, ll, ec, am, kv), d_j, e1_j, e2_j, b_j in zip(self._tde, d, e1, e2, base):
            # a_j = a_max tanh((D_tde - kv (e2 - e2_ref(e1))) / a_max), N m
            a_j = am * tanh((d_j - kv * (e2_j + (ll * e1_j + (ls - ll) * ec * tanh(e1_j / ec))))
                            / am)
            a.append(a_j)
            tau.append(b_j + a_j)  # (bias~ + M~ v - kd s) + a
        if not all(map(math.isfinite, a)):
            a = [0.0] * self.n  # a non-finite estimate (bad input) never reaches the arm
            tau = base
        self.compensation = tuple(a)
        tau = tuple(tau)
        self._keep_output(tau)
        if self._saturation != 'clamp':  # a URDF arm: this tick's terms (remembered)
            return self._limited(tau, self.tau_prev, self._terms(x[:2 * self.n]))
        return tau

    def forget_estimate(self):
        """Forget the previous tick: the next estimate is 0, as after a reset."""
        self._prev = None

    def diagnostics(self):
        """Return s, the time-delay estimate D_tde (N m) and the compensation a (N m)."""
        return {'s': self.s, 'd_hat': self.d_hat, 'compensation': self.compensation}


LAWS = {cls.name: cls for cls in (TSMC, NTSMC, RBFSMC, NNFTSMC, DDPGNNFTSMC, TDENNFTSMC)}

#: Default gains of the URDF arms, on top of :data:`DEFAULT_GAINS` ({robot: {law: gains}});
#: ``'urdf'`` for every URDF arm without an entry of its own (one number per gain, any n).
#: tde_nnftsmc: chosen by ``gain_sweep --try`` on each arm's default scenario (3 s), the
#: least chattering values whose worst joint tracks; Panda keeps the ``'urdf'`` set for it.
#: tsmc, ntsmc, rbf_smc on UR5 and Panda: per joint kd (kv) from the ladder 5 .. 160 (x 2),
#: the least E_s of that joint among the values whose torque TV stays below 5 % of the
#: chatter scale 2 tau_max / dt on the default scenario (3 s), stepped down where a held-out
#: scenario (test/data/unseen_<arm>) chattered (doc/n_joints.md, "Default gains").
_URDF_GAINS = {
    'tsmc': {'kd': 10.0, 'beta': 3.0}, 'ntsmc': {'kd': 10.0},
    'rbf_smc': {'kv': 10.0},
    'tde_nnftsmc': {'kd': 10.0, 'kv': 10.0, 'a_max': 50.0},
    # kd = 160 chatters on Panda (doc/n_joints_training.md); UR5 keeps the paper's.
    'ddpg_nnftsmc': {'kd': 10.0}}
ROBOT_GAINS = {
    'urdf': _URDF_GAINS,
    'panda': dict(_URDF_GAINS,
                  tsmc={'beta': 3.0, 'kd': [20.0, 20.0, 20.0, 40.0, 10.0, 20.0, 5.0]},
                  ntsmc={'beta': 3.0, 'kd': [80.0, 40.0, 80.0, 160.0, 40.0, 80.0, 20.0]},
                  rbf_smc={'kv': [20.0, 40.0, 20.0, 40.0, 10.0, 20.0, 5.0]}),
    'ur5': {'tsmc': {'beta': 3.0, 'kd': [160.0, 160.0, 160.0, 20.0, 40.0, 20.0]},
            'ntsmc': {'beta': 3.0, 'kd': [160.0, 160.0, 160.0, 80.0, 160.0, 80.0]},
            'rbf_smc': {'kv': [160.0, 160.0, 160.0, 20.0, 40.0, 20.0]},
            'tde_nnftsmc': {'kd': 20.0, 'kv': 20.0, 'a_max': 50.0},
            # kd s's slope grows with |e2| (eq. 11, eta > 1): 160 on the 0.016 kg m^2 wrist
            # chatters after an initial error (doc/n_joints_training.md).
            'ddpg_nnftsmc': {'kd': [160.0, 160.0, 160.0, 160.0, 160.0, 20.0]}},
}


#: The output stage at the effort limits per arm and law (:mod:`.saturation`), {robot: {law:
#: mode}}; every other arm and law: 'clamp' (the plant clips each joint; the paper's arm
#: always).  Only the laws with :class:`AppliedTorque` (ddpg_nnftsmc, tde_nnftsmc) have the
#: option (doc/n_joints_training.md, "A start-up within every joint's limit").
SATURATION_DEFAULTS = {'panda': {'ddpg_nnftsmc': 'allocate'}}

#: The laws with an output stage other than 'clamp': those with :class:`AppliedTorque`.
STAGE_LAWS = tuple(name for name, cls in LAWS.items() if issubclass(cls, AppliedTorque))


def default_saturation(law, robot=None):
    """Return the default output stage of ``law`` on the arm ``robot`` (None: the paper's)."""
    return SATURATION_DEFAULTS.get(robot or 'paper_arm', {}).get(law, 'clamp')


def make_law(name, nominal, dt, gains=None, compensator=None, torque_limit=None,
             saturation=None):
    """
    Return the control law ``name`` (one of :data:`LAW_NAMES`) for the arm of ``nominal``.

    ``torque_limit`` (N m, a number or one per joint; None: unknown) is the plant's limit the
    law assumes (:class:`AppliedTorque`: the time-delay estimate of tde_nnftsmc and
    ddpg_nnftsmc uses the clamped torque when no measured one is handed in).
    ``saturation`` (None: :func:`default_saturation`) is the output stage at that limit:
    'clamp', 'scale' or 'allocate' (:attr:`AppliedTorque.saturation`; the four laws without
    a time-delay estimate take 'clamp' only).
    """
    if name not in LAWS:
        raise ValueError(f'unknown control law {name!r}; expected one of {", ".join(LAW_NAMES)}')
    if name == 'ddpg_nnftsmc':
        law = DDPGNNFTSMC(nominal, dt, gains, compensator)
    else:
        law = LAWS[name](nominal, dt, gains)
    law.torque_limit = torque_limit
    if saturation is None:
        saturation = default_saturation(name, model_name(nominal))
    if isinstance(law, AppliedTorque):
        law.saturation = saturation
    elif check_saturation(saturation, f'{name}.saturation') != 'clamp':
        raise ValueError(f'{name}.saturation = {saturation!r}: only {" and ".join(STAGE_LAWS)} '
                         "have an output stage other than 'clamp'")
    return law


def nnftsmc_batch(gains, nominal, q2, dq1, dq2, e11, e12, e21, e22, ddqd1, ddqd2):
    """Vectorised :func:`nnftsmc_kernel` over arrays (many paper arms at once, for training)."""
    return nnftsmc_kernel(validate_gains('ddpg_nnftsmc', None) | dict(gains), nominal,
                          q2, dq1, dq2, e11, e12, e21, e22, ddqd1, ddqd2, ARRAY_OPS)
