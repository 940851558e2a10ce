"""
Compiled kernels of the single-arm tick on URDF arms (issue 22, section 4: speed), n joints.

One numba ``@njit(cache=True)`` function per idea, over arrays of n joints (any n):

- :func:`multisine_into`: the multi-sine reference of every joint (eq. 4-6's q_d, dq_d,
  ddq_d);
- :func:`nnftsmc_sv`: s and v of one joint, NNFTSMC (eq. 11, corrected eq. 12);
- :func:`nnftsmc_surfaces`, :func:`base_torque`: e1, e2, s, v of every joint (eq. 4-5,
  11-12) and the law's torque tau = bias~ + M~ v - kd s (eq. 2, 12), written into the signal
  vector of ``controllers.signal_names`` (M~ v itself is numpy's product);
- :func:`tde_estimate_into`: the time-delay estimate D = tau_prev - M~ (dq - dq_prev)/dt -
  bias~ (eq. 2);
- :func:`actors_forward`: the features Gamma_j (``compensator.FEATURE_NAMES``), n actors
  relu(relu(x W1^T + b1) W2^T + b2) W3^T + b3, the expert prior, tanh (section 3.2);
- :func:`compensate`: the compensator's tick (the two above); :func:`compensated_torque`:
  the law's torque plus the compensation, and the clamped torque the estimate uses next;
- :func:`clamp_torque`: the plant's clamp to the effort limits;
- :func:`rk4_begin`, :func:`rk4_stage`, :func:`rk4_finish`: the plant's RK4 glue and the drive
  tau - b dq - f sgn(dq) - d sin(dq) (eq. 1, 31, 32) between pinocchio's ``aba`` calls (the
  rigid-body dynamics stay pinocchio's).

The tick's entry points call those on packed arrays, so that a tick crosses from Python into
compiled code as few times as the pinocchio calls between them allow (a call's cost is mostly
the checks of its arguments: doc/speed.md, "Fourth pass"):

- :func:`compensator_tick`: the compensator (its tick memory and its actors each one array);
- :func:`ddpg_nnftsmc_tick`: DDPG-NNFTSMC after the surfaces: tau_base, the compensator and
  the compensated, clamped torque in one call;
- :func:`plant_begin`, :func:`plant_stage`, :func:`plant_finish`: the plant's step around its
  four ``aba`` calls on one array of rows (:data:`PLANT_ROWS`).

The laws (``control.controllers``), the compensator (``learning.compensator``) and the plant
(``arm.robot_plant``) call them on URDF arms only: the headless loop, arm_sim, the
controller and composed all take the same path, so lockstep over ROS equals headless
exactly.  The paper's two-link arm keeps its closed-form Python fast paths and never imports
this module (nor numba).  Training's batched arrays are not touched either.

Floats: every elementwise operation is the IEEE operation of the numpy / Python code it
replaces, in the same order (RK4, the drive, eq. 11-12, the law's torque: bit for bit; the
law's M~ v stays numpy's product).  The compensator's sums (the time-delay estimate's M~ a,
the actors' layers) are plain loops, not OpenBLAS's order: its output differs from the numpy
path by a few units in the last place (test_kernels; doc/speed.md, "Third pass").

Compilation: ``cache=True`` writes the machine code next to this file (``__pycache__``) or,
where that is read-only, in numba's user cache; with no cache location at all the functions
compile in memory (each process pays the compile once).  Without numba the same functions
run as plain Python (slow, the same maths; :data:`COMPILED` False).  ``NNFTSMC_NO_NUMBA=1``
forces that (tests).
"""

import math
import os

import numpy as np

try:
    if os.environ.get('NNFTSMC_NO_NUMBA'):
        raise ImportError('NNFTSMC_NO_NUMBA is set')
    import numba
except ImportError:  # no numba: the same functions, interpreted
    numba = None

#: Whether the kernels are compiled (numba importable and not disabled).
COMPILED = numba is not None


def _jit(function):
    """Return ``function`` compiled by numba (on-disk cache if possible), or itself."""
    if numba is None:
        return function
    try:
        return numba.njit(cache=True, nogil=True)(function)
    except RuntimeError:  # no cache location (read-only install): compile in memory
        return numba.njit(nogil=True)(function)


