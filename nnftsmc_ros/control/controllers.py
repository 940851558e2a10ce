"""
The five control laws compared by the paper: TSMC, NTSMC, RBF-SMC, NNFTSMC, DDPG-NNFTSMC.

One interface for all (:class:`ControlLaw`)::

    law = make_law('nnftsmc', nominal, dt)
    tau1, tau2 = law.compute(t, q, dq, qd, dqd, ddqd)   # N m
    law.s, law.diagnostics()                             # sliding variable and the rest

Errors follow eq. 4-5: e1 = q - q_d (rad), e2 = dq - dq_d (rad/s).  Every law uses only the
nominal model M~, C~ dq (eq. 2); gravity, friction, disturbance and model error are the
lumped uncertainty D (eq. 3).  The per-joint arithmetic is written with an ``ops``
namespace (see :mod:`.dynamics`) so that the same kernel runs on floats (one arm, per tick)
and on numpy arrays (many arms, training).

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
  network f^ = W^T h(x) over x = [e1, e2, q_d, dq_d, ddq_d], adaptive law dW/dt = -Gamma h s^T,
  robust term): Lambda = epsilon = 5, Gamma = mu = 10, robust gain = phi = 0.1, with Liu's
  7 nodes, centres in [-1.5, 1.5] and width 10, and Kv = 50 N m s/rad (not in Table 3).
"""

import math
import time

import numpy as np

from ..arm.dynamics import ARRAY_OPS, SCALAR_OPS
from ..arm.limits import clamp_torque, parse_torque_limit

LAW_NAMES = ('tsmc', 'ntsmc', 'rbf_smc', 'nnftsmc', 'ddpg_nnftsmc', 'tde_nnftsmc')

#: Layout of the signal vector handed to a DDPG-NNFTSMC compensator each tick.
SIGNAL_NAMES = ('q1', 'q2', 'dq1', 'dq2', 'qd1', 'qd2', 'dqd1', 'dqd2', 'ddqd1', 'ddqd2',
                'e1_1', 'e1_2', 'e2_1', 'e2_2', 's1', 's2', 'tau_prev1', 'tau_prev2',
                'tau_base1', 'tau_base2')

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


def validate_gains(law, gains=None, bounds=None):
    """
    Return the law's full gain dict with ``gains`` applied, or raise ValueError.

    Unknown laws or keys, non-numbers, non-finite values and values outside the law's
    admissible range (e.g. 1 < eta < 2 for eq. 11) are refused with the reason, and so are
    values outside the stability bounds ``bounds`` ({gain: (lowest, highest)}, default
    :data:`GAIN_BOUNDS` ``[law]`` and :data:`GAIN_SUM_BOUNDS`; e.g. ``nnftsmc.kd`` <= 1000,
    ``rbf_smc.nodes`` <= 200).  ``nodes`` must be a whole number.
    """
    upper = GAIN_BOUNDS.get(law, {}) if bounds is None else bounds
    if law not in DEFAULT_GAINS:
        raise ValueError(f'unknown control law {law!r}; expected one of {", ".join(LAW_NAMES)}')
    merged = dict(DEFAULT_GAINS[law])
    for key, value in (gains or {}).items():
        if key not in merged:
            raise ValueError(f'{law} has no gain {key!r}; known: {", ".join(sorted(merged))}')
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f'{law}.{key} must be a number, got {value!r}')
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f'{law}.{key} must be finite, got {value!r}')
        low, inclusive, high = _RULES[key]
        if value < low or (value == low and not inclusive) or (high is not None
                                                               and value >= high):
            bound = f'{"[" if inclusive else "("}{low}, {high if high is not None else "inf"})'
            raise ValueError(f'{law}.{key} = {value} is outside {bound}')
        lo, hi = upper.get(key, (None, None))
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise ValueError(f'{law}.{key} = {value:g} is outside '
                             f'[{lo if lo is not None else 0:g}, '
                             f'{hi if hi is not None else math.inf:g}], the range measured to '
                             'keep the loop stable (doc/ros_graph.md, "Gain bounds")')
        if key == 'nodes' and value != math.floor(value):
            raise ValueError(f'{law}.{key} must be a whole number, got {value!r}')
        merged[key] = value
    for keys, most in (GAIN_SUM_BOUNDS.get(law, ()) if bounds is None else ()):
        total = sum(merged[k] for k in keys)
        if total > most:
            raise ValueError(f'{law}: {" + ".join(keys)} = {total:g} is above {most:g}, the '
                             'range measured to keep the loop stable (doc/ros_graph.md)')
    if law == 'rbf_smc':
        merged['nodes'] = int(merged['nodes'])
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


