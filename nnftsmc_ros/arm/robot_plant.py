"""
The n-joint plant of URDF arms (issue 22): the true arm differs from the nominal model.

The true plant is a perturbed copy of the URDF model (:meth:`.urdf_model.UrdfModel.perturbed`:
a payload on the last link, an error on the link inertias) with, per joint, viscous friction
b dq, Coulomb friction f sgn(dq) (eq. 31) and the disturbance d sin(dq) (eq. 32)::

    M(q) ddq + C(q, dq) dq + G(q) + b dq + f sgn(dq) + d sin(dq) = tau        (eq. 1)

``pin.aba`` gives ddq of the rigid body for tau - b dq - f sgn(dq) - d sin(dq) (it ignores the
URDF's damping and friction, so they are applied here).  :class:`RobotPlant` integrates with
the RK4 scheme of :func:`.dynamics.rk4_step` (torque held over dt, zero-order hold), clamps the
command to the effort limit and counts the clamps.  Position and velocity limits are not
enforced by the plant (no joint stops); they are the model's, for trajectories and checks.

The common surface of :class:`RobotPlant` and the paper arm's :class:`.dynamics.Plant`
(unchanged, the measured fast path): ``n``, ``joint_names``, ``dt``, ``reset(position,
velocity)``, ``position``, ``velocity`` (tuples of n floats), ``x`` (the whole state, q then dq,
settable: a step can be undone), ``clamp_joints(tau)`` and ``step_joints(tau)`` (a sequence of
n torques, N m; returns the applied torque).

:class:`BatchRobotPlant` steps many arms for training: the RK4 stage arithmetic vectorised
over the arms, pinocchio's batched ``abaInParallel`` for the arms that share a true model.
:func:`plant_and_model` builds (true plant, nominal :class:`~.robot_model.RobotModel`) from a
scenario.
"""

from dataclasses import dataclass
import math
import struct

import numpy as np

from .robot_model import per_joint, RobotModelError


def rk4_arrays(acceleration, q, w, tau, dt):
    """
    Advance (q, dq) by dt (s) with RK4, torque held: :func:`.dynamics.rk4_step` on arrays.

    ``acceleration(q, dq, tau)`` returns ddq; q, w are arrays (n,) or (K, n).
    """
    h = 0.5 * dt
    a = acceleration(q, w, tau)
    k2 = w + h * a
    b = acceleration(q + h * w, k2, tau)
    k3 = w + h * b
    c = acceleration(q + h * k2, k3, tau)
    k4 = w + dt * c
    d = acceleration(q + dt * k3, k4, tau)
    s = dt / 6.0
    return (q + s * (w + 2.0 * k2 + 2.0 * k3 + k4),
            w + s * (a + 2.0 * b + 2.0 * c + d))


@dataclass(frozen=True)
class RobotPlantParameters:
    """
    How the true URDF arm differs from its nominal model (a scenario's ``plant:``).

    Attributes
    ----------
    payload_mass : float
        kg, added to the last link.
    payload_com : tuple
        Payload centre of mass in the last joint's frame, m.
    payload_inertia : tuple
        Payload rotational inertia about its centre of mass (Ixx, Iyy, Izz), kg m^2.
    inertia_error : float or tuple
        The true links' masses and inertias are (1 + e) times the URDF's (one per link).
    viscous, friction : float, tuple or None
        Viscous b (N m s/rad) and Coulomb f (N m) friction per joint; None: the URDF's
        ``<dynamics damping friction>``.
    disturbance_amplitude : float or tuple
        d of d sin(dq) (eq. 32) per joint, N m.

    """

    payload_mass: float = 0.0
    payload_com: tuple = (0.0, 0.0, 0.0)
    payload_inertia: tuple = (0.0, 0.0, 0.0)
    inertia_error: object = 0.0
    viscous: object = None
    friction: object = None
    disturbance_amplitude: object = 0.0


