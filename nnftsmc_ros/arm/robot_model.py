"""
The one robot-model interface (issue 22): joint names, limits, M, C dq, G, forward dynamics, FK.

Nothing above ``arm/`` knows which implementation it holds:

- :class:`PaperArmModel`: the paper's two-link arm in closed form (eq. 28-30, Table 2), built
  on the scalar kernels of :mod:`.dynamics` (unchanged).  As the controllers' *nominal* model
  (eq. 2) its :meth:`~RobotModel.bias` is C~(q, dq) dq only: gravity stays in the lumped
  uncertainty D of eq. 3, exactly as today (``bias_includes_gravity`` is False).
- :class:`~.urdf_model.UrdfModel`: any fixed-base serial arm from its URDF, dynamics from
  pinocchio (CRBA, non-linear effects, RNEA, ABA); its nominal ``bias`` is C0 dq + G0.

Every array is per joint in the model's ``joint_names`` order (the URDF's order, which is
ros2_control's order of every array).  Units: rad, rad/s, rad/s^2, N m, kg m^2, m.
"""

import math

import numpy as np

from . import dynamics as paper
from .limits import DEFAULT_TORQUE_LIMIT
from ..names import JOINT_NAMES


class RobotModelError(ValueError):
    """A robot model that cannot be used (bad URDF, floating base, wrong list length, ...)."""