def nnftsmc_kernel(g, nominal, q2, dq1, dq2, e11, e12, e21, e22, ddqd1, ddqd2,
                   ops=SCALAR_OPS):
    """
    Return (tau1, tau2, s1, s2) of the NNFTSMC law (eq. 11, corrected eq. 12).

    s   = e1 + (1/alpha) sig(e1)^gamma + (1/beta) sig(e2)^eta                      (eq. 11)
    tau = C~ dq + M~ [ddq_d - (beta/eta) sig(e2)^(2-eta) (1 + (gamma/alpha)|e1|^(gamma-1))
                      - (Lambda + epsilon) sgn(s)] - kd s                             (eq. 12)

    without the printed stand-alone (gamma/alpha) sig(e1)^(gamma-1) term, which eq. 13 does
    not use.  Optional deviations: ``switching_boundary`` replaces sgn(s) by sat(s/phi), and
    ``e2_boundary`` puts a linear boundary layer on sig(e2)^(2-eta).  Torque in N m.
    """
    alpha, beta, gamma, eta = g['alpha'], g['beta'], g['gamma'], g['eta']
    k_sw = g['Lambda'] + g['epsilon']
    phi_s, phi_e = g['switching_boundary'], g['e2_boundary']
    s1 = e11 + sig(e11, gamma, ops) / alpha + sig(e21, eta, ops) / beta
    s2 = e12 + sig(e12, gamma, ops) / alpha + sig(e22, eta, ops) / beta
    ga = gamma / alpha
    v1 = ddqd1 - (beta / eta) * sig_bl(e21, 2.0 - eta, phi_e, ops) * (
        1.0 + ga * abs(e11) ** (gamma - 1.0))
    v2 = ddqd2 - (beta / eta) * sig_bl(e22, 2.0 - eta, phi_e, ops) * (
        1.0 + ga * abs(e12) ** (gamma - 1.0))
    if k_sw > 0.0:
        v1 = v1 - k_sw * sat(s1, phi_s, ops)
        v2 = v2 - k_sw * sat(s2, phi_s, ops)
    m11, m12, m22, cd1, cd2 = nominal.terms(q2, dq1, dq2, ops)
    kd = g['kd']
    return (cd1 + m11 * v1 + m12 * v2 - kd * s1, cd2 + m12 * v1 + m22 * v2 - kd * s2, s1, s2)


class ControlLaw:
    """
    Base class: state, reference and time in, torque out (N m), diagnostics kept.

    Parameters
    ----------
    nominal : NominalModel
        M~, C~ from rho^ (eq. 2).
    dt : float
        Control period, s (used by adaptive laws).
    gains : dict or None
        Overrides of :data:`DEFAULT_GAINS`; validated by :func:`validate_gains`.

    """

    name = ''
    #: Per-joint torque limit of the plant that the law assumes, N m (None: unknown, no
    #: limit); set by :func:`make_law`.  Laws with a time-delay estimate use it (see
    #: :class:`AppliedTorque`).
    torque_limit = None

    def __init__(self, nominal, dt, gains=None):
        """Validate the gains and reset the law's state."""
        self.nominal = nominal
        self.dt = float(dt)
        self.gains = validate_gains(self.name, gains)
        self.s = (0.0, 0.0)
        self.reset()

    def reset(self):
        """Forget any internal state (adaptive weights, previous torque)."""
        self.s = (0.0, 0.0)

    def compute(self, t, q, dq, qd, dqd, ddqd):
        """Return (tau1, tau2), N m, for the state (q, dq) and the reference at time t."""
        raise NotImplementedError

    def diagnostics(self):
        """Return a dict of the law's last internal signals (at least ``s``)."""
        return {'s': self.s}


