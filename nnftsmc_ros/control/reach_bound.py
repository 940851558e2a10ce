"""
How fast can a large initial error be removed under the torque limit? (issue 9, goal (b)).

An oracle, not a controller: it knows the true plant (M, C, G, F, tau_d of eq. 1) and drives
one joint j bang-bang -- the largest acceleration toward the reference that the torque limits
allow, then the largest deceleration -- while the other joint o is held on its reference
(stiff computed-torque correction ``ddq_o = ddq_do - 2 w e2_o - w^2 e1_o``, w = 20 1/s).  Per
tick the admissible ddq_j is the interval where both torques of the inverse dynamics

    tau = M(q) ddq + C(q, dq) dq + G(q) + F(dq) + tau_d(dq)                  (eq. 1, N m)

stay within +-limit (where no ddq_j is admissible with joint o on its correction, joint o's
acceleration is moved toward feasibility).  The switch time is found by bisection so that
joint j stops (e2_j = 0) at the edge of the band |e1_j| = ``band``; the reported time is
that stop, i.e. about the least time after which |e1_j| < band can hold (a law has to do
at least as well as bang-bang to beat it; with joint o free to leave its reference it could
borrow joint o's torque through M^-1, which the tracking goal does not allow).

For a double integrator with a constant bound a (no gravity, no coupling), from e0 at rest,
the stop time is 2 sqrt((e0 - band) / a) (:func:`double_integrator_time`, tested).

    python -m nnftsmc_ros.control.reach_bound [--joint J] [--limit L1 L2] [SCENARIO.yaml]
"""

import argparse
import dataclasses
import math
import sys

import numpy as np

from ..arm.dynamics import mass_matrix, PlantModel, rk4_step
from ..arm.scenario import load_scenario

#: 1/s: bandwidth of the other joint's correction toward its reference.
HOLD_OMEGA = 20.0


def double_integrator_time(e0, a, band=0.0, v0=0.0):
    """
    Return the least time (s) to bring x'' = u, |u| <= a, from x = e0 > band, x' = v0 to rest.

    Rest at x = band; v0 < 0 moves toward it (rad, rad/s, rad/s^2).  Bang-bang: the peak
    speed v_p satisfies (v_p^2 - v0^2) / (2 a) + v_p^2 / (2 a) = e0 - band.
    """
    d = e0 - band
    vp = math.sqrt(a * d + 0.5 * v0 * v0)
    return (vp + v0) / a + vp / a if v0 <= 0 else (2.0 * vp + v0) / a


def _interval(row_j, row_o, a_o, n, limit, j, o):
    """Return the interval of ddq_j keeping both torques within +-limit (lo > hi: empty)."""
    lo, hi = -math.inf, math.inf
    for row, lim, k in ((row_j, limit[j], j), (row_o, limit[o], o)):
        # tau_k = row[j] ddq_j + row[o] a_o + n_k, |tau_k| <= lim.
        c = row[o] * a_o + n[k]
        if abs(row[j]) < 1e-12:
            if abs(c) > lim:
                return 1.0, -1.0
            continue
        a1, a2 = (-lim - c) / row[j], (lim - c) / row[j]
        lo, hi = max(lo, min(a1, a2)), min(hi, max(a1, a2))
    return lo, hi


def _feasible(m, n, limit, o, a_o):
    """
    Return the admissible ddq_o nearest to ``a_o`` (rad/s^2).

    The admissible accelerations are the parallelogram M^-1 (box - n), box = the torques
    within +-limit; its ddq_o range spans its four vertices.
    """
    mat = np.array(m)
    corners = [np.linalg.solve(mat, (s1 * limit[0] - n[0], s2 * limit[1] - n[1]))[o]
               for s1 in (-1.0, 1.0) for s2 in (-1.0, 1.0)]
    lo, hi = min(corners), max(corners)
    shrink = 1e-9 * (hi - lo)
    return min(max(a_o, lo + shrink), hi - shrink)