def _loss_terms(viscous, friction, disturbance):
    """Return the non-zero terms of b dq + f sgn(dq) + d sin(dq) as (coefficient, function)."""
    return tuple((c, fn) for c, fn in ((viscous, None), (friction, np.sign),
                                       (disturbance, np.sin)) if c.any())


def _drive(terms, tau, dq):
    """Return tau - b dq - f sgn(dq) - d sin(dq) (eq. 1, 31, 32) from :func:`_loss_terms`."""
    for c, fn in terms:
        tau = tau - c * (dq if fn is None else fn(dq))
    return tau


def _friction_arrays(model, params):
    """Return (b, f, d) arrays (n,) of the plant: scenario values or the URDF's."""
    n = model.n
    b = model.damping.copy() if params.viscous is None else per_joint(
        params.viscous, n, 'plant.viscous', minimum=0.0)
    f = model.friction.copy() if params.friction is None else per_joint(
        params.friction, n, 'plant.friction', minimum=0.0)
    d = per_joint(params.disturbance_amplitude, n, 'plant.disturbance_amplitude')
    return b, f, d


def _torque_limit(model, torque_limit):
    """Return the clamp limit (n,) (default: the URDF's effort limits) or None."""
    if isinstance(torque_limit, str) and torque_limit == 'urdf':
        return model.effort_limit.copy()
    if torque_limit is None:
        return None
    return per_joint(torque_limit, model.n, 'torque_limit', positive=True)