class TSMC(ControlLaw):
    """
    Terminal sliding mode control (Man, Paplinski & Wu 1994; the paper's ref. 5).

    s = e2 + beta sig(e1)^(q/p), 0 < q/p < 1;  ds/dt = de2 + beta (q/p)|e1|^(q/p-1) e2, so
    tau = C~ dq + M~ [ddq_d - beta (q/p) |e1|^(q/p-1) e2 - K sgn(s)] - kd s.
    The factor |e1|^(q/p-1) is TSMC's singularity at e1 = 0: |e1| is floored at ``e1_floor``.
    """

    name = 'tsmc'

    def compute(self, t, q, dq, qd, dqd, ddqd):
        """Return the TSMC torque, N m."""
        g = self.gains
        beta, r, k, kd, floor = (g['beta'], g['q_over_p'], g['switching_gain'], g['kd'],
                                 g['e1_floor'])
        e11, e12 = q[0] - qd[0], q[1] - qd[1]
        e21, e22 = dq[0] - dqd[0], dq[1] - dqd[1]
        s1 = e21 + beta * sig(e11, r)
        s2 = e22 + beta * sig(e12, r)
        v1 = ddqd[0] - beta * r * max(abs(e11), floor) ** (r - 1.0) * e21 - k * SCALAR_OPS.sgn(s1)
        v2 = ddqd[1] - beta * r * max(abs(e12), floor) ** (r - 1.0) * e22 - k * SCALAR_OPS.sgn(s2)
        m11, m12, m22, cd1, cd2 = self.nominal.terms(q[1], dq[0], dq[1])
        self.s = (s1, s2)
        return cd1 + m11 * v1 + m12 * v2 - kd * s1, cd2 + m12 * v1 + m22 * v2 - kd * s2


class NTSMC(ControlLaw):
    """
    Nonsingular terminal sliding mode control (Feng, Yu & Man 2002; the paper's eq. 10).

    s = e1 + (1/beta) sig(e2)^(p/q), 1 < p/q < 2, and
    tau = C~ dq + M~ [ddq_d - beta (q/p) sig(e2)^(2-p/q) - K sgn(s)] - kd s.
    """

    name = 'ntsmc'

    def compute(self, t, q, dq, qd, dqd, ddqd):
        """Return the NTSMC torque, N m."""
        g = self.gains
        beta, r, k, kd = g['beta'], g['p_over_q'], g['switching_gain'], g['kd']
        e11, e12 = q[0] - qd[0], q[1] - qd[1]
        e21, e22 = dq[0] - dqd[0], dq[1] - dqd[1]
        s1 = e11 + sig(e21, r) / beta
        s2 = e12 + sig(e22, r) / beta
        v1 = ddqd[0] - (beta / r) * sig(e21, 2.0 - r) - k * SCALAR_OPS.sgn(s1)
        v2 = ddqd[1] - (beta / r) * sig(e22, 2.0 - r) - k * SCALAR_OPS.sgn(s2)
        m11, m12, m22, cd1, cd2 = self.nominal.terms(q[1], dq[0], dq[1])
        self.s = (s1, s2)
        return cd1 + m11 * v1 + m12 * v2 - kd * s1, cd2 + m12 * v1 + m22 * v2 - kd * s2


