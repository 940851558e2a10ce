"""
The headless closed loop: one plant, one control law, one scenario, tick by tick, n joints.

Tick k (t_k = k dt): sample the reference at t_k, compute the torque from the state at t_k,
clamp it to the scenario's per-joint torque limit (the paper's arm: ``plant.torque_limit``,
default [400, 200] N m; a URDF arm: its effort limits; arm_sim clamps to the same), hold it
over [t_k, t_k+1) and integrate (RK4).  The ROS nodes run the same steps in the same order
(arm_sim: plant; controller: reference and law), so lockstep over DDS reproduces this loop
exactly.  The arm is the scenario's (``robot:``; absent: the paper's two-link arm, today's
closed-form plant and nominal model); every array has one column per joint, in the model's
joint order.
"""

from dataclasses import dataclass, field
import struct
import time

import numpy as np

from .controllers import make_law
from .metrics import summarize
from ..arm.dynamics import NominalModel, Plant
from ..arm.robot_plant import plant_and_model

#: Blocks of an episode's CSV after ``t``, each with one column per joint (1 ... n).
CSV_BLOCKS = ('q', 'dq', 'tau', 'qd', 'dqd')


def csv_header(n):
    """Return the CSV columns of an n-joint episode: t, q1..qn, dq1..dqn, tau.., qd.., dqd.."""
    return ('t',) + tuple(f'{block}{j + 1}' for block in CSV_BLOCKS for j in range(n))


#: The columns of the paper arm's CSV (two joints).
CSV_HEADER = csv_header(2)


@dataclass
class Episode:
    """Time series of one run: row k is the state, torque and reference at t_k."""

    dt: float
    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    qd: np.ndarray
    dqd: np.ndarray
    s: np.ndarray
    compute_ns: np.ndarray
    wall_s: float = 0.0
    diverged_at: float = None
    extra: dict = field(default_factory=dict)
    cpu_s: float = 0.0  # CPU time of the loop's thread, s (headless runs)

    @property
    def n_joints(self):
        """Return the number of joints (columns of q)."""
        return self.q.shape[1]

    def table(self):
        """Return the rows as an array (ticks, 1 + 5 n) in :func:`csv_header` order."""
        return np.column_stack([self.t, self.q, self.dq, self.tau, self.qd, self.dqd])

    def metrics(self):
        """Return the tracking metrics of :func:`.metrics.summarize` plus timing."""
        out = summarize(self.q, self.dq, self.tau, self.qd, self.dqd, self.s, self.dt)
        us = self.compute_ns / 1000.0
        out['compute_us_p50'] = float(np.percentile(us, 50))
        out['compute_us_p99'] = float(np.percentile(us, 99))
        out['ticks_per_second'] = float(len(self.t) / self.wall_s) if self.wall_s else None
        out['ticks_per_cpu_second'] = float(len(self.t) / self.cpu_s) if self.cpu_s else None
        out['diverged_at'] = self.diverged_at
        return out

    def write_csv(self, path):
        """Write the rows with the header ``t,q1,...,dqdn`` (full float precision)."""
        np.savetxt(path, self.table(), delimiter=',', header=','.join(csv_header(self.n_joints)),
                   comments='', fmt='%.17g')


def read_csv(path):
    """Read a CSV written by :meth:`Episode.write_csv` into an array (ticks, 1 + 5 n)."""
    with open(path, 'r', encoding='utf-8') as f:
        header = f.readline().strip().split(',')
    n = (len(header) - 1) // len(CSV_BLOCKS)
    if n < 1 or tuple(header) != csv_header(n):
        raise ValueError(f'{path}: unexpected header {header}')
    return np.loadtxt(path, delimiter=',', skiprows=1, ndmin=2)