def checked_number(value, field, positive=False, minimum=None, error=RobotModelError,
                   show=repr):
    """
    Return ``value`` as a finite float, or raise ``error`` naming ``field`` (one line).

    Refused: a bool or a non-number (shown with ``show``), an integer beyond the float range,
    NaN or inf, a value <= 0 with ``positive``, a value below ``minimum``.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise error(f'{field}: expected a number, got {show(value)}')
    try:
        value = float(value)
    except OverflowError:
        raise error(f'{field}: must be finite, got a too large integer') from None
    if not math.isfinite(value):
        raise error(f'{field}: must be finite, got {value!r}')
    if positive and value <= 0.0:
        raise error(f'{field}: must be > 0, got {value!r}')
    if minimum is not None and value < minimum:
        raise error(f'{field}: must be >= {minimum}, got {value!r}')
    return value


def per_joint(value, n, field, minimum=None, positive=False):
    """
    Return ``value`` as a float array (n,): one number for every joint or a list of n numbers.

    Raises :class:`RobotModelError` (one line, naming ``field``) for a wrong length, a
    non-number, a non-finite value, or one below ``minimum`` (or <= 0 with ``positive``).
    """
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        values = list(value)
        if len(values) != n:
            raise RobotModelError(f'{field}: expected one number or a list of {n} numbers '
                                  f'(one per joint), got {len(values)}')
    else:
        values = [value] * n
    out = np.empty(n)
    for j, v in enumerate(values):
        out[j] = checked_number(v, f'{field}[{j}]', positive, minimum)
    return out


class RobotModel:
    """
    A serial arm's rigid-body model: the interface every law, plant and view uses.

    Attributes
    ----------
    name : str
        ``'paper_arm'``, ``'ur5'``, ``'panda'`` or the URDF's robot name.
    n : int
        Number of joints.
    joint_names : tuple of str
        In URDF order (the order of every array).
    position_lower, position_upper : ndarray (n,)
        Joint position limits, rad (-inf / inf where none).
    velocity_limit, effort_limit : ndarray (n,)
        Joint velocity (rad/s) and effort (N m) limits (inf where none).
    bias_includes_gravity : bool
        Whether :meth:`bias` contains G(q) (URDF arms) or not (the paper's nominal model).

    """

    name = 'robot'
    n = 0
    joint_names = ()
    bias_includes_gravity = True

    def mass_matrix(self, q):
        """Return M(q), kg m^2, (n, n) (eq. 1, 28)."""
        raise NotImplementedError

    def coriolis(self, q, dq):
        """Return C(q, dq) dq, N m, (n,) (eq. 29)."""
        raise NotImplementedError

    def gravity(self, q):
        """Return G(q), N m, (n,) (eq. 30)."""
        raise NotImplementedError

    def bias(self, q, dq):
        """Return the nominal terms a law cancels (C dq, plus G if ``bias_includes_gravity``)."""
        b = self.coriolis(q, dq)
        return b + self.gravity(q) if self.bias_includes_gravity else b

    def mass_and_bias(self, q, dq):
        """
        Return (M(q), bias(q, dq)) together: what a law's coupling and its estimate use.

        The arrays must not be written to (:class:`~.urdf_model.UrdfModel` hands out the ones
        it remembers for the last two states).
        """
        return self.mass_matrix(q), self.bias(q, dq)

    def forward_dynamics(self, q, dq, tau):
        """Return ddq = M^-1 (tau - C dq - G), rad/s^2: rigid body only (no friction)."""
        return np.linalg.solve(self.mass_matrix(q),
                               np.asarray(tau, float) - self.coriolis(q, dq) - self.gravity(q))

    def inverse_dynamics(self, q, dq, ddq):
        """Return tau = M ddq + C dq + G, N m (rigid body only)."""
        return (self.mass_matrix(q) @ np.asarray(ddq, float) + self.coriolis(q, dq)
                + self.gravity(q))

    def computed_torque(self, q, dq, v):
        """Return M(q) v + bias(q, dq), N m: a law's model-based torque for acceleration v."""
        return self.mass_matrix(q) @ np.asarray(v, float) + self.bias(q, dq)

    def link_poses(self, q):
        """Return {link name: (R 3x3, p 3)} in the base frame (forward kinematics), m."""
        raise NotImplementedError

    def joint_vector(self, value, field):
        """Return ``value`` as an array (n,) or raise a one-line :class:`RobotModelError`."""
        arr = np.asarray(value, dtype=float)
        if arr.shape != (self.n,):
            raise RobotModelError(f'{field}: expected {self.n} values (joints '
                                  f'{", ".join(self.joint_names)}), got shape {arr.shape}')
        return arr

    def describe(self):
        """Return a one-line summary: name, joints and limits."""
        return (f'{self.name}: {self.n} joints {list(self.joint_names)}, effort limit '
                f'{[float(f"{v:.4g}") for v in self.effort_limit]} N m')


def _rot_z(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


#: The paper arm's base_link in the world frame: 90 deg about x (its y axis is the world's z).
_BASE_ROTATION = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


class PaperArmModel(RobotModel):
    """
    The paper's two-link arm (eq. 28-30, Table 2) as a :class:`RobotModel`, in closed form.

    ``rho`` = (1 + model_error) rho(params) (eq. 28); as the nominal model of eq. 2 this is
    :class:`.dynamics.NominalModel`'s rho^ and :meth:`bias` is C~ dq only (gravity, friction
    and the disturbance are in D, eq. 3).  :meth:`gravity` is eq. 30 with that rho (the paper's
    coefficient, not first principles).  Position and velocity limits: none (inf); effort limit
    :data:`~.limits.DEFAULT_TORQUE_LIMIT` unless given.  Kinematics as
    ``config/robots/paper_arm.urdf``: both joints turn about base_link's z, link 2's frame sits
    at l1 along link 1, and base_link is the world frame turned 90 deg about x (the arm's plane
    upright: gravity along base_link's -y is the world's -z); poses are in the world frame.
    """

    name = 'paper_arm'
    n = 2
    bias_includes_gravity = False

    def __init__(self, params=None, model_error=0.0, effort_limit=DEFAULT_TORQUE_LIMIT):
        """Build from :class:`.dynamics.ArmParameters` and a relative model error."""
        self.params = params if params is not None else paper.ArmParameters()
        if not math.isfinite(model_error) or model_error <= -1.0:
            raise RobotModelError(f'model_error must be finite and > -1, got {model_error!r}')
        self.model_error = float(model_error)
        self.nominal = paper.NominalModel.from_params(self.params, self.model_error)
        self.rho = self.nominal.rho
        self.joint_names = tuple(JOINT_NAMES)
        self.link_names = ('base_link', 'link1', 'link2')
        self.position_lower = np.full(2, -np.inf)
        self.position_upper = np.full(2, np.inf)
        self.velocity_limit = np.full(2, np.inf)
        limit = np.inf if effort_limit is None else effort_limit
        self.effort_limit = per_joint(limit, 2, 'effort_limit', positive=True)

    def mass_matrix(self, q):
        """Return M(q) (eq. 28), kg m^2."""
        q2 = float(q[1])
        m11, m12, m22 = paper.mass_matrix(self.rho, math.cos(q2), math.sin(q2))
        return np.array([[m11, m12], [m12, m22]])

    def coriolis(self, q, dq):
        """Return C(q, dq) dq (eq. 29), N m."""
        q2 = float(q[1])
        return np.array(paper.coriolis_dq(self.rho, math.cos(q2), math.sin(q2),
                                          float(dq[0]), float(dq[1])))

    def gravity(self, q):
        """Return G(q) (eq. 30) with this model's rho, N m."""
        q1, q2 = float(q[0]), float(q[1])
        return np.array(paper.gravity(self.rho, self.params.e1, self.params.e2, math.cos(q1),
                                      math.cos(q1 + q2), math.sin(q1 + q2)))

    def forward_dynamics(self, q, dq, tau):
        """Return ddq = M^-1 (tau - C dq - G) (eq. 1 without F and tau_d), rad/s^2."""
        c = self.coriolis(q, dq)
        g = self.gravity(q)
        m11, m12, _, m22 = self.mass_matrix(q).ravel()
        return np.array(paper.solve2(m11, m12, m22, float(tau[0]) - c[0] - g[0],
                                     float(tau[1]) - c[1] - g[1]))

    def link_poses(self, q):
        """Return {link: (R, p)} of base_link, link1, link2 in the world frame, m."""
        q1, q2 = float(q[0]), float(q[1])
        l1 = self.params.l1
        base = _BASE_ROTATION
        return {'base_link': (base.copy(), np.zeros(3)),
                'link1': (base @ _rot_z(q1), np.zeros(3)),
                'link2': (base @ _rot_z(q1 + q2),
                          base @ np.array([l1 * math.cos(q1), l1 * math.sin(q1), 0.0]))}