class RBFSMC(ControlLaw):
    """
    Liu's adaptive RBF network sliding mode controller (the paper's refs. 5, 19).

    s = e2 + Lambda e1;  the unknown part f = G + F + tau_d + model error is approximated by
    a Gaussian RBF network f^ = W^T h(x), x = [e1, e2, q_d, dq_d, ddq_d] (10 inputs),
    h_i = exp(-||x - c_i||^2 / (2 b^2)), with the adaptive law dW/dt = -Gamma h s^T
    (Euler at dt), and

    tau = C~ dq + M~ (ddq_d - Lambda e2) + f^ - Kv s - k_r sgn(s).
    """

    name = 'rbf_smc'

    def reset(self):
        """Zero the RBF weights."""
        super().reset()
        g = self.gains
        n = g['nodes']
        self.centers = np.tile(np.linspace(-g['center_range'], g['center_range'], n)[:, None],
                               (1, 10))
        self.inv_2b2 = 1.0 / (2.0 * g['width'] ** 2)
        self.W = np.zeros((n, 2))
        self.f_hat = (0.0, 0.0)

    def compute(self, t, q, dq, qd, dqd, ddqd):
        """Return the RBF-SMC torque, N m, and adapt the weights."""
        g = self.gains
        lam = g['lambda']
        e11, e12 = q[0] - qd[0], q[1] - qd[1]
        e21, e22 = dq[0] - dqd[0], dq[1] - dqd[1]
        s1, s2 = e21 + lam * e11, e22 + lam * e12
        x = np.array((e11, e12, e21, e22, qd[0], qd[1], dqd[0], dqd[1], ddqd[0], ddqd[1]))
        d = self.centers - x
        h = np.exp(-np.einsum('ij,ij->i', d, d) * self.inv_2b2)
        f1, f2 = (self.W.T @ h).tolist()
        self.W -= (g['adaptation_gain'] * self.dt) * np.outer(h, (s1, s2))
        v1, v2 = ddqd[0] - lam * e21, ddqd[1] - lam * e22
        m11, m12, m22, cd1, cd2 = self.nominal.terms(q[1], dq[0], dq[1])
        kv, kr = g['kv'], g['robust_gain']
        sg = SCALAR_OPS.sgn
        self.s = (s1, s2)
        self.f_hat = (f1, f2)
        return (cd1 + m11 * v1 + m12 * v2 + f1 - kv * s1 - kr * sg(s1),
                cd2 + m12 * v1 + m22 * v2 + f2 - kv * s2 - kr * sg(s2))

    def diagnostics(self):
        """Return s, the network output f^ (N m) and the weight norm."""
        return {'s': self.s, 'f_hat': self.f_hat, 'weight_norm': float(np.linalg.norm(self.W))}


class NNFTSMC(ControlLaw):
    """The paper's nonlinear nonsingular fast terminal SMC (eq. 11, corrected eq. 12)."""

    name = 'nnftsmc'

    def compute(self, t, q, dq, qd, dqd, ddqd):
        """Return the NNFTSMC torque, N m (see :func:`nnftsmc_kernel`)."""
        tau1, tau2, s1, s2 = nnftsmc_kernel(
            self.gains, self.nominal, q[1], dq[0], dq[1], q[0] - qd[0], q[1] - qd[1],
            dq[0] - dqd[0], dq[1] - dqd[1], ddqd[0], ddqd[1])
        self.s = (s1, s2)
        return tau1, tau2


class AppliedTorque:
    """
    The torque applied over the last tick, for a time-delay estimate of D (eq. 2).

    The estimate D_tde = tau_prev - M~ ddq - C~ dq must use the torque the arm actually got.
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

    def _keep_output(self, tau1, tau2):
        """Record this tick's output, clamped to the known limit, as the next tau_prev."""
        self.tau_prev = clamp_torque(tau1, tau2, self.torque_limit)[0]

    def set_applied(self, tau1, tau2):
        """
        Use (tau1, tau2), N m, the torque applied over the last tick, as tau_prev.

        Call it between two ticks (before :meth:`compute`).  Non-finite values are ignored
        (the clamped output stays); returns whether the values were taken.
        """
        tau1, tau2 = float(tau1), float(tau2)
        if not (math.isfinite(tau1) and math.isfinite(tau2)):
            return False
        self.tau_prev = (tau1, tau2)
        return True


