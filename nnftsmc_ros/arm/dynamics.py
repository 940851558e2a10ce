"""
Two-link arm with an end effector: the paper's plant (eq. 1, 28-33, Table 2).

The model is Slotine & Li's two-link arm as ported by Liu (the paper's refs 5 and 35)::

    M(q) ddq + C(q, dq) dq + G(q) + F(dq) + tau_d = tau                      (eq. 1)

with M from eq. 28, C dq from eq. 29 (its ``cos(dq2)`` typo read as ``cos(q2)``), G from
eq. 30, F(dq) = f sgn(dq) (eq. 31, f = 2 N m in the paper) and tau_d = d sin(dq) (eq. 32,
d = 10 N m).  Units: rad, rad/s, rad/s^2, N m.

Every kernel is written once with plain arithmetic and an ``ops`` namespace (``SCALAR_OPS``
for Python floats, ``ARRAY_OPS`` for numpy arrays of any shape), so that the single-arm
simulator (fast on floats) and the batch simulator used for training (many arms at once) run
the same code.
"""

from dataclasses import dataclass, replace
import math
from types import SimpleNamespace

import numpy as np

from .limits import clamp_torque, parse_torque_limit
from ..names import JOINT_NAMES


def _sgn_scalar(x):
    """Return sgn(x) for a float, with sgn(0) = 0."""
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


#: Elementary functions for Python floats.
SCALAR_OPS = SimpleNamespace(cos=math.cos, sin=math.sin, sgn=_sgn_scalar,
                             copysign=math.copysign, tanh=math.tanh,
                             minimum=min, maximum=max)
#: Elementary functions for numpy arrays (elementwise).
ARRAY_OPS = SimpleNamespace(cos=np.cos, sin=np.sin, sgn=np.sign,
                            copysign=np.copysign, tanh=np.tanh,
                            minimum=np.minimum, maximum=np.maximum)


@dataclass(frozen=True)
class ArmParameters:
    """
    Physical parameters of the arm (Table 2) and its friction and disturbance.

    Attributes
    ----------
    m1, l1, lc1, I1 : float
        Link 1 mass (kg), length (m), centre-of-mass distance (m), inertia (kg m^2).
    me, lce, Ie, delta_e : float
        End-effector mass (kg), centre-of-mass distance (m), inertia (kg m^2), angle (rad).
    e1, e2 : float
        The paper's gravity constants: e1 = -7/12 and e2 = g = 9.81 m/s^2 (Table 2's
        "G1", "C2"; eq. 30's "St_1", "St_2").
    payload_scale : float
        Multiplies me and Ie (a heavier or lighter payload), dimensionless.
    friction : float
        Coefficient f of F(dq) = f sgn(dq) (eq. 31), N m.
    disturbance_amplitude : float
        Amplitude d of tau_d = d sin(dq) (eq. 32), N m.

    """

    m1: float = 1.0
    l1: float = 1.0
    lc1: float = 0.5
    I1: float = 1.0 / 12.0
    me: float = 3.0
    lce: float = 1.0
    Ie: float = 0.4
    delta_e: float = 0.0
    e1: float = -7.0 / 12.0
    e2: float = 9.81
    payload_scale: float = 1.0
    friction: float = 2.0
    disturbance_amplitude: float = 10.0

    def __post_init__(self):
        """Reject parameters that make no physical sense."""
        for name in ('m1', 'l1', 'lc1', 'I1', 'me', 'lce', 'Ie', 'payload_scale'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'arm parameter {name} must be finite and > 0, got {value!r}')
        for name in ('delta_e', 'e1', 'e2', 'friction', 'disturbance_amplitude'):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f'arm parameter {name} must be finite, got {value!r}')
        if self.friction < 0.0:
            raise ValueError(f'friction must be >= 0, got {self.friction!r}')

    def rho(self):
        """
        Return the lumped inertia parameters (rho1, rho2, rho3, rho4) of eq. 28, kg m^2.

        With Table 2, rho = (101/15, 3.4, 3.0, 0.0).
        """
        me = self.me * self.payload_scale
        Ie = self.Ie * self.payload_scale
        rho1 = self.I1 + self.m1 * self.lc1 ** 2 + Ie + me * self.lce ** 2 + me * self.l1 ** 2
        rho2 = Ie + me * self.lce ** 2
        rho3 = me * self.l1 * self.lce * math.cos(self.delta_e)
        rho4 = me * self.l1 * self.lce * math.sin(self.delta_e)
        return (rho1, rho2, rho3, rho4)

    def with_(self, **changes):
        """Return a copy with some fields changed."""
        return replace(self, **changes)


