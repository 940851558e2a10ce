"""
The live learning loop's data: transitions recorded on the tick, their message, the reward.

The controller records one transition per tick with :class:`TransitionRecorder` (a drop-in
compensator for the DDPG-NNFTSMC law that wraps :class:`.compensator.Compensator`) and sends
them in batches to the trainer as a std_msgs/Float64MultiArray (:func:`pack_transitions`); the
trainer checks them (:func:`unpack_transitions`), computes the reward (:func:`reward`) and
stores them.  numpy only (no torch, no rclpy).

Transition row of an arm of n joints (:func:`transition_fields`, :func:`row_width` = 12 n
values; :data:`TRANSITION_FIELDS`, 24 values, for the paper's two joints), for the tick
t -> t+1::

    Gamma_t (joint 1: 5 raw features, ..., joint n: 5)   u_t (n, normalised action applied)
    Gamma_t+1 (joint 1: 5, ..., joint n: 5)              u*_t (n, normalised needed compensation)

Raw features are :data:`.compensator.FEATURE_NAMES` in their units (rad, rad/s, rad, N m, 1);
the trainer divides by the feature scales.  u*_t is known one tick late: it uses the
time-delay estimate of D over the tick t -> t+1 (hindsight).

Message layout (m rows of width w = 12 n): ``layout.dim[0]`` = ('transition', m, w m),
``layout.dim[1]`` = (:data:`TRANSITION_LABEL`, w, w), row-major, ``data_offset`` = 0 (the
paper arm's batches: w = 24, as before); a receiver refuses a batch whose row width is not its
arm's (:class:`JointCountError`, one line naming both joint counts); optionally
``layout.dim[2]`` = ('actor=<id>;session=<s>;seq=<n>', 0, 0), the source of the batch
(:func:`source_label`): the actor's id (no ';' or '='), the session (any token without ';',
e.g. the start time in ns: a restarted actor is a new session) and the batch's sequence
number in the session (0, 1, 2, ...), from which the trainer counts lost batches; and, signed
(``key`` of :func:`pack_transitions`), a fourth dim with the time of sending and the batch's
HMAC-SHA256 (:func:`.weights_auth.sign_transitions`), which a trainer with the key requires.

Bounds (:data:`FEATURE_BOUNDS`, :func:`check_rows`): a row enters the replay only if every
value is finite and |e1| <= 10 rad, |e2| <= 100 rad/s, |s| <= 1e4, |d_hat| <= 1e5 N m and the
normalised a_prev, u, u* are within [-1, 1].  That is far outside anything the loop produces
(on the default scenario, untrained actor: |e1| <= 0.07 rad, |e2| <= 3.5 rad/s,
|d_hat| <= 70 N m) and far inside what makes the losses overflow (one row of 1e300 turned the
critic loss into NaN).  Rows that fail are dropped and counted, never stored.
"""

from dataclasses import dataclass

import numpy as np

from .compensator import (CompensatorDesign, FEATURE_NAMES, joint_scales, N_JOINTS,
                          needed_compensation, normalise_features)

_F = len(FEATURE_NAMES)


def row_width(n=N_JOINTS):
    """Return the values of one transition row of an arm of n joints: 12 n."""
    return (2 * _F + 2) * int(n)


def transition_fields(n=N_JOINTS):
    """Return the names of the columns of a transition row of n joints (see the module)."""
    joints = range(1, int(n) + 1)
    return tuple([f'g{j}_{f}' for j in joints for f in FEATURE_NAMES]
                 + [f'u{j}' for j in joints]
                 + [f'next_g{j}_{f}' for j in joints for f in FEATURE_NAMES]
                 + [f'u_star{j}' for j in joints])


TRANSITION_FIELDS = transition_fields()
ROW = len(TRANSITION_FIELDS)


#: Label of ``layout.dim[1]`` naming the row format (and its version).
TRANSITION_LABEL = 'ddpg_transition_v1'
#: Largest |value| of each raw feature a stored row may hold (rad, rad/s, rad, N m, 1).
FEATURE_BOUNDS = (10.0, 100.0, 1e4, 1e5, 1.0)


def row_bounds(n=N_JOINTS):
    """Return the largest |value| per column of a row of n joints (features, u, next, u*)."""
    n = int(n)
    return np.array(FEATURE_BOUNDS * n + (1.0,) * n + FEATURE_BOUNDS * n + (1.0,) * n)


#: Largest |value| per column of a row of the paper arm's two joints.
ROW_BOUNDS = row_bounds()
#: Most rows one transition message of the paper arm may carry (the controller sends ~100
#: per message); an arm of n joints may carry as many values (rows of 12 n).
MAX_ROWS_PER_MESSAGE = 100000