class DDPGNNFTSMC(AppliedTorque, NNFTSMC):
    """
    DDPG-NNFTSMC: the NNFTSMC law plus a learned compensation torque (section 3.2).

    tau = tau_NNFTSMC(switching gain Lambda + epsilon, default 0: switching term dropped)
          + a,  a = compensator(signals) in N m,

    where ``signals`` is a float array laid out as :data:`SIGNAL_NAMES`.  The compensator is
    any object with ``reset()`` and ``__call__(signals) -> (2,) array``; None gives a = 0.
    ``set_compensator`` swaps it between two ticks.
    """

    name = 'ddpg_nnftsmc'

    def __init__(self, nominal, dt, gains=None, compensator=None):
        """Build the law with an optional compensator."""
        self.compensator = compensator
        self._signals = np.zeros(len(SIGNAL_NAMES))
        super().__init__(nominal, dt, gains)
        self.set_compensator(compensator)

    def reset(self):
        """Reset the previous torque and the compensator's state."""
        super().reset()
        self.tau_prev = (0.0, 0.0)
        self.compensation = (0.0, 0.0)
        self.compensator_us = 0.0
        if self.compensator is not None and hasattr(self.compensator, 'reset'):
            self.compensator.reset()

    def set_compensator(self, compensator):
        """
        Swap in a new compensator (None to disable) for the next tick.

        A compensator with a ``bind(nominal, dt)`` method is given the law's nominal model.
        """
        if compensator is not None and hasattr(compensator, 'bind'):
            compensator.bind(self.nominal, self.dt)
        self.compensator = compensator

    def compute(self, t, q, dq, qd, dqd, ddqd):
        """Return NNFTSMC torque plus the compensation, N m."""
        e11, e12 = q[0] - qd[0], q[1] - qd[1]
        e21, e22 = dq[0] - dqd[0], dq[1] - dqd[1]
        tau1, tau2, s1, s2 = nnftsmc_kernel(self.gains, self.nominal, q[1], dq[0], dq[1],
                                            e11, e12, e21, e22, ddqd[0], ddqd[1])
        self.s = (s1, s2)
        comp = self.compensator
        if comp is not None:
            x = self._signals
            x[:] = (q[0], q[1], dq[0], dq[1], qd[0], qd[1], dqd[0], dqd[1], ddqd[0], ddqd[1],
                    e11, e12, e21, e22, s1, s2, self.tau_prev[0], self.tau_prev[1], tau1, tau2)
            start = time.perf_counter()
            a = comp(x)
            self.compensator_us = (time.perf_counter() - start) * 1e6
            a1, a2 = float(a[0]), float(a[1])
            if not (math.isfinite(a1) and math.isfinite(a2)):
                a1 = a2 = 0.0  # a broken compensator never reaches the arm
            self.compensation = (a1, a2)
            tau1, tau2 = tau1 + a1, tau2 + a2
        self._keep_output(tau1, tau2)
        return tau1, tau2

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
    # Needed compensation a* = D_tde - kv (e2 - e2_ref(e1)) (learning.compensator design).
    'kv1': 400.0, 'kv2': 200.0, 'lambda_small': 25.0, 'lambda_large': 1.5, 'e_corner': 0.01,
    'a_max1': 400.0, 'a_max2': 200.0,
}
_RULES.update({
    'kv1': (0.0, True, None), 'kv2': (0.0, True, None), 'lambda_small': (0.0, True, None),
    'lambda_large': (0.0, True, None), 'e_corner': (0.0, False, None),
    'a_max1': (0.0, False, None), 'a_max2': (0.0, False, None),
})