def build_law(scenario, name, gains=None, compensator=None, saturation=None):
    """
    Return the law ``name`` with the scenario's nominal model (eq. 2).

    The paper's arm (no ``robot:``): rho^ = (1 + model_error) rho, the closed form (the
    laws' fast path), told the scenario's ``plant.torque_limit``.  A URDF arm: the nominal
    :class:`~nnftsmc_ros.arm.robot_model.RobotModel` of
    :func:`~nnftsmc_ros.arm.robot_plant.plant_and_model` (no payload, links scaled by
    1 + model_error), told the plant's clamp (the URDF's effort limits unless the scenario
    sets ``plant.torque_limit``).  The time-delay estimate of tde_nnftsmc / ddpg_nnftsmc uses
    the clamped torque (``controllers.AppliedTorque``).  ``saturation``: the output stage at
    that limit (``controllers.make_law``; None: the arm's default).
    """
    if getattr(scenario, 'robot', None) is None:
        nominal = NominalModel.from_params(scenario.params, scenario.model_error)
        limit = scenario.torque_limit
    else:
        plant, nominal = plant_and_model(scenario)
        limit = plant.torque_limit
        limit = None if limit is None else [float(v) for v in limit]
    return make_law(name, nominal, scenario.dt, gains, compensator, limit, saturation)


def build_plant(scenario):
    """Return the scenario's true plant (its torque limit included), reset to its initial state."""
    if getattr(scenario, 'robot', None) is None:
        plant = Plant(scenario.params, scenario.dt, scenario.torque_limit)
        plant.reset(scenario.position, scenario.velocity)
        return plant
    return plant_and_model(scenario)[0]


def run_episode(scenario, law, progress=None, steps=None):
    """
    Run ``law`` on ``scenario`` headless and return the :class:`Episode`.

    ``progress(k, n)`` is called every 1000 ticks if given.  ``wall_s`` and ``cpu_s`` (the
    loop thread's CPU time, the figure to read on a shared machine) time the loop.  A law that
    produces a non-finite torque ends the run there (``diverged_at`` = that time, rows
    truncated).  A law with ``set_applied`` (a time-delay estimate) is handed the torque the
    plant applied (the clamped one) after each tick, as the controller node hands it the
    state's effort.  The plant (either kind: ``position``, ``velocity``, ``step_joints``)
    holds n joints.
    """
    plant = build_plant(scenario)
    law.reset()
    n = scenario.steps if steps is None else int(steps)
    joints = law.n
    dt = scenario.dt
    rows = np.empty((n, 1 + 6 * joints))  # t, the CSV blocks, then s: one row per tick
    # A row's floats written into its bytes (half the cost of rows[k] = tuple).
    put, row_bytes = struct.Struct(f'{rows.shape[1]}d').pack_into, rows.strides[0]
    compute_ns = np.empty(n, dtype=np.int64)
    sample = scenario.reference.sample
    clock = time.perf_counter_ns
    diverged = None
    set_applied = getattr(law, 'set_applied', None)
    step = plant.step_joints
    ndarray = np.ndarray
    cpu = time.thread_time()
    start = time.perf_counter()
    k = 0
    for k in range(n):
        t = k * dt
        qd, dqd, ddqd = sample(t)
        q, dq = plant.position, plant.velocity
        c0 = clock()
        tau = law.compute(t, q, dq, qd, dqd, ddqd)
        compute_ns[k] = clock() - c0
        try:
            tau = step(tau)
        except ValueError:
            diverged = t
            break
        if type(tau) is ndarray:  # a URDF arm's applied torque: floats are cheaper below
            tau = tau.tolist()
        if set_applied is not None:
            set_applied(tau)
        put(rows, k * row_bytes, t, *q, *dq, *tau, *qd, *dqd, *law.s)
        if progress is not None and k % 1000 == 0:
            progress(k, n)
    else:
        k = n
    wall = time.perf_counter() - start
    cpu = time.thread_time() - cpu
    rows, compute_ns = rows[:k], compute_ns[:k]
    blocks = [rows[:, 1 + b * joints:1 + (b + 1) * joints] for b in range(len(CSV_BLOCKS) + 1)]
    return Episode(dt, rows[:, 0], *blocks, compute_ns, wall, diverged, cpu_s=cpu)