def entry_point(function, *arguments):
    """
    Return the machine code of the kernel ``function`` for the types of ``arguments``.

    A call through numba's dispatcher first types every argument to pick the machine code
    (0.3-0.7 us a call of the tick, about 3 us of a Panda tick: doc/speed.md, "Sixth pass");
    the tick's callers pass arguments of the same types on every call (their own buffers,
    pinocchio's float64 vectors; test_kernels: a Panda run compiles no signature beyond
    :func:`warm_up`'s), so they bind the machine code once and call it directly.  It does not
    check its arguments' types: only for calls whose types never change (an array of another
    dtype or layout would be read wrongly).  Without numba: ``function`` itself.
    """
    if numba is None:
        return function
    return function.compile(tuple(numba.typeof(a) for a in arguments))


@_jit
def multisine_into(out, t, offset, first, amplitude, frequency, phase):
    """
    Write q_d, dq_d, ddq_d (rad, rad/s, rad/s^2) of n multi-sine joints at t (s) into out (3, n).

    Joint j: q_d = offset_j + sum_k A_k sin(w_k t + phi_k) over its sines k = first[j] ..
    first[j + 1] - 1 (``arm.trajectory.JointReference.sample``, the same operations in its
    order).
    """
    for j in range(offset.shape[0]):
        q = offset[j]
        dq = 0.0
        ddq = 0.0
        for k in range(first[j], first[j + 1]):
            arg = frequency[k] * t + phase[k]
            sn = math.sin(arg)
            cs = math.cos(arg)
            q = q + amplitude[k] * sn
            dq = dq + amplitude[k] * frequency[k] * cs
            ddq = ddq - amplitude[k] * frequency[k] * frequency[k] * sn
        out[0, j] = q
        out[1, j] = dq
        out[2, j] = ddq


@_jit
def nnftsmc_sv(e1, e2, ddqd, alpha, beta, gamma, eta, k_sw, phi_s, phi_e2):
    """
    Return (s, v) of NNFTSMC for one joint, floats (eq. 11, corrected eq. 12).

    s = e1 + (1/alpha) sig(e1)^gamma + (1/beta) sig(e2)^eta; v = ddq_d - (beta/eta)
    sig(e2)^(2-eta) (1 + (gamma/alpha) |e1|^(gamma-1)) - k_sw sat(s / phi_s) (rad, rad/s^2),
    with a linear boundary layer of half-width phi_e2 on sig(e2)^(2-eta) and sgn(s) for
    phi_s = 0; the operations of ``controllers.nnftsmc_joint`` in its order (the same floats).
    An overflow of |x|^a gives +-inf (the caller's finiteness check takes over).
    """
    s = (e1 + math.copysign(abs(e1) ** gamma, e1) / alpha
         + math.copysign(abs(e2) ** eta, e2) / beta)
    r = 2.0 - eta
    sb = math.copysign(abs(e2) ** r, e2)
    if phi_e2 > 0.0:
        y = (abs(e2) / phi_e2) ** (1.0 - r)
        sb = sb * (y if y < 1.0 else 1.0)
    v = ddqd - (beta / eta) * sb * (1.0 + (gamma / alpha) * abs(e1) ** (gamma - 1.0))
    if k_sw > 0.0:
        if phi_s > 0.0:
            z = s / phi_s
            z = z if z < 1.0 else 1.0
            w = z if z > -1.0 else -1.0
        else:
            w = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
        v = v - k_sw * w
    return s, v


#: Columns of the gain array of :func:`nnftsmc_signals`, one row per joint.
NNFTSMC_GAIN_COLUMNS = ('alpha', 'beta', 'gamma', 'eta', 'k_sw', 'switching_boundary',
                        'e2_boundary', 'kd')


def nnftsmc_gain_array(joint_gains):
    """Return the (n, 8) gain array of :data:`NNFTSMC_GAIN_COLUMNS` from n gain dicts."""
    return np.array([[g['alpha'], g['beta'], g['gamma'], g['eta'], g['Lambda'] + g['epsilon'],
                      g['switching_boundary'], g['e2_boundary'], g['kd']]
                     for g in joint_gains], dtype=np.float64)


