"""
The headless closed loop: one plant, one control law, one scenario, tick by tick.

Tick k (t_k = k dt): sample the reference at t_k, compute the torque from the state at t_k,
clamp it to the scenario's per-joint torque limit (``plant.torque_limit``, default [400, 200]
N m; arm_sim clamps to the same), hold it over [t_k, t_k+1) and integrate (RK4).  The ROS
nodes run the same steps in the same order (arm_sim: plant; controller: reference and law), so
lockstep over DDS reproduces this loop exactly.
"""

from dataclasses import dataclass, field
import time

import numpy as np

from .controllers import make_law
from .metrics import summarize
from ..arm.dynamics import NominalModel, Plant

CSV_HEADER = ('t', 'q1', 'q2', 'dq1', 'dq2', 'tau1', 'tau2', 'qd1', 'qd2', 'dqd1', 'dqd2')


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

    def table(self):
        """Return the rows as an array (n, 11) in :data:`CSV_HEADER` order."""
        return np.column_stack([self.t, self.q, self.dq, self.tau, self.qd, self.dqd])

    def metrics(self):
        """Return the tracking metrics of :func:`.metrics.summarize` plus timing."""
        out = summarize(self.q, self.dq, self.tau, self.qd, self.dqd, self.s, self.dt)
        us = self.compute_ns / 1000.0
        out['compute_us_p50'] = float(np.percentile(us, 50))
        out['compute_us_p99'] = float(np.percentile(us, 99))
        out['ticks_per_second'] = float(len(self.t) / self.wall_s) if self.wall_s else None
        out['diverged_at'] = self.diverged_at
        return out

    def write_csv(self, path):
        """Write the rows with the header ``t,q1,...,dqd2`` (full float precision)."""
        np.savetxt(path, self.table(), delimiter=',', header=','.join(CSV_HEADER),
                   comments='', fmt='%.17g')


def read_csv(path):
    """Read a CSV written by :meth:`Episode.write_csv` into an array (n, 11)."""
    with open(path, 'r', encoding='utf-8') as f:
        header = f.readline().strip().split(',')
    if tuple(header) != CSV_HEADER:
        raise ValueError(f'{path}: unexpected header {header}')
    return np.loadtxt(path, delimiter=',', skiprows=1, ndmin=2)


def build_law(scenario, name, gains=None, compensator=None):
    """
    Return the law ``name`` with the scenario's nominal model rho^ = (1 + err) rho.

    The law is told the scenario's ``plant.torque_limit`` (the time-delay estimate of
    tde_nnftsmc / ddpg_nnftsmc uses the clamped torque, ``controllers.AppliedTorque``).
    """
    nominal = NominalModel.from_params(scenario.params, scenario.model_error)
    return make_law(name, nominal, scenario.dt, gains, compensator, scenario.torque_limit)


def build_plant(scenario):
    """Return the scenario's plant (its torque limit included), reset to its initial state."""
    plant = Plant(scenario.params, scenario.dt, scenario.torque_limit)
    plant.reset(scenario.position, scenario.velocity)
    return plant


def run_episode(scenario, law, progress=None, steps=None):
    """
    Run ``law`` on ``scenario`` headless and return the :class:`Episode`.

    ``progress(k, n)`` is called every 1000 ticks if given.  A law that produces a
    non-finite torque ends the run there (``diverged_at`` = that time, rows truncated).  A law
    with ``set_applied`` (a time-delay estimate) is handed the torque the plant applied (the
    clamped one) after each tick, as the controller node hands it the state's effort.
    """
    plant = build_plant(scenario)
    law.reset()
    n = scenario.steps if steps is None else int(steps)
    dt = scenario.dt
    rows = np.empty((n, 11))
    s = np.empty((n, 2))
    compute_ns = np.empty(n, dtype=np.int64)
    sample = scenario.reference.sample
    clock = time.perf_counter_ns
    diverged = None
    set_applied = getattr(law, 'set_applied', None)
    start = time.perf_counter()
    k = 0
    for k in range(n):
        t = k * dt
        qd, dqd, ddqd = sample(t)
        x = plant.x
        c0 = clock()
        tau1, tau2 = law.compute(t, (x[0], x[1]), (x[2], x[3]), qd, dqd, ddqd)
        compute_ns[k] = clock() - c0
        try:
            tau1, tau2 = plant.step(tau1, tau2)
        except ValueError:
            diverged = t
            break
        if set_applied is not None:
            set_applied(tau1, tau2)
        rows[k] = (t, x[0], x[1], x[2], x[3], tau1, tau2, qd[0], qd[1], dqd[0], dqd[1])
        s[k] = law.s
        if progress is not None and k % 1000 == 0:
            progress(k, n)
    else:
        k = n
    wall = time.perf_counter() - start
    rows, s, compute_ns = rows[:k], s[:k], compute_ns[:k]
    return Episode(dt, rows[:, 0], rows[:, 1:3], rows[:, 3:5], rows[:, 5:7], rows[:, 7:9],
                   rows[:, 9:11], s, compute_ns, wall, diverged)