def mass_matrix(rho, c2, s2):
    """
    Return the entries (m11, m12, m22) of M(q) (eq. 28), kg m^2.

    ``c2``, ``s2`` are cos(q2), sin(q2).  Works on floats and arrays alike.
    """
    rho1, rho2, rho3, rho4 = rho
    m12 = rho2 + rho3 * c2 + rho4 * s2
    return rho1 + 2.0 * rho3 * c2 + 2.0 * rho4 * s2, m12, rho2


def coriolis_dq(rho, c2, s2, dq1, dq2):
    """
    Return C(q, dq) dq of eq. 29 as (c1, c2), N m.

    C dq = [-2 h dq1 dq2 - h dq2^2, h dq1^2] with h = rho3 sin q2 - rho4 cos q2.
    """
    h = rho[2] * s2 - rho[3] * c2
    return -2.0 * h * dq1 * dq2 - h * dq2 * dq2, h * dq1 * dq1


def gravity(rho, e1, e2, c1, c12, s12):
    """
    Return G(q) of eq. 30 as (g1, g2), N m.

    ``c1`` = cos q1, ``c12``, ``s12`` = cos, sin of (q1 + q2).  The joint-1 coefficient is
    the paper's (rho1 - rho2 + e1) e2, not the first-principles (m1 lc1 + me l1) g.
    """
    rho1, rho2, rho3, rho4 = rho
    g2 = rho3 * e2 * c12 + rho4 * e2 * s12
    return g2 + (rho1 - rho2 + e1) * e2 * c1, g2


def solve2(m11, m12, m22, b1, b2):
    """Solve the symmetric 2x2 system [[m11, m12], [m12, m22]] x = b in closed form."""
    det = m11 * m22 - m12 * m12
    return (m22 * b1 - m12 * b2) / det, (m11 * b2 - m12 * b1) / det


class PlantModel:
    """
    The true plant's right-hand side: ddq from q, dq and the applied torque (eq. 1).

    Parameters
    ----------
    params : ArmParameters
        Physical parameters; ``rho`` is derived from them (eq. 28 with the payload scale).

    """

    def __init__(self, params=None):
        """Precompute the constants of eq. 28-32 from ``params``."""
        self.params = params if params is not None else ArmParameters()
        self.rho = self.params.rho()

    def acceleration(self, q1, q2, dq1, dq2, tau1, tau2, ops=SCALAR_OPS):
        """Return ddq = M^-1 (tau - C dq - G - F - tau_d), rad/s^2 (eq. 1)."""
        p = self.params
        c2, s2 = ops.cos(q2), ops.sin(q2)
        q12 = q1 + q2
        m11, m12, m22 = mass_matrix(self.rho, c2, s2)
        cd1, cd2 = coriolis_dq(self.rho, c2, s2, dq1, dq2)
        g1, g2 = gravity(self.rho, p.e1, p.e2, ops.cos(q1), ops.cos(q12), ops.sin(q12))
        f, d = p.friction, p.disturbance_amplitude
        b1 = tau1 - cd1 - g1 - f * ops.sgn(dq1) - d * ops.sin(dq1)
        b2 = tau2 - cd2 - g2 - f * ops.sgn(dq2) - d * ops.sin(dq2)
        return solve2(m11, m12, m22, b1, b2)

    def energy(self, q1, q2, dq1, dq2, ops=SCALAR_OPS):
        """
        Return kinetic plus potential energy, J, for the conservation test.

        The potential V has dV/dq = G(q) (eq. 30):
        V = rho3 e2 sin(q1+q2) - rho4 e2 cos(q1+q2) + (rho1 - rho2 + e1) e2 sin q1.
        """
        rho1, rho2, rho3, rho4 = self.rho
        e1, e2 = self.params.e1, self.params.e2
        m11, m12, m22 = mass_matrix(self.rho, ops.cos(q2), ops.sin(q2))
        kinetic = 0.5 * (m11 * dq1 * dq1 + 2.0 * m12 * dq1 * dq2 + m22 * dq2 * dq2)
        potential = (rho3 * e2 * ops.sin(q1 + q2) - rho4 * e2 * ops.cos(q1 + q2)
                     + (rho1 - rho2 + e1) * e2 * ops.sin(q1))
        return kinetic + potential