@_jit
def nnftsmc_surfaces(x, gains, v):
    """
    Fill e1, e2 and s of the signal vector ``x`` (10 blocks of n) and v (n,) from its q .. ddqd.

    ``x`` has the layout of ``controllers.signal_names(n)``: q, dq, q_d, dq_d, ddq_d are read
    (rad, rad/s, rad/s^2), e1 = q - q_d, e2 = dq - dq_d (eq. 4-5) and s (eq. 11) written, v
    (rad/s^2, eq. 12) goes to ``v``; ``gains`` (n, 8) as :func:`nnftsmc_gain_array`.
    """
    n = gains.shape[0]
    for j in range(n):
        a = x[j] - x[2 * n + j]
        b = x[n + j] - x[3 * n + j]
        g = gains[j]
        s_j, v_j = nnftsmc_sv(a, b, x[4 * n + j], g[0], g[1], g[2], g[3], g[4], g[5], g[6])
        x[5 * n + j] = a
        x[6 * n + j] = b
        x[7 * n + j] = s_j
        v[j] = v_j


@_jit
def base_torque(x, bias, mv, gains):
    """
    Write tau_base = (bias~ + M~ v) - kd s (N m, eq. 2 and 12) into the last block of ``x``.

    ``mv`` is M~(q) v computed by numpy (``mass.dot(v)``: OpenBLAS's sums, so that the torque
    is the numpy path's bit for bit), s is read from ``x`` (:func:`nnftsmc_surfaces`).
    """
    n = gains.shape[0]
    for i in range(n):
        x[9 * n + i] = (bias[i] + mv[i]) - gains[i, 7] * x[7 * n + i]


@_jit
def tde_estimate_into(out, dq, dq_prev, tau_prev, mass, bias, dt):
    """
    Write D = tau_prev - M~(q_prev) (dq - dq_prev) / dt - bias~(q_prev, dq_prev) into out, N m.

    The time-delay estimate of eq. 2 over the last tick (``compensator.tde_estimate_joints``):
    dq, dq_prev in rad/s, tau_prev the torque held over the tick (N m), M~ and bias~ of the
    previous tick's state, dt in s.
    """
    n = out.shape[0]
    acc = np.empty(n)
    for j in range(n):
        acc[j] = (dq[j] - dq_prev[j]) / dt
    for i in range(n):
        m = 0.0
        for j in range(n):
            m += mass[i, j] * acc[j]
        out[i] = (tau_prev[i] - m) - bias[i]


@_jit
def actors_forward(raw, mode, scale, clip, w1t, b1, w2t, b2, w3, b3, prior, fold, gain, u):
    """
    Write the n actors' normalised actions tanh(z_prior + mu_j(Gamma_j)) into u (n,).

    ``raw`` (n, 5): each joint's raw features (``compensator.FEATURE_NAMES``: e1 rad, e2
    rad/s, s, d_hat N m, a_prev); ``mode`` 0: the feature scales are folded into w1 (no
    clip), 1: Gamma = clip(raw / scale, -clip, clip), 2: Gamma = clip tanh((raw / scale) /
    clip) (an infinite bound leaves a feature as it is; ``compensator.normalise_features``).
    mu_j = relu(relu(Gamma W1^T + b1) W2^T + b2) W3^T + b3 with the weights per joint
    transposed, w1t (n, 5, h1), w2t (n, h1, h2), and b1 (n, h1), b2 (n, h2), w3 (n, h2), b3
    (n,): each layer's outputs are summed over its inputs in order, all outputs at once (a
    zero input, relu's, adds nothing and is skipped).  ``prior`` True: the expert prior
    z_prior = fold_j0 . raw_j + gain_j tanh(fold_j1 . raw_j), ``fold`` (n, 2, 5), ``gain``
    (n,) (``compensator._folded_prior``: zeros for a joint whose prior is off).
    """
    n, f, h1n = w1t.shape[0], w1t.shape[1], w1t.shape[2]
    h2n = w2t.shape[2]
    x = np.empty(f)
    h1 = np.empty(h1n)
    h2 = np.empty(h2n)
    for j in range(n):
        for k in range(f):
            if mode == 0:
                x[k] = raw[j, k]
            else:
                y = raw[j, k] / scale[j, k]
                c = clip[j, k]
                if mode == 1:
                    y = y if y < c else c
                    y = y if y > -c else -c
                elif math.isfinite(c):
                    y = c * math.tanh(y / c)
                x[k] = y
        for i in range(h1n):
            h1[i] = 0.0
        for k in range(f):
            xk = x[k]
            for i in range(h1n):
                h1[i] += w1t[j, k, i] * xk
        for i in range(h1n):
            y = h1[i] + b1[j, i]
            h1[i] = y if y > 0.0 else 0.0
        for i in range(h2n):
            h2[i] = 0.0
        for k in range(h1n):
            hk = h1[k]
            if hk != 0.0:
                for i in range(h2n):
                    h2[i] += w2t[j, k, i] * hk
        out = 0.0
        for i in range(h2n):
            y = h2[i] + b2[j, i]
            if y > 0.0:
                out += w3[j, i] * y
        out += b3[j]
        if prior:
            y0 = 0.0
            y1 = 0.0
            for k in range(f):
                y0 += fold[j, 0, k] * raw[j, k]
                y1 += fold[j, 1, k] * raw[j, k]
            out += y0 + gain[j] * math.tanh(y1)
        u[j] = math.tanh(out)