class TDENNFTSMC(AppliedTorque, NNFTSMC):
    """
    TDE-NNFTSMC: NNFTSMC with a time-delay estimate of D and a designed reaching term.

    The non-learned expert that the DDPG compensator is warm-started on
    (``learning.compensator.needed_compensation`` fed with the time-delay feature), as a law:
    time-delay control with a nonsingular terminal sliding surface, the classical design of
    Jin, Lee, Chang & Choi, "Practical nonsingular terminal sliding-mode control of robot
    manipulators for high-accuracy tracking control", IEEE Trans. Ind. Electron. 56(9),
    3593-3601, 2009.  Per tick::

        tau   = tau_NNFTSMC(Lambda = epsilon = 0, e2_boundary 0.05 rad/s) + a      (eq. 11-12)
        D_tde = tau_prev - M~(q_prev) (dq - dq_prev)/dt - C~(q_prev, dq_prev) dq_prev  (eq. 2)
        a*_j  = D_tde,j - kv_j (e2_j - e2_ref(e1_j))                                 N m
        e2_ref(e1) = -(lambda_l e1 + (lambda_s - lambda_l) e_c tanh(e1 / e_c))        rad/s
        a_j   = a_max_j tanh(a*_j / a_max_j)                                         N m

    with tau_prev the torque applied over the last tick (N m; :class:`AppliedTorque`: the
    measured one if handed in, else the law's output clamped to the known torque limit, so
    that the estimate does not wind up at the limit), kv = (400, 200) N m s/rad,
    lambda_s = 25 1/s, lambda_l = 1.5 1/s, e_c = 0.01 rad, a_max = (400, 200) N m.
    D_tde = 0 on the first tick after a reset.
    With the exact nominal model (rho^ = rho) and a D that is constant over the tick,
    D_tde = D exactly, so the law cancels D (test_tde_nnftsmc_cancels_known_d).
    """

    name = 'tde_nnftsmc'

    def reset(self):
        """Forget the previous tick (torque, q2, dq) and the estimate."""
        super().reset()
        self._prev = None
        self.tau_prev = (0.0, 0.0)
        self.d_hat = (0.0, 0.0)
        self.compensation = (0.0, 0.0)

    def compute(self, t, q, dq, qd, dqd, ddqd):
        """Return the TDE-NNFTSMC torque, N m."""
        g = self.gains
        e11, e12 = q[0] - qd[0], q[1] - qd[1]
        e21, e22 = dq[0] - dqd[0], dq[1] - dqd[1]
        tau1, tau2, s1, s2 = nnftsmc_kernel(g, self.nominal, q[1], dq[0], dq[1],
                                            e11, e12, e21, e22, ddqd[0], ddqd[1])
        self.s = (s1, s2)
        prev = self._prev
        if prev is None:
            d1 = d2 = 0.0
        else:
            m11, m12, m22, cd1, cd2 = self.nominal.terms(prev[0], prev[1], prev[2])
            acc1, acc2 = (dq[0] - prev[1]) / self.dt, (dq[1] - prev[2]) / self.dt
            d1 = self.tau_prev[0] - m11 * acc1 - m12 * acc2 - cd1
            d2 = self.tau_prev[1] - m12 * acc1 - m22 * acc2 - cd2
        self._prev = (q[1], dq[0], dq[1])
        self.d_hat = (d1, d2)
        ls, ll, ec = g['lambda_small'], g['lambda_large'], g['e_corner']
        ref1 = -(ll * e11 + (ls - ll) * ec * math.tanh(e11 / ec))
        ref2 = -(ll * e12 + (ls - ll) * ec * math.tanh(e12 / ec))
        am1, am2 = g['a_max1'], g['a_max2']
        a1 = am1 * math.tanh((d1 - g['kv1'] * (e21 - ref1)) / am1)
        a2 = am2 * math.tanh((d2 - g['kv2'] * (e22 - ref2)) / am2)
        if not (math.isfinite(a1) and math.isfinite(a2)):
            a1 = a2 = 0.0  # a non-finite estimate (bad input) never reaches the arm
        self.compensation = (a1, a2)
        tau1, tau2 = tau1 + a1, tau2 + a2
        self._keep_output(tau1, tau2)
        return tau1, tau2

    def forget_estimate(self):
        """Forget the previous tick: the next estimate is 0, as after a reset."""
        self._prev = None

    def diagnostics(self):
        """Return s, the time-delay estimate D_tde (N m) and the compensation a (N m)."""
        return {'s': self.s, 'd_hat': self.d_hat, 'compensation': self.compensation}


LAWS = {cls.name: cls for cls in (TSMC, NTSMC, RBFSMC, NNFTSMC, DDPGNNFTSMC, TDENNFTSMC)}


def make_law(name, nominal, dt, gains=None, compensator=None, torque_limit=None):
    """
    Return the control law ``name`` (one of :data:`LAW_NAMES`).

    ``torque_limit`` (N m, a number or one per joint; None: unknown) is the plant's limit the
    law assumes (:class:`AppliedTorque`: the time-delay estimate of tde_nnftsmc and
    ddpg_nnftsmc uses the clamped torque when no measured one is handed in).
    """
    if name not in LAWS:
        raise ValueError(f'unknown control law {name!r}; expected one of {", ".join(LAW_NAMES)}')
    if name == 'ddpg_nnftsmc':
        law = DDPGNNFTSMC(nominal, dt, gains, compensator)
    else:
        law = LAWS[name](nominal, dt, gains)
    law.torque_limit = parse_torque_limit(torque_limit)
    return law


def nnftsmc_batch(gains, nominal, q2, dq1, dq2, e11, e12, e21, e22, ddqd1, ddqd2):
    """Vectorised :func:`nnftsmc_kernel` over arrays (many arms at once, for training)."""
    return nnftsmc_kernel(validate_gains('ddpg_nnftsmc', None) | dict(gains), nominal,
                          q2, dq1, dq2, e11, e12, e21, e22, ddqd1, ddqd2, ARRAY_OPS)