def rk4_step(model, x, tau1, tau2, dt, ops=SCALAR_OPS):
    """
    Advance the state x = (q1, q2, dq1, dq2) by dt (s) with RK4, torque held (ZOH).

    Works on a tuple of floats (``SCALAR_OPS``) or of arrays (``ARRAY_OPS``, batch of arms).
    """
    q1, q2, w1, w2 = x
    a1, a2 = model.acceleration(q1, q2, w1, w2, tau1, tau2, ops)
    h = 0.5 * dt
    k2q1, k2q2 = w1 + h * a1, w2 + h * a2
    b1, b2 = model.acceleration(q1 + h * w1, q2 + h * w2, k2q1, k2q2, tau1, tau2, ops)
    k3q1, k3q2 = w1 + h * b1, w2 + h * b2
    c1, c2 = model.acceleration(q1 + h * k2q1, q2 + h * k2q2, k3q1, k3q2, tau1, tau2, ops)
    k4q1, k4q2 = w1 + dt * c1, w2 + dt * c2
    d1, d2 = model.acceleration(q1 + dt * k3q1, q2 + dt * k3q2, k4q1, k4q2, tau1, tau2, ops)
    s = dt / 6.0
    return (q1 + s * (w1 + 2.0 * k2q1 + 2.0 * k3q1 + k4q1),
            q2 + s * (w2 + 2.0 * k2q2 + 2.0 * k3q2 + k4q2),
            w1 + s * (a1 + 2.0 * b1 + 2.0 * c1 + d1),
            w2 + s * (a2 + 2.0 * b2 + 2.0 * c2 + d2))


class Plant:
    """
    One simulated arm: state, RK4 integration at dt with zero-order-hold torque.

    Parameters
    ----------
    params : ArmParameters
        Physical parameters.
    dt : float
        Integration step, s (the paper's sampling time is 1 ms).
    torque_limit : float, (float, float) or None
        If set, the applied torque is clamped to [-limit_j, limit_j] N m per joint (one number:
        the same for both joints); kept as a per-joint tuple.  See :mod:`.limits`.

    """

    def __init__(self, params=None, dt=0.001, torque_limit=None):
        """Build the plant at rest at q = 0."""
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f'dt must be finite and > 0, got {dt!r}')
        self.model = PlantModel(params)
        self.dt = float(dt)
        self.torque_limit = torque_limit
        self.x = (0.0, 0.0, 0.0, 0.0)

    @property
    def torque_limit(self):
        """Torque limit per joint (N m, a tuple), or None."""
        return self._torque_limit

    @torque_limit.setter
    def torque_limit(self, value):
        self._torque_limit = parse_torque_limit(value)

    @property
    def params(self):
        """Return the physical parameters."""
        return self.model.params

    def reset(self, position=(0.0, 0.0), velocity=(0.0, 0.0)):
        """Set the state: position (rad), velocity (rad/s)."""
        x = (float(position[0]), float(position[1]), float(velocity[0]), float(velocity[1]))
        if not all(math.isfinite(v) for v in x):
            raise ValueError(f'initial state must be finite, got {x!r}')
        self.x = x

    @property
    def position(self):
        """Joint positions (q1, q2), rad."""
        return self.x[0], self.x[1]

    @property
    def velocity(self):
        """Joint velocities (dq1, dq2), rad/s."""
        return self.x[2], self.x[3]

    def clamp(self, tau1, tau2):
        """Return the torque actually applied: clamped to the torque limit, if any."""
        return clamp_torque(tau1, tau2, self._torque_limit)[0]

    #: The n-joint surface shared with :class:`.robot_plant.RobotPlant` (doc/robots.md).
    n = 2
    joint_names = JOINT_NAMES

    def clamp_joints(self, tau):
        """Return (applied torque (2,), which joints were clamped (2,) bool): n-joint surface."""
        applied = np.array(self.clamp(tau[0], tau[1]))
        return applied, applied != np.asarray(tau, dtype=float)

    def step_joints(self, tau):
        """Step with a sequence of 2 torques, N m (the n-joint surface); return the applied."""
        return self.step(float(tau[0]), float(tau[1]))

    def step(self, tau1, tau2):
        """
        Hold (tau1, tau2) N m over one dt and integrate; return the applied torque.

        Non-finite torque raises ValueError and leaves the state untouched.
        """
        if not (math.isfinite(tau1) and math.isfinite(tau2)):
            raise ValueError(f'torque must be finite, got ({tau1!r}, {tau2!r})')
        tau1, tau2 = self.clamp(tau1, tau2)
        self.x = rk4_step(self.model, self.x, tau1, tau2, self.dt)
        return tau1, tau2