def _run(scenario, j, limit, switch, horizon, band):
    """Bang-bang joint j with the switch at ``switch`` s; return (stop time, e1_j at stop)."""
    model = PlantModel(scenario.params)
    o = 1 - j
    dt = scenario.dt
    x = (scenario.position[0], scenario.position[1],
         scenario.velocity[0], scenario.velocity[1])
    qd, _, _ = scenario.reference.sample(0.0)
    sign = 1.0 if x[j] - qd[j] > 0 else -1.0  # e1_j(0) > 0: accelerate negative first
    for k in range(int(round(horizon / dt))):
        t = k * dt
        qd, dqd, ddqd = scenario.reference.sample(t)
        e1 = (x[0] - qd[0], x[1] - qd[1])
        e2 = (x[2] - dqd[0], x[3] - dqd[1])
        if t >= switch and sign * e2[j] >= 0.0:
            return t, e1[j]
        m11, m12, m22 = mass_matrix(model.rho, math.cos(x[1]), math.sin(x[1]))
        m = ((m11, m12), (m12, m22))
        acc0 = model.acceleration(x[0], x[1], x[2], x[3], 0.0, 0.0)
        n = (-(m11 * acc0[0] + m12 * acc0[1]), -(m12 * acc0[0] + m22 * acc0[1]))
        a_o = ddqd[o] - 2.0 * HOLD_OMEGA * e2[o] - HOLD_OMEGA ** 2 * e1[o]
        lo, hi = _interval(m[j], m[o], a_o, n, limit, j, o)
        if lo > hi:  # joint o cannot keep its correction: its nearest feasible a_o
            a_o = _feasible(m, n, limit, o, a_o)
            lo, hi = _interval(m[j], m[o], a_o, n, limit, j, o)
        a_j = (lo if t < switch else hi) if sign > 0 else (hi if t < switch else lo)
        ddq = [0.0, 0.0]
        ddq[j], ddq[o] = a_j, a_o
        tau = (m11 * ddq[0] + m12 * ddq[1] + n[0], m12 * ddq[0] + m22 * ddq[1] + n[1])
        x = rk4_step(model, x, tau[0], tau[1], dt)
    return None, None


def min_reach_time(scenario, joint, limit=None, band=0.01, horizon=3.0):
    """
    Return the bang-bang stop time (s) of ``joint`` (0 or 1) at |e1| = band, and the switch.

    ``limit`` (N m per joint) defaults to the scenario's ``plant.torque_limit``.
    """
    limit = tuple(limit) if limit is not None else scenario.torque_limit
    qd, _, _ = scenario.reference.sample(0.0)
    side = 1.0 if scenario.position[joint] - qd[joint] > 0 else -1.0
    lo, hi = 0.0, horizon
    for _ in range(30):  # stop error e1_j(switch) grows toward the reference as switch grows
        mid = 0.5 * (lo + hi)
        t, e = _run(scenario, joint, limit, mid, horizon, band)
        if t is None or side * e < band:
            hi = mid
        else:
            lo = mid
    t, e = _run(scenario, joint, limit, lo, horizon, band)
    return t, lo


def main(argv=None):
    """Print the bound for a scenario (default: unseen_far_joint1_rest, joint 1)."""
    p = argparse.ArgumentParser(prog='reach_bound', description=__doc__.split('\n\n')[0])
    p.add_argument('scenario', nargs='?', default='test/data/unseen/unseen_far_joint1_rest.yaml')
    p.add_argument('--joint', type=int, default=1, choices=(1, 2))
    p.add_argument('--limit', type=float, nargs=2, default=None, metavar='N_M')
    p.add_argument('--band', type=float, default=0.01, help='rad')
    args = p.parse_args(argv)
    sc = load_scenario(args.scenario)
    if args.limit:
        sc = dataclasses.replace(sc, torque_limit=tuple(args.limit))
    t, switch = min_reach_time(sc, args.joint - 1, sc.torque_limit, args.band)
    print(f'{sc.name} joint {args.joint}, torque limit {list(sc.torque_limit)} N m: '
          f'bang-bang stop at |e| = {args.band} rad after {t:.3f} s (switch {switch:.3f} s)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