@_jit
def compensate(x, has_prev, dq_prev, mass, bias, dt, a_prev, mode, scale, clip, w1t, b1, w2t,
               b2, w3, b3, prior, fold, gain, raw, d_hat, u):
    """
    Run the compensator's tick on the signal vector x (10 blocks of n): D, Gamma, the actors.

    d_hat (n,) = :func:`tde_estimate_into` (zero without a previous tick, ``has_prev``
    False), raw (n, 5) = (e1, e2, s, d_hat, a_prev) per joint, u (n,) =
    :func:`actors_forward`; then a_prev (n,) = u.  Multiply u by a_max for N m.
    """
    n = d_hat.shape[0]
    if has_prev:
        tde_estimate_into(d_hat, x[n:2 * n], dq_prev, x[8 * n:9 * n], mass, bias, dt)
    else:
        for j in range(n):
            d_hat[j] = 0.0
    for j in range(n):
        raw[j, 0] = x[5 * n + j]
        raw[j, 1] = x[6 * n + j]
        raw[j, 2] = x[7 * n + j]
        raw[j, 3] = d_hat[j]
        raw[j, 4] = a_prev[j]
    actors_forward(raw, mode, scale, clip, w1t, b1, w2t, b2, w3, b3, prior, fold, gain, u)
    for j in range(n):
        a_prev[j] = u[j]


@_jit
def compensated_torque(x, a, has_limit, lower, upper, tau, tau_prev):
    """
    Write DDPG-NNFTSMC's torque tau = tau_base + a and tau_prev (N m); return whether a is finite.

    tau_base is the last block of the signal vector ``x``; a non-finite a (a broken
    compensator) is replaced by zeros.  tau_prev = tau clamped into [lower, upper] if
    ``has_limit`` (``controllers.AppliedTorque``: the torque the plant is known to apply).
    """
    n = tau.shape[0]
    finite = True
    for j in range(n):
        if not math.isfinite(a[j]):
            finite = False
    for j in range(n):
        t = x[9 * n + j] + (a[j] if finite else 0.0)
        tau[j] = t
        if has_limit:
            t = t if t >= lower[j] else lower[j]
            t = t if t <= upper[j] else upper[j]
        tau_prev[j] = t
    return finite


#: Blocks of a compensator's packed state (:func:`compensator_tick`), after two scalars
#: (has_prev 0/1, dt s): q, dq of the previous tick (rad, rad/s), a_prev, d_hat (N m), u
#: (normalised action), raw features (n, 5).
COMPENSATOR_STATE_BLOCKS = (('prev', 2), ('a_prev', 1), ('d_hat', 1), ('u', 1), ('raw', 5))
#: Blocks of a compensator's packed actors (:func:`compensator_tick`), in order, with their
#: shapes per joint (f features, h1, h2 hidden units).
ACTOR_BLOCKS = ('scale', 'clip', 'w1t', 'b1', 'w2t', 'b2', 'w3', 'b3', 'fold', 'gain', 'a_max')


