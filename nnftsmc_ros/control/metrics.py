"""
Tracking and effort metrics of a run (the paper's eq. 34 and the project's additions).

All functions take arrays with one row per control tick k (t_k = k dt) and one column per
joint, and return one value per joint.
"""

import numpy as np

#: |s| threshold for the reaching time, in the unit of the law's own s.
REACHING_THRESHOLD = 0.01


def rms(error):
    """Return eq. 34's RMS error sqrt(1/n sum_k e_k^2) per joint (rad or rad/s)."""
    error = np.asarray(error, dtype=float)
    return np.sqrt(np.mean(error ** 2, axis=0))


def torque_tv_per_s(tau, dt):
    """
    Return chattering as torque total variation per second, sum_k |tau_k - tau_k-1| / T.

    N m/s per joint, T = n dt the run's duration.
    """
    tau = np.asarray(tau, dtype=float)
    return np.sum(np.abs(np.diff(tau, axis=0)), axis=0) / (tau.shape[0] * dt)


def reaching_time(s, dt, threshold=REACHING_THRESHOLD):
    """Return the first t (s) with |s| < threshold per joint, NaN if never reached."""
    s = np.abs(np.asarray(s, dtype=float))
    out = []
    for j in range(s.shape[1]):
        hits = np.flatnonzero(s[:, j] < threshold)
        out.append(hits[0] * dt if hits.size else float('nan'))
    return np.array(out)


def max_abs_error_last(error, fraction=0.2):
    """Return max |e| over the last ``fraction`` of the run, per joint (rad)."""
    error = np.abs(np.asarray(error, dtype=float))
    start = int(round(error.shape[0] * (1.0 - fraction)))
    return error[start:].max(axis=0)


def control_energy(tau, dt):
    """Return the control energy sum_k tau_k^2 dt per joint, N^2 m^2 s."""
    tau = np.asarray(tau, dtype=float)
    return np.sum(tau ** 2, axis=0) * dt


def summarize(q, dq, tau, qd, dqd, s, dt):
    """Return the benchmark's metric dict (lists per joint; None where undefined)."""
    e1 = np.asarray(q) - np.asarray(qd)
    e2 = np.asarray(dq) - np.asarray(dqd)
    return {
        'rms_position': rms(e1).tolist(),
        'rms_velocity': rms(e2).tolist(),
        'torque_tv_per_s': torque_tv_per_s(tau, dt).tolist(),
        'reaching_time': [None if np.isnan(v) else float(v) for v in reaching_time(s, dt)],
        'max_abs_error_last_20pct': max_abs_error_last(e1).tolist(),
        'control_energy': control_energy(tau, dt).tolist(),
    }