class RobotPlant:
    """
    One simulated URDF arm: state (q, dq), RK4 at dt with ZOH torque, clamp and count.

    Parameters
    ----------
    model : UrdfModel
        The nominal URDF model; the true arm is ``model.perturbed(...)`` with ``params``.
    params : RobotPlantParameters
        Payload, inertia error, friction, disturbance.
    dt : float
        Integration step, s.
    torque_limit : 'urdf', float, sequence of n or None
        Clamp limit per joint, N m (default the URDF's effort limits; None: no clamp).

    """

    def __init__(self, model, params=None, dt=0.001, torque_limit='urdf'):
        """Build the true arm at rest at q = 0 (clamped into the position limits)."""
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
            raise RobotModelError(f'dt must be finite and > 0, got {dt!r}')
        self.params = params if params is not None else RobotPlantParameters()
        p = self.params
        self.nominal = model
        self.true_model = model.perturbed(p.payload_mass, p.payload_com, p.payload_inertia,
                                          p.inertia_error)
        self.n = model.n
        self.joint_names = model.joint_names
        self.dt = float(dt)
        self.viscous, self.friction, self.disturbance = _friction_arrays(model, p)
        self._terms = _loss_terms(self.viscous, self.friction, self.disturbance)
        self.torque_limit = _torque_limit(model, torque_limit)
        self._pin = self.true_model.pin
        self._m, self._d = self.true_model.model, self.true_model.data
        self._to_pin = self.true_model.pin_q if self.true_model.continuous else None
        from ..control import kernels  # numba: URDF arms only (the paper arm never loads it)
        kernels.ensure_warm('plant')
        self._kernels = kernels
        self._aba = self._pin.aba
        # The packed state of the compiled step (kernels.PLANT_ROWS): q, dq, the held torque,
        # the limits, an RK4 stage's q, dq, drive (ABA's inputs, views below), the stages'
        # work, the loss coefficients b, f, d.
        self._p = np.zeros((len(kernels.PLANT_ROWS), self.n))
        self._p[14:17] = self.viscous, self.friction, self.disturbance
        self._q, self._w, self._tau = self._p[0], self._p[1], self._p[2]
        self._views = tuple(self._p[5:8])
        self._pack_tau = struct.Struct(f'{self.n}d').pack_into
        self.torque_limit = self._limit  # into the packed rows
        self.clamped = 0
        self.clamped_joints = np.zeros(self.n, dtype=np.int64)
        # The kernels' machine code, bound once (the same types every step: ABA's ddq is a
        # float64 vector like these rows; kernels.entry_point).
        row = self._p[0]
        self._begin = kernels.entry_point(kernels.plant_begin, self._p, True, self.clamped_joints)
        self._stage = kernels.entry_point(kernels.plant_stage, 1, row, self._p, float(dt))
        self._finish = kernels.entry_point(kernels.plant_finish, row, self._p, float(dt))
        self.q = np.clip(np.zeros(self.n), model.position_lower, model.position_upper)
        self.dq = np.zeros(self.n)

    def reset(self, position, velocity):
        """Set the state: position (rad), velocity (rad/s), n values each; clear the counts."""
        q = self.true_model.joint_vector(position, 'initial position')
        dq = self.true_model.joint_vector(velocity, 'initial velocity')
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))):
            raise RobotModelError('initial state must be finite')
        self.q, self.dq = q, dq
        self.clamped = 0
        self.clamped_joints[:] = 0

    @property
    def q(self):
        """Joint positions, rad (a new array (n,))."""
        return np.array(self._q)

    @q.setter
    def q(self, value):
        self._q[:] = np.array(value, dtype=np.float64).reshape(self.n)

    @property
    def dq(self):
        """Joint velocities, rad/s (a new array (n,))."""
        return np.array(self._w)

    @dq.setter
    def dq(self, value):
        self._w[:] = np.array(value, dtype=np.float64).reshape(self.n)

    @property
    def torque_limit(self):
        """Clamp limit per joint, N m (array (n,)), or None: settable (arm_sim's parameter)."""
        return self._limit

    @torque_limit.setter
    def torque_limit(self, value):
        self._limit = None if value is None else np.array(value, dtype=float)
        self._lower = None if value is None else -self._limit
        p = getattr(self, '_p', None)
        if p is not None and value is not None:
            p[3], p[4] = self._lower, self._limit

    @property
    def x(self):
        """Return the state as one tuple (q_1 .. q_n, dq_1 .. dq_n), as ``dynamics.Plant.x``."""
        return tuple(self._q.tolist() + self._w.tolist())

    @x.setter
    def x(self, value):
        """Set the whole state (2 n floats: positions rad, then velocities rad/s), e.g. undo."""
        value = np.array(value, dtype=float)
        if value.shape != (2 * self.n,):
            raise RobotModelError(f'state: expected {2 * self.n} values, got shape '
                                  f'{value.shape}')
        self.q, self.dq = value[:self.n], value[self.n:]

    @property
    def position(self):
        """Joint positions, rad (tuple of n floats)."""
        return tuple(self._q.tolist())

    @property
    def velocity(self):
        """Joint velocities, rad/s (tuple of n floats)."""
        return tuple(self._w.tolist())

    def acceleration(self, q, dq, tau):
        """Return ddq of eq. 1: ABA for tau - b dq - f sgn(dq) - d sin(dq), rad/s^2."""
        if self._to_pin is not None:
            q = self._to_pin(q)
        return self._pin.aba(self._m, self._d, q, dq, _drive(self._terms, tau, dq))

    def clamp_joints(self, tau):
        """Return (applied torque (n,), which joints were clamped (n,) bool)."""
        tau = np.asarray(tau, dtype=float)
        if self.torque_limit is None:
            return tau, np.zeros(self.n, dtype=bool)
        out = np.minimum(np.maximum(tau, self._lower), self.torque_limit)
        return out, out != tau

    def _torques(self, tau):
        """Return tau as a list of n finite floats, or raise RobotModelError (one line)."""
        try:
            values = [float(t) for t in tau] if isinstance(tau, (tuple, list)) else None
        except (TypeError, ValueError):
            values = None
        if values is None or len(values) != self.n:
            values = self.true_model.joint_vector(tau, 'torque').tolist()
        if not all(map(math.isfinite, values)):
            raise RobotModelError(f'torque must be finite, got {values}')
        return values

    def step_joints(self, tau):
        """
        Hold tau (n torques, N m) over one dt and integrate (RK4); return the applied torque.

        A wrong length or a non-finite value raises RobotModelError, the state untouched.
        The RK4 stages of :func:`rk4_arrays` and the drive tau - b dq - f sgn(dq) - d sin(dq)
        in the compiled kernels of :mod:`nnftsmc_ros.control.kernels` (the same operations in
        the same order: the same floats), ``pin.aba`` for each stage (doc/speed.md).
        """
        held = self._tau
        try:  # a sequence of n numbers: straight into the held torque
            if type(tau) is tuple or type(tau) is list:
                self._pack_tau(held, 0, *tau)  # the floats' bytes (cheaper than held[:] =)
            elif type(tau) is np.ndarray and len(tau) == self.n:
                held[:] = tau
            else:
                raise TypeError
        except (TypeError, ValueError, struct.error):
            held[:] = self._torques(tau)
        p = self._p
        hits = self._begin(p, self._limit is not None, self.clamped_joints)
        if hits < 0:
            self._torques(held)  # raises, naming the values
        if hits:
            self.clamped += 1
        aba, m, d, dt, stage = self._aba, self._m, self._d, self.dt, self._stage
        qs, ws, drive = self._views
        if self._to_pin is None:
            stage(1, aba(m, d, qs, ws, drive), p, dt)
            stage(2, aba(m, d, qs, ws, drive), p, dt)
            stage(3, aba(m, d, qs, ws, drive), p, dt)
            self._finish(aba(m, d, qs, ws, drive), p, dt)
        else:  # continuous joints: pinocchio's (cos, sin) configuration
            to_pin = self._to_pin
            for k in (1, 2, 3):
                stage(k, aba(m, d, to_pin(qs), ws, drive), p, dt)
            self._finish(aba(m, d, to_pin(qs), ws, drive), p, dt)
        return held.copy()

    def energy(self):
        """Return the true arm's kinetic plus potential energy, J."""
        return self.true_model.energy(self.q, self.dq)