def actor_block_sizes(f, h1, h2):
    """Return the per-joint size of each block of :data:`ACTOR_BLOCKS` (floats)."""
    return (f, f, f * h1, h1, h1 * h2, h2, h2, 1, 2 * f, 1, 1)


def compensator_state_size(n):
    """Return the length of a compensator's packed state of n joints (:func:`compensator_tick`)."""
    return 2 + n * sum(width for _, width in COMPENSATOR_STATE_BLOCKS)


@_jit
def compensator_tick(x, mass_prev, bias_prev, state, net, dims, a):
    """
    Run :func:`compensate` on packed arrays; write a = a_max u (N m) into ``a`` (n,).

    ``state`` (:data:`COMPENSATOR_STATE_BLOCKS`, :func:`compensator_state_size`) is the
    compensator's tick memory, updated in place (this tick's q, dq become the previous ones,
    has_prev 1); ``net`` the actors' arrays of :data:`ACTOR_BLOCKS` flattened one after the
    other, ``dims`` (mode, prior 0/1, f, h1, h2) (ints); M~, bias~ are the previous tick's
    (zeros without one).  One call instead of one argument per array (the call's cost is
    mostly its arguments' checks: doc/speed.md, "Fourth pass").
    """
    n = a.shape[0]
    mode, prior, f, h1, h2 = dims[0], dims[1] != 0, dims[2], dims[3], dims[4]
    o = 0
    scale = net[o:o + n * f].reshape((n, f))
    o += n * f
    clip = net[o:o + n * f].reshape((n, f))
    o += n * f
    w1t = net[o:o + n * f * h1].reshape((n, f, h1))
    o += n * f * h1
    b1 = net[o:o + n * h1].reshape((n, h1))
    o += n * h1
    w2t = net[o:o + n * h1 * h2].reshape((n, h1, h2))
    o += n * h1 * h2
    b2 = net[o:o + n * h2].reshape((n, h2))
    o += n * h2
    w3 = net[o:o + n * h2].reshape((n, h2))
    o += n * h2
    b3 = net[o:o + n]
    o += n
    fold = net[o:o + 2 * n * f].reshape((n, 2, f))
    o += 2 * n * f
    gain = net[o:o + n]
    o += n
    a_max = net[o:o + n]
    prev = state[2:2 + 2 * n]
    a_prev = state[2 + 2 * n:2 + 3 * n]
    d_hat = state[2 + 3 * n:2 + 4 * n]
    u = state[2 + 4 * n:2 + 5 * n]
    raw = state[2 + 5 * n:2 + 10 * n].reshape((n, 5))
    compensate(x, state[0] != 0.0, prev[n:], mass_prev, bias_prev, state[1], a_prev, mode,
               scale, clip, w1t, b1, w2t, b2, w3, b3, prior, fold, gain, raw, d_hat, u)
    for j in range(n):
        a[j] = u[j] * a_max[j]
    for j in range(2 * n):
        prev[j] = x[j]
    state[0] = 1.0


@_jit
def ddpg_nnftsmc_tick(x, gains, bias, mv, mass_prev, bias_prev, state, net, dims, has_limit,
                      limits, out):
    """
    DDPG-NNFTSMC's tick after the surfaces: tau_base, the compensator, tau; return a finite.

    :func:`base_torque` (eq. 2, 12), :func:`compensator_tick` (eq. 2's estimate, Gamma_j, the
    actors: a into out[2], N m) and :func:`compensated_torque` (tau into out[0], the clamped
    tau_prev into out[1]; ``limits`` (2, n) lower, upper) in one call; s is copied into
    out[3] (the law's outputs in one array).  ``x`` holds q .. s (:func:`nnftsmc_surfaces`)
    and the torque applied over the last tick (block 8).
    """
    base_torque(x, bias, mv, gains)
    compensator_tick(x, mass_prev, bias_prev, state, net, dims, out[2])
    n = out.shape[1]
    for j in range(n):
        out[3, j] = x[7 * n + j]
    return compensated_torque(x, out[2], has_limit, limits[0], limits[1], out[0], out[1])