def max_rows(n=N_JOINTS):
    """Return the most rows one transition message of an arm of n joints may carry."""
    return MAX_ROWS_PER_MESSAGE * ROW // row_width(n)


class JointCountError(ValueError):
    """A transition batch of another arm: its row width is not 12 n for this arm's n."""


def rows_joints(rows):
    """Return n of raw rows (m, 12 n); a 1-D vector counts as the paper arm's rows."""
    rows = np.asarray(rows)
    if rows.ndim == 2:
        return rows.shape[1] // row_width(1)
    return N_JOINTS


def _as_rows(rows, n=None):
    """Return raw rows as a float array (m, 12 n), n given or from the rows' width."""
    n = rows_joints(rows) if n is None else int(n)
    return np.asarray(rows, dtype=np.float64).reshape(-1, row_width(n)), n


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms (see :func:`reward`)."""

    residual: float = 1.0
    e1: float = 0.1
    e2: float = 0.1
    du: float = 10.0


def reward(u, u_star, e1_next, e2_next, u_prev, weights=RewardWeights()):
    """
    Return the reward of the transition t -> t+1 per joint (dimensionless, <= 0).

    r = -( w_res (u - u*)^2 + w_e1 (e1'/0.1 rad)^2 + w_e2 (e2'/1 rad/s)^2 + w_du (u - u_prev)^2 )

    u, u*, u_prev normalised actions; e1', e2' the errors after the tick (rad, rad/s).  The
    paper's reward: measured signals multiplied by coefficients and superimposed.
    """
    w = weights
    return -(w.residual * (u - u_star) ** 2 + w.e1 * (e1_next / 0.1) ** 2
             + w.e2 * (e2_next / 1.0) ** 2 + w.du * (u - u_prev) ** 2)


def split_rows(rows, n=None):
    """
    Return (obs (m, n, 5), u (m, n), next_obs (m, n, 5), u_star (m, n)) of raw rows.

    ``n`` joints (default: from the rows' width 12 n; a flat vector: the paper arm's 2).
    """
    rows, n = _as_rows(rows, n)
    m, f = rows.shape[0], n * _F
    obs = rows[:, :f].reshape(m, n, _F)
    u = rows[:, f:f + n]
    nxt = rows[:, f + n:2 * f + n].reshape(m, n, _F)
    u_star = rows[:, 2 * f + n:]
    return obs, u, nxt, u_star


def rows_reward(rows, weights=RewardWeights(), n=None):
    """Return the reward (m, n) of raw transition rows (e1, e2, u_prev read from Gamma)."""
    obs, u, nxt, u_star = split_rows(rows, n)
    return reward(u, u_star, nxt[:, :, 0], nxt[:, :, 1], obs[:, :, 4], weights)


def hindsight_u_star(d_next, e1, e2, design=CompensatorDesign(), kv=None, a_max=None):
    """
    Return u*_t = tanh(a*_t / a_max), the normalised needed compensation of the tick t -> t+1.

    ``d_next`` is the time-delay estimate of D over that tick (known at t+1), ``e1``, ``e2``
    the errors at t; arrays of shape (..., n).  ``kv``, ``a_max`` default to the design's
    (pass them precomputed on the tick).  The live recorder and the bag rebuild share it.
    """
    kv = np.asarray(design.kv, dtype=np.float64) if kv is None else kv
    a_max = np.asarray(design.a_max, dtype=np.float64) if a_max is None else a_max
    a_star = needed_compensation(np.asarray(d_next), e1, e2, kv, design, np)
    return np.tanh(a_star / a_max)


def add_rows_to_buffers(buffers, rows, scale, weights=RewardWeights(), clip=None, squash=None):
    """
    Store raw transition rows (m, 12 n) in the n joints' replay buffers, with their reward.

    ``buffers`` are n :class:`.replay.ReplayBuffer` (obs_dim 5, act_dim 1, aux_dim 1), one per
    joint,
    ``scale`` the feature scales, ``clip`` the feature clip or None and ``squash`` its
    transform (Gamma = :func:`.compensator.normalise_features` of the raw features); the
    reward is
    :func:`rows_reward` and the aux column u*.  Used by the trainer node and by training
    from bags.
    """
    n = len(buffers)
    obs, u, nxt, u_star = split_rows(rows, n)
    r = rows_reward(rows, weights, n)
    scale = joint_scales(scale, n)
    for j in range(n):
        buffers[j].add(normalise_features(obs[:, j], scale[j], clip, squash), u[:, j:j + 1],
                       r[:, j], normalise_features(nxt[:, j], scale[j], clip, squash),
                       aux=u_star[:, j:j + 1])


class TransitionRecorder:
    """
    A compensator that also records transitions: use it in place of the compensator.

    Each call runs the wrapped :class:`~.compensator.Compensator` (with its exploration noise,
    if set) and, from the second tick on, appends the row of the previous tick (its u* uses
    this tick's time-delay estimate).  ``drain()`` returns and clears the rows.

    Parameters
    ----------
    compensator : Compensator
        The tick-side compensator (weights may be swapped in it while recording).
    design : CompensatorDesign
        Gains of the needed compensation a* (must match the trainer's); ``kv`` and ``a_max``
        one per joint of the compensator (or one for all).
    capacity : int
        Rows kept at most between two drains (the oldest are dropped beyond).

    """

    def __init__(self, compensator, design=CompensatorDesign(), capacity=100000):
        self.compensator = compensator
        self.design = design
        n = self.n_joints = int(getattr(compensator, 'n_joints', N_JOINTS))
        self.kv, self.a_max = (_per_joint(design.kv, n, 'kv'),
                               _per_joint(design.a_max, n, 'a_max'))
        self.width = row_width(n)
        self.capacity = int(capacity)
        self._rows = []
        self.dropped = 0
        self._last = None

    def bind(self, nominal, dt):
        """Pass the law's nominal model on to the compensator."""
        self.compensator.bind(nominal, dt)

    def reset(self):
        """Start a new episode: no transition spans two episodes."""
        self.compensator.reset()
        self._last = None

    @property
    def version(self):
        """Return the version of the weights in use."""
        return self.compensator.version

    def __call__(self, signals):
        """Return the compensator's torque (N m) and record the previous transition."""
        a = self.compensator(signals)
        comp = self.compensator
        raw = comp.last_raw
        if self._last is not None:
            raw_prev, u_prev = self._last
            e1, e2 = raw_prev[0::_F], raw_prev[1::_F]  # per joint: FEATURE_NAMES order
            u_star = hindsight_u_star(comp.d_hat, e1, e2, self.design, self.kv, self.a_max)
            self._rows.append(np.concatenate((raw_prev, u_prev, raw, u_star)))
            if len(self._rows) > self.capacity:
                del self._rows[0]
                self.dropped += 1
        self._last = (raw.copy(), comp.last_u.copy())
        return a

    def drain(self):
        """Return the recorded rows (m, 12 n) and clear them."""
        rows = np.array(self._rows).reshape(-1, self.width)
        self._rows = []
        return rows


def _per_joint(value, n, name):
    """Return a design's per-joint value (one, or one per joint) as an array (n,)."""
    value = np.asarray(value, dtype=np.float64).ravel()
    if value.size not in (1, n):
        raise ValueError(f'design {name}: expected one value or {n} (one per joint), got '
                         f'{value.size}')
    return np.broadcast_to(value, (n,)).copy()


def check_rows(rows, n=None):
    """
    Return (good, n_nonfinite, n_out_of_bounds) for raw rows (m, 12 n).

    ``good`` is the boolean mask of the rows that are finite and within :func:`row_bounds`
    (plus 1e-9 for the normalised columns); the counts are of the rows that fail each test
    (a non-finite row is not also counted as out of bounds).
    """
    rows, n = _as_rows(rows, n)
    finite = np.all(np.isfinite(rows), axis=1)
    with np.errstate(invalid='ignore'):
        bounded = np.all(np.abs(rows) <= row_bounds(n) + 1e-9, axis=1)
    good = finite & bounded
    return good, int(np.count_nonzero(~finite)), int(np.count_nonzero(finite & ~bounded))


def source_label(actor, seq, session=''):
    """Return the label of ``layout.dim[2]``: 'actor=<id>;session=<s>;seq=<n>'."""
    actor, session = str(actor), str(session)
    if ';' in actor or '=' in actor or ';' in session:
        raise ValueError(f"actor id {actor!r} and session {session!r} must not contain ';' "
                         "(nor the id '=')")
    if int(seq) < 0:
        raise ValueError(f'sequence number must be >= 0, got {seq!r}')
    return f'actor={actor};session={session};seq={int(seq)}'


def parse_source_label(label):
    """Return (actor, session, seq) of a :func:`source_label`; ValueError if malformed."""
    fields = {}
    for part in str(label).split(';'):
        key, sep, value = part.partition('=')
        if not sep or key in fields:
            raise ValueError(f'malformed transition source {label!r}')
        fields[key] = value
    if 'actor' not in fields or 'seq' not in fields or set(fields) - {'actor', 'seq',
                                                                      'session'}:
        raise ValueError(f'malformed transition source {label!r}; expected '
                         "'actor=<id>;session=<s>;seq=<n>'")
    try:
        seq = int(fields['seq'])
    except ValueError:
        raise ValueError(f'malformed sequence number in {label!r}') from None
    if seq < 0:
        raise ValueError(f'negative sequence number in {label!r}')
    return fields['actor'], fields.get('session', ''), seq


def pack_transitions(rows, actor=None, seq=0, session='', key=None, stamp_ns=None, n=None):
    """
    Return (data, dims) of a transition batch for std_msgs/Float64MultiArray.

    ``rows`` (m, 12 n) of an arm of ``n`` joints (default: from their width).  With ``actor``
    (an id, not None) the third dim names the source (:func:`source_label`); with a ``key``
    (bytes; needs ``actor``) the fourth dim signs the batch at ``stamp_ns`` (ns since 1970,
    default now; :func:`.weights_auth.sign_transitions`).
    """
    rows, n = _as_rows(rows, n)
    m, width = rows.shape[0], row_width(n)
    dims = [('transition', m, m * width), (TRANSITION_LABEL, width, width)]
    if actor is not None:
        dims.append((source_label(actor, seq, session), 0, 0))
    data = rows.ravel()
    if key is not None:
        if actor is None:
            raise ValueError('a signed transition batch needs an actor id')
        from .weights_auth import sign_transitions
        dims = sign_transitions(key, data, dims, stamp_ns)
    return data, dims


def transition_source(dims):
    """Return (actor, session, seq) of a transition layout, or None without a source dim."""
    dims = list(dims)
    if len(dims) < 3:
        return None
    return parse_source_label(dims[2][0])


def unpack_transitions(data, dims, n_joints=N_JOINTS):
    """
    Return the rows (m, 12 n) of a transition message; raise ValueError with the reason.

    The layout must be exactly that of :func:`pack_transitions` for an arm of ``n_joints``
    joints (at most :func:`max_rows` rows); rows with a non-finite value are dropped (the
    caller can count them: ``n_declared - len(rows)``).  The trainer applies the bounds of
    :func:`check_rows` too, on :func:`unpack_all_transitions`.
    """
    rows = unpack_all_transitions(data, dims, n_joints)
    return rows[np.all(np.isfinite(rows), axis=1)]


def unpack_all_transitions(data, dims, n_joints=N_JOINTS):
    """
    Return the rows (m, 12 n) of a transition message, unchecked; ValueError on its layout.

    ``n_joints``: the receiver's arm; a batch of well-formed rows of another width is a
    :class:`JointCountError` (one line naming both joint counts).  A trailing auth dim (a
    signed batch) is passed over: its MAC is the trainer's to check.
    """
    try:
        dims = [(str(a), int(b), int(c)) for a, b, c in dims]
    except (TypeError, ValueError) as exc:
        raise ValueError(f'malformed transition layout: {exc}') from None
    if len(dims) == 4 and dims[3][0].startswith('auth:'):
        dims = dims[:3]  # the MAC: checked by the trainer (weights_auth.verify_transitions)
    if len(dims) == 3:
        parse_source_label(dims[2][0])  # raises on a malformed source
        dims = dims[:2]
    width = row_width(n_joints)
    unit = row_width(1)
    if (len(dims) == 2 and dims[0][0] == 'transition' and dims[1][0] == TRANSITION_LABEL
            and dims[1][1] == dims[1][2] and dims[1][1] != width
            and 0 < dims[1][1] <= 1000 * unit and dims[1][1] % unit == 0):
        raise JointCountError(f'transition batch of {dims[1][1] // unit} joints (rows of '
                              f'{dims[1][1]}); this arm has {int(n_joints)} (rows of {width})')
    expected = (TRANSITION_LABEL, width, width)
    if len(dims) != 2 or dims[0][0] != 'transition' or dims[1] != expected:
        raise ValueError(f'unexpected transition layout {dims}; expected '
                         f"[('transition', n, {width} n), ('{TRANSITION_LABEL}', {width}, "
                         f'{width})]')
    n, most = dims[0][1], max_rows(n_joints)
    if not 0 <= n <= most:
        raise ValueError(f'transition message declares {n} rows (0 to {most} allowed)')
    data = np.asarray(data, dtype=np.float64)
    if dims[0][2] != n * width or data.size != n * width:
        raise ValueError(f'transition message has {data.size} values for {n} rows of {width}')
    return data.reshape(n, width)