class BatchPlant:
    """
    N arms integrated at once with the same RK4 kernel on numpy arrays.

    Each arm may have its own parameters: ``params`` is a sequence of ArmParameters (one per
    arm).  The physical parameters enter the kernel as arrays of shape (N,).
    """

    def __init__(self, params, dt=0.001, torque_limit=None):
        """Build N arms at rest at q = 0."""
        params = list(params)
        if not params:
            raise ValueError('BatchPlant needs at least one arm')
        self.n = len(params)
        self.dt = float(dt)
        self.torque_limit = parse_torque_limit(torque_limit)
        rho = np.array([p.rho() for p in params]).T
        self.model = PlantModel(params[0])
        self.model.rho = tuple(rho)
        # Per-arm friction, disturbance and gravity constants as arrays (N,).
        self.model.params = SimpleNamespace(
            e1=np.array([p.e1 for p in params]), e2=np.array([p.e2 for p in params]),
            friction=np.array([p.friction for p in params]),
            disturbance_amplitude=np.array([p.disturbance_amplitude for p in params]))
        zeros = np.zeros(self.n)
        self.x = (zeros.copy(), zeros.copy(), zeros.copy(), zeros.copy())

    def reset(self, position, velocity):
        """Set the states from arrays of shape (N, 2): rad and rad/s."""
        position = np.asarray(position, dtype=float).reshape(self.n, 2)
        velocity = np.asarray(velocity, dtype=float).reshape(self.n, 2)
        self.x = (position[:, 0].copy(), position[:, 1].copy(),
                  velocity[:, 0].copy(), velocity[:, 1].copy())

    def step(self, tau):
        """Hold tau (N, 2) N m over dt for every arm; return the applied torque (N, 2)."""
        tau = np.asarray(tau, dtype=float)
        if self.torque_limit is not None:
            limit = np.asarray(self.torque_limit)
            tau = np.clip(tau, -limit, limit)
        self.x = rk4_step(self.model, self.x, tau[:, 0], tau[:, 1], self.dt, ARRAY_OPS)
        return tau

    @property
    def state(self):
        """States as an array (N, 4): q1, q2, dq1, dq2."""
        return np.stack(self.x, axis=1)


class NominalModel:
    """
    The controllers' nominal model M~(q), C~(q, dq) dq (eq. 2) from rho^.

    Gravity, friction, disturbance and the model error dM, dC are left to the lumped
    uncertainty D of eq. 3.  ``rho_hat = (1 + model_error) rho`` by default.
    """

    def __init__(self, rho_hat):
        """Store rho^ = (rho1^, rho2^, rho3^, rho4^), kg m^2 (floats or (N,) arrays)."""
        self.rho = tuple(rho_hat)

    @classmethod
    def from_params(cls, params, model_error=0.0):
        """Return the nominal model with rho^ = (1 + model_error) rho(params)."""
        if not math.isfinite(model_error) or model_error <= -1.0:
            raise ValueError(f'model_error must be finite and > -1, got {model_error!r}')
        return cls(tuple((1.0 + model_error) * r for r in params.rho()))

    def terms(self, q2, dq1, dq2, ops=SCALAR_OPS):
        """Return (m11, m12, m22, cd1, cd2): M~(q) entries and C~(q, dq) dq."""
        c2, s2 = ops.cos(q2), ops.sin(q2)
        m11, m12, m22 = mass_matrix(self.rho, c2, s2)
        cd1, cd2 = coriolis_dq(self.rho, c2, s2, dq1, dq2)
        return m11, m12, m22, cd1, cd2