@_jit
def clamp_torque(tau, lower, upper, counts):
    """
    Clamp tau (n,) into [lower, upper] in place (N m); return how many joints were clamped.

    ``counts`` (n,) int: +1 for each clamped joint.  A non-finite tau returns -1, nothing
    changed (the plant refuses it).
    """
    n = tau.shape[0]
    for j in range(n):
        if not math.isfinite(tau[j]):
            return -1
    hits = 0
    for j in range(n):
        t = tau[j]
        y = t if t >= lower[j] else lower[j]
        y = y if y <= upper[j] else upper[j]
        if y != t:
            tau[j] = y
            counts[j] += 1
            hits += 1
    return hits


@_jit
def _drive_into(out, tau, w, coefficients):
    """Write tau - b w - f sgn(w) - d sin(w) (eq. 1, 31, 32) into out; coefficients (3, n)."""
    for j in range(out.shape[0]):
        wj = w[j]
        sg = 1.0 if wj > 0.0 else (-1.0 if wj < 0.0 else 0.0)
        out[j] = ((tau[j] - coefficients[0, j] * wj) - coefficients[1, j] * sg
                  - coefficients[2, j] * math.sin(wj))


@_jit
def rk4_begin(stage, q, w, tau, coefficients):
    """
    Write the first RK4 stage's input (q, w, drive) into ``stage`` (3, n): the state itself.

    ``tau`` (n,) is the applied torque (N m, held over the step), ``coefficients`` (3, n) the
    plant's b, f, d (rows) per joint.
    """
    n = q.shape[0]
    for j in range(n):
        stage[0, j] = q[j]
        stage[1, j] = w[j]
    _drive_into(stage[2], tau, w, coefficients)


@_jit
def rk4_stage(k, acc, stage, work, q, w, tau, coefficients, dt):
    """
    Keep stage k's acceleration (k = 1, 2, 3: ABA's output a, b, c) and write stage k + 1's input.

    RK4 of ``robot_plant.rk4_arrays``, the same operations: k2 = w + (dt/2) a at
    q + (dt/2) w, k3 = w + (dt/2) b at q + (dt/2) k2, k4 = w + dt c at q + dt k3; ``work``
    (6, n) keeps a, b, c and k2, k3, k4 for :func:`rk4_finish`.
    """
    n = q.shape[0]
    h = 0.5 * dt
    for j in range(n):
        work[k - 1, j] = acc[j]
        if k == 1:
            kk = w[j] + h * acc[j]
            qs = q[j] + h * w[j]
        elif k == 2:
            kk = w[j] + h * acc[j]
            qs = q[j] + h * work[3, j]
        else:
            kk = w[j] + dt * acc[j]
            qs = q[j] + dt * work[4, j]
        work[2 + k, j] = kk
        stage[0, j] = qs
        stage[1, j] = kk
    _drive_into(stage[2], tau, stage[1], coefficients)


@_jit
def rk4_finish(acc, work, q, w, dt):
    """
    Advance q, w in place by dt with the fourth stage's acceleration d (``acc``), RK4.

    q += dt/6 (w + 2 k2 + 2 k3 + k4), w += dt/6 (a + 2 b + 2 c + d), summed left to right.
    """
    s = dt / 6.0
    for j in range(q.shape[0]):
        wj = w[j]
        q[j] = q[j] + s * (wj + 2.0 * work[3, j] + 2.0 * work[4, j] + work[5, j])
        w[j] = wj + s * (work[0, j] + 2.0 * work[1, j] + 2.0 * work[2, j] + acc[j])


#: Rows of a plant's packed state (:func:`plant_begin`, :func:`plant_stage`,
#: :func:`plant_finish`), each of n joints: q (rad), dq (rad/s), the held torque (N m), the
#: clamp's lower and upper limits (N m), an RK4 stage's q, dq and drive (ABA's inputs), the
#: stages' accelerations a, b, c and velocities k2, k3, k4 (:func:`rk4_stage`'s work), the
#: plant's b (N m s/rad), f, d (N m) of eq. 1, 31, 32 (:func:`rk4_begin`'s coefficients).
PLANT_ROWS = ('q', 'dq', 'tau', 'lower', 'upper', 'stage_q', 'stage_dq', 'stage_drive',
              'a', 'b', 'c', 'k2', 'k3', 'k4', 'viscous', 'friction', 'disturbance')


