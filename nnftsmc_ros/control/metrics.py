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
    """
    Return the first-entry reaching time per joint: the first t_k (s) with |s_k| < threshold.

    NaN if never reached.  A joint that enters the band and leaves it again still counts
    from its first entry; :func:`reaching_time_stays` is the time after which it stays.
    """
    s = np.abs(np.asarray(s, dtype=float))
    out = []
    for j in range(s.shape[1]):
        hits = np.flatnonzero(s[:, j] < threshold)
        out.append(hits[0] * dt if hits.size else float('nan'))
    return np.array(out)


#: The first-entry reaching time under its explicit name (``reaching_time`` in results.json).
reaching_time_first = reaching_time


def reaching_time_stays(s, dt, threshold=REACHING_THRESHOLD):
    """
    Return the "enters and stays" reaching time per joint, in s.

    The first t_k after which |s_i| < threshold for every i >= k up to the end of the run
    (the finite-time convergence to the sliding surface s = 0 that eq. 9-13's laws claim,
    measured).  NaN if |s| is not below the threshold at the last tick (not settled).
    """
    s = np.abs(np.asarray(s, dtype=float))
    out = []
    for j in range(s.shape[1]):
        below = s[:, j] < threshold  # NaN compares False: a NaN tick is outside the band
        if not below.size or not below[-1]:
            out.append(float('nan'))
            continue
        outside = np.flatnonzero(~below)
        out.append((outside[-1] + 1 if outside.size else 0) * dt)
    return np.array(out)


def max_abs_torque(tau):
    """Return the peak torque max_k |tau_k| per joint, N m (NaN for an empty run)."""
    tau = np.abs(np.asarray(tau, dtype=float))
    if tau.shape[0] == 0:
        return np.full(tau.shape[1], np.nan)
    return tau.max(axis=0)


def max_abs_error_last(error, fraction=0.2):
    """Return max |e| over the last ``fraction`` of the run, per joint (rad)."""
    error = np.abs(np.asarray(error, dtype=float))
    start = int(round(error.shape[0] * (1.0 - fraction)))
    return error[start:].max(axis=0)


def control_energy(tau, dt):
    """Return the control energy sum_k tau_k^2 dt per joint, N^2 m^2 s."""
    tau = np.asarray(tau, dtype=float)
    return np.sum(tau ** 2, axis=0) * dt


def _or_none(values):
    return [None if np.isnan(v) else float(v) for v in values]


def summarize(q, dq, tau, qd, dqd, s, dt):
    """
    Return the benchmark's metric dict (lists per joint; None where undefined).

    ``reaching_time`` is the first entry into |s| < 0.01, ``reaching_time_stays`` the time
    after which |s| stays below it; ``max_abs_torque`` the peak |tau| (N m).
    """
    e1 = np.asarray(q) - np.asarray(qd)
    e2 = np.asarray(dq) - np.asarray(dqd)
    return {
        'rms_position': rms(e1).tolist(),
        'rms_velocity': rms(e2).tolist(),
        'torque_tv_per_s': torque_tv_per_s(tau, dt).tolist(),
        'reaching_time': _or_none(reaching_time(s, dt)),
        'reaching_time_stays': _or_none(reaching_time_stays(s, dt)),
        'max_abs_error_last_20pct': max_abs_error_last(e1).tolist(),
        'control_energy': control_energy(tau, dt).tolist(),
        'max_abs_torque': _or_none(max_abs_torque(tau)),
    }