def _model_key(params):
    """Return what makes two arms' true rigid-body models the same (payload, inertia error)."""
    return (float(params.payload_mass), tuple(np.ravel(params.payload_com).tolist()),
            tuple(np.ravel(params.payload_inertia).tolist()),
            tuple(np.ravel(params.inertia_error).tolist()))


class BatchRobotPlant:
    """
    K URDF arms stepped at once, each with its own :class:`RobotPlantParameters`.

    The RK4 stage arithmetic, friction and clamps run on (K, n) arrays.  Arms whose true
    rigid-body model is the same (same payload and inertia error; friction and disturbance may
    differ) share one ``pin.abaInParallel`` call per RK4 stage (pinocchio's batched ABA over a
    ``ModelPool``, ``threads`` OpenMP threads); an arm alone in its group is a plain
    ``pin.aba`` call.  The states agree with K :class:`RobotPlant` to 1e-12 relative (the
    batched ABA is not bit for bit the single one: accelerations differ by ~1e-13;
    test/test_robot_plant.py).
    """

    def __init__(self, model, params, dt=0.001, torque_limit='urdf', threads=1):
        """Build one true arm per entry of ``params`` (a sequence), all at rest."""
        params = list(params)
        if not params:
            raise RobotModelError('BatchRobotPlant needs at least one arm')
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
            raise RobotModelError(f'dt must be finite and > 0, got {dt!r}')
        self.k, self.n, self.dt = len(params), model.n, float(dt)
        self.threads = max(1, int(threads))
        losses = [_friction_arrays(model, p) for p in params]
        self.viscous, self.friction, self.disturbance = (
            np.stack([arm[i] for arm in losses]) for i in range(3))
        self._terms = _loss_terms(self.viscous, self.friction, self.disturbance)
        self.torque_limit = _torque_limit(model, torque_limit)
        groups = {}
        for i, p in enumerate(params):
            groups.setdefault(_model_key(p), []).append(i)
        self._groups = []
        for rows in groups.values():
            p = params[rows[0]]
            true = model.perturbed(p.payload_mass, p.payload_com, p.payload_inertia,
                                   p.inertia_error)
            pool = true.pin.ModelPool(true.model, self.threads) if len(rows) > 1 else None
            index = slice(None) if len(rows) == self.k else np.array(rows)
            self._groups.append((index if pool is not None else rows[0], true, pool))
        start = np.clip(np.zeros(self.n), model.position_lower, model.position_upper)
        self.q = np.tile(start, (self.k, 1))
        self.dq = np.zeros((self.k, self.n))
        self.clamped = np.zeros(self.k, dtype=np.int64)

    @property
    def groups(self):
        """Return the number of distinct true models (batched ABA calls per RK4 stage)."""
        return len(self._groups)

    def reset(self, position, velocity):
        """Set the states from arrays (K, n): rad, rad/s."""
        self.q = np.array(position, dtype=float).reshape(self.k, self.n)
        self.dq = np.array(velocity, dtype=float).reshape(self.k, self.n)
        self.clamped[:] = 0

    def acceleration(self, q, dq, tau):
        """Return ddq (K, n) of eq. 1 for every arm."""
        drive = _drive(self._terms, tau, dq)
        out = np.empty_like(q)
        for index, true, pool in self._groups:
            pin, qi = true.pin, true.pin_q(q[index])
            if pool is None:
                out[index] = pin.aba(true.model, true.data, qi, dq[index], drive[index])
            else:
                out[index] = pin.abaInParallel(self.threads, pool, qi.T, dq[index].T,
                                               drive[index].T).reshape(self.n, -1).T
        return out

    def step(self, tau):
        """Hold tau (K, n) N m over dt for every arm (RK4); return the applied torque (K, n)."""
        tau = np.asarray(tau, dtype=float).reshape(self.k, self.n)
        if self.torque_limit is not None:
            clipped = np.minimum(np.maximum(tau, -self.torque_limit), self.torque_limit)
            self.clamped += np.any(clipped != tau, axis=1)
            tau = clipped
        self.q, self.dq = rk4_arrays(self.acceleration, self.q, self.dq, tau, self.dt)
        return tau

    @property
    def state(self):
        """States as an array (K, 2 n): q then dq."""
        return np.concatenate([self.q, self.dq], axis=1)