@_jit
def plant_begin(p, has_limit, counts):
    """
    Clamp the held torque (:func:`clamp_torque`) and write the first RK4 stage's input.

    ``p`` (:data:`PLANT_ROWS`, n) is the plant's packed state.  Return the number of joints
    clamped, or -1 for a non-finite torque (nothing changed then, the plant refuses it).
    """
    if has_limit:
        hits = clamp_torque(p[2], p[3], p[4], counts)
    else:
        hits = 0
        for j in range(p.shape[1]):
            if not math.isfinite(p[2, j]):
                hits = -1
    if hits >= 0:
        rk4_begin(p[5:8], p[0], p[1], p[2], p[14:17])
    return hits


@_jit
def plant_stage(k, acc, p, dt):
    """:func:`rk4_stage` k (1, 2, 3) on the packed state ``p`` of :func:`plant_begin`."""
    rk4_stage(k, acc, p[5:8], p[8:14], p[0], p[1], p[2], p[14:17], dt)


@_jit
def plant_finish(acc, p, dt):
    """:func:`rk4_finish` on the packed state ``p`` of :func:`plant_begin`: q, dq advanced."""
    rk4_finish(acc, p[8:14], p[0], p[1], dt)


_WARM = set()


def ensure_warm(*parts):
    """
    Call :func:`warm_up` once per process for each of ``parts`` not warmed yet.

    Parts: 'reference', 'law', 'compensator', 'plant'.  A node then pays the compile or the
    cache load of the kernels it uses while it starts, not on its first tick (arm_sim
    republishes a state that is not answered within 0.1 s).
    """
    todo = tuple(part for part in parts if part not in _WARM)
    if todo:
        warm_up(todo)
        _WARM.update(todo)


def warm_up(parts=('reference', 'law', 'compensator', 'plant')):
    """
    Compile the kernels of ``parts`` for the argument types the tick uses (or load them).

    The first call of a kernel compiles it (about 7 s of CPU for all of them, doc/speed.md)
    or loads the cached machine code (~0.4 s for all); a test session warms every part once
    before its workers start, so that processes started together (a launch of several nodes)
    find the cache written.  The arrays are dummies of two joints: the compiled code does not
    depend on n, only on the types (test_kernels checks that a Panda run compiles nothing
    more).
    """
    n = 2
    x, v, a = np.zeros(10 * n), np.zeros(n), np.zeros(n)
    mass, bias = np.eye(n), np.zeros(n)
    mass.flags.writeable = bias.flags.writeable = False  # as UrdfModel.state_terms returns
    h1, h2 = 3, 4  # a compensator's packed arrays (compensator_tick)
    state = np.zeros(compensator_state_size(n))
    state[1] = 0.001  # dt, s
    net = np.zeros(n * sum(actor_block_sizes(5, h1, h2)))
    net[:5 * n] = 1.0  # the feature scales
    dims = np.array([0, 0, 5, h1, h2], dtype=np.int64)
    if 'reference' in parts:
        multisine_into(np.zeros((3, n)), 0.0, np.zeros(n), np.arange(n + 1, dtype=np.int64),
                       np.ones(n), np.ones(n), np.zeros(n))
    if 'law' in parts:
        gains = nnftsmc_gain_array([{'alpha': 10.0, 'beta': 10.0, 'gamma': 2.2, 'eta': 1.9,
                                     'Lambda': 0.0, 'epsilon': 0.0, 'switching_boundary': 0.0,
                                     'e2_boundary': 0.05, 'kd': 10.0}] * n)
        nnftsmc_surfaces(x, gains, v)
        base_torque(x, bias, v.copy(), gains)
        compensated_torque(x, a, True, -np.ones(n), np.ones(n), np.zeros(n), np.zeros(n))
        ddpg_nnftsmc_tick(x, gains, bias, v.copy(), mass, bias, state, net, dims, True,
                          np.zeros((2, n)), np.zeros((4, n)))
    if 'compensator' in parts:
        compensator_tick(x, mass, bias, state, net, dims, np.zeros(n))
    if 'plant' in parts:
        p = np.zeros((len(PLANT_ROWS), n))
        plant_begin(p, True, np.zeros(n, dtype=np.int64))
        plant_stage(1, a, p, 0.001)
        plant_finish(a, p, 0.001)
