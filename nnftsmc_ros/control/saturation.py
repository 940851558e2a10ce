"""
The output stage of a law at the effort limits: which torque to send when the law asks more.

The plant clamps each joint on its own (``kernels.clamp_torque``): beyond a limit the arm gets
tau_j = +-limit_j on that joint and the law's torque on the others, so the nominal
acceleration M~^-1 (tau - bias~) (eq. 2) is not the one the law asked for.  Through the
coupled inertia (Panda's nearly coaxial joints 1 and 3, UR5's parallel joints 2-4) a strong
joint's start-up torque then throws a weak wrist past its own limit (doc/n_joints_training.md,
"The start-up transient").  Three stages, one per value of :data:`SATURATION_MODES`:

- ``'clamp'``: the torque as the law gives it (the plant clips it joint by joint; the paper's
  arm and every law so far);
- ``'scale'``: tau = h + s (tau_law - h), h = bias~ = C~ dq + G~ (N m), with the largest s in
  [0, 1] that keeps every joint within its limit (:func:`scale_into_limits`): the nominal
  acceleration keeps its direction, its size shrinks;
- ``'allocate'``: tau = argmin (tau - tau_law)^T M~^-1 (tau - tau_law) subject to lower <=
  tau <= upper (:func:`allocate_within_limits`): the achievable nominal acceleration nearest
  the one asked for in the kinetic-energy metric, (a - a_law)^T M~ (a - a_law) (Gauss's
  least constraint).  The Euclidean ||M~^-1 (tau - tau_law)||^2 was measured too and lost
  (doc/n_joints_training.md, "A start-up within every joint's limit").

Both change nothing when no joint is beyond its limit (the law's torque is returned as it
is).  M~ and bias~ are the nominal model's terms the law already evaluated this tick
(pinocchio's CRBA and non-linear effects on URDF arms); no rigid-body dynamics here.
"""

import numpy as np

#: The output stages (:func:`limit_torque`).
SATURATION_MODES = ('clamp', 'scale', 'allocate')


def check_saturation(value, field='saturation'):
    """Return ``value`` if it names an output stage, else raise a one-line ValueError."""
    if not isinstance(value, str) or value not in SATURATION_MODES:
        raise ValueError(f'{field} must be one of {", ".join(SATURATION_MODES)}, got {value!r}')
    return value


def within(tau, lower, upper):
    """Return whether every joint's torque lies in [lower, upper] (arrays (n,), N m)."""
    return bool(np.all(tau >= lower) and np.all(tau <= upper))


def scale_into_limits(tau, bias, lower, upper):
    """
    Return h + s (tau - h) (N m) with the largest s in [0, 1] within [lower, upper].

    h = ``bias`` (bias~ = C~ dq + G~, the torque of zero nominal acceleration), so that the
    nominal acceleration M~^-1 (tau - h) keeps its direction.  If h itself is beyond a joint's
    limit no s keeps the direction: the clamped tau is returned (as the plant would apply).
    """
    tau, h = np.asarray(tau, dtype=float), np.asarray(bias, dtype=float)
    if within(tau, lower, upper):
        return tau
    if not within(h, lower, upper):
        return np.clip(tau, lower, upper)
    d = tau - h
    s = 1.0
    with np.errstate(divide='ignore', invalid='ignore'):
        room = np.where(d > 0.0, (upper - h) / d, np.where(d < 0.0, (lower - h) / d, np.inf))
    s = min(s, float(np.min(room)))
    # Rounding may leave h + s d one unit in the last place beyond a limit: clip that.
    return np.clip(h + max(s, 0.0) * d, lower, upper)


def allocate_within_limits(tau, weight, lower, upper, iterations=None):
    """
    Return argmin (x - tau)^T W (x - tau) over lower <= x <= upper (N m), W = ``weight``.

    W symmetric positive definite (n, n); :func:`limit_torque` passes M~^-1, so that the
    objective is (a_x - a_tau)^T M~ (a_x - a_tau), a = M~^-1 (tau - bias~) the nominal
    acceleration: the acceleration error measured in the arm's kinetic-energy metric (Gauss's
    principle of least constraint: the achievable motion nearest the asked one, each joint's
    acceleration weighed by the inertia it moves).  A primal active-set method for a strictly
    convex QP with box constraints (Nocedal & Wright, "Numerical Optimization", 16.5),
    started from the clamped tau: solve the free joints with the bound ones fixed; step to the
    first bound met, or, at the free optimum, free the bound joint whose multiplier has the
    wrong sign.  At most ``iterations`` steps (default 10 n); should that run out (it has
    not been seen) the last feasible point is returned.  KKT at the answer: the gradient
    W (x - tau) is zero on free joints, <= 0 at an upper bound, >= 0 at a lower one
    (test_saturation_stage).
    """
    t = np.asarray(tau, dtype=float)
    if within(t, lower, upper):
        return t
    n = t.shape[0]
    w = np.asarray(weight, dtype=float)
    x = np.clip(t, lower, upper)
    at_upper, at_lower = x >= upper, x <= lower
    scale = float(np.max(np.abs(w))) * max(1.0, float(np.max(np.abs(t))))
    tol = 1e-12 * scale
    for _ in range(10 * n if iterations is None else int(iterations)):
        bound = at_upper | at_lower
        free = ~bound
        if free.any():
            # W_FF x_F = W_FF t_F - W_FB (x_B - t_B): the gradient zero on the free joints.
            rhs = w[np.ix_(free, free)] @ t[free] - w[np.ix_(free, bound)] @ (x[bound] - t[bound])
            target = np.linalg.solve(w[np.ix_(free, free)], rhs)
            step = target - x[free]
            with np.errstate(divide='ignore', invalid='ignore'):
                reach = np.where(step > 0.0, (upper[free] - x[free]) / step,
                                 np.where(step < 0.0, (lower[free] - x[free]) / step, np.inf))
            k = int(np.argmin(reach))
            if reach[k] < 1.0:  # a bound is met on the way: fix that joint there
                xf = x[free] + reach[k] * step
                index = np.flatnonzero(free)[k]
                xf[k] = upper[index] if step[k] > 0.0 else lower[index]
                x[free] = np.clip(xf, lower[free], upper[free])
                at_upper[index], at_lower[index] = step[k] > 0.0, step[k] < 0.0
                continue
            x[free] = target
        gradient = w @ (x - t)
        # Multipliers of the wrong sign: a bound joint the objective would pull inside.
        wrong = np.where(at_upper, gradient, 0.0) - np.where(at_lower, gradient, 0.0)
        worst = int(np.argmax(wrong))
        if wrong[worst] <= tol:
            break
        at_upper[worst] = at_lower[worst] = False
    return np.clip(x, lower, upper)


def limit_torque(mode, tau, mass, bias, lower, upper):
    """
    Return the torque to send (N m, array (n,)) for the law's ``tau`` under ``mode``.

    ``mode`` one of :data:`SATURATION_MODES`; ``mass``, ``bias`` the nominal M~ (n, n) and
    bias~ (n,) of this tick; ``lower``, ``upper`` the effort limits (n,).  'clamp' returns
    tau unchanged (the plant clips it).
    """
    tau = np.asarray(tau, dtype=float)
    if mode == 'scale':
        return scale_into_limits(tau, bias, lower, upper)
    if mode == 'allocate':
        return allocate_within_limits(tau, np.linalg.inv(mass), lower, upper)
    return tau