def plant_and_model(scenario):
    """
    Return (true plant, nominal :class:`~.robot_model.RobotModel`) of a scenario, plant reset.

    The paper's arm (no ``robot:``): ``dynamics.Plant(params, dt, torque_limit)`` as
    ``control.simulate.build_plant`` builds it, and :class:`~.robot_model.PaperArmModel` with
    rho^ = (1 + model_error) rho (bias C~ dq only).  A URDF arm: :class:`RobotPlant` (payload,
    inertia error, friction, disturbance of ``scenario.robot_plant``) and the URDF model with
    its links scaled by (1 + model_error) (no payload: the nominal model does not know it).
    """
    if scenario.robot is None:
        from .dynamics import Plant
        from .robot_model import PaperArmModel
        plant = Plant(scenario.params, scenario.dt, scenario.torque_limit)
        plant.reset(scenario.position, scenario.velocity)
        return plant, PaperArmModel(scenario.params, scenario.model_error,
                                    scenario.torque_limit)
    from .urdf_model import UrdfModel
    urdf = UrdfModel.load(scenario.robot.source)
    limit = scenario.torque_limit
    plant = RobotPlant(urdf, scenario.robot_plant, scenario.dt, limit)
    plant.reset(scenario.position, scenario.velocity)
    return plant, urdf.perturbed(inertia_error=scenario.model_error)
