"""
DDPG transitions rebuilt from rosbag2 MCAP bags of recorded runs (numpy only, no rclpy).

A bag of a run (any of the five laws, over ROS or written headless) holds

- ``/joint_states`` (sensor_msgs/JointState): q, dq of sample k, stamp = k dt (sim time), and
  as effort the torque applied over the step that ended at sample k;
- ``/effort_controller/commands`` (std_msgs/Float64MultiArray, one torque per joint in the
  arm's order): the command answering each state (no stamp);
- ``/reference`` (sensor_msgs/JointState): q_d, dq_d, with the stamp of the state it answers;
- optionally ``/ddpg/transitions`` (the live loop's rows, :mod:`.live`): used as they are.

The arm is the scenario's (its ``robot:`` key; the paper arm when absent): the states must
name its joints (any order; empty names: the arm's order), else the bag is refused with one
line naming both lists.  From the state, reference and command streams this module rebuilds,
tick by tick and for n joints, the signals the DDPG-NNFTSMC compensator would have seen, then
the transition rows of :mod:`.live` (Gamma_t, u_t, Gamma_t+1, u*_t: 12 n values) with the
kernels of the live path on arrays (:func:`.controllers.nnftsmc_arrays` with the nominal
M~, bias~ of eq. 2, the time-delay estimate of :func:`.compensator.tde_estimate_joints`,
:func:`.compensator.features`, :func:`.live.hindsight_u_star`; the reward is
:func:`.live.rows_reward` when the rows are stored).

Pairing and reconstruction (see ``doc/train_from_bags.md``):

- tick k = round(stamp / dt); an episode starts at every state with k = 0 that follows a
  later tick (the controller resets its law there), or at the first state of the bag;
- a reference is paired with the state of the same stamp (same episode);
- a command answers the first /reference the controller published after it (by publish
  time, the controller's own clock; it publishes the command, then the reference); of the
  commands in one window the last is kept (a lockstep republish of the previous command comes
  first).  Without a command, tau_k is the effort of state k + 1 (the torque applied over
  [t_k, t_k+1)); where both exist their difference is counted (torque clamp, real-time lag);
- ddq_d comes from the scenario's reference when the scenario's q_d, dq_d match the bag's
  /reference (within 1e-9 rad), else from central differences of the /reference velocity;
- tau_base_k is the ddpg_nnftsmc law without compensation (nnftsmc_arrays, ddpg gains per
  joint, the scenario's nominal model: rho^ = (1 + model_error) rho for the paper arm, the
  URDF's links scaled by 1 + model_error otherwise), and the action is
  u_k = clip((tau_k - tau_base_k) / a_max, -1, 1): bags of any law are off-policy data;
- d_hat_k is the time-delay estimate over [t_k-1, t_k] from q, dq of k - 1, dq of k and
  the torque applied over that step (the effort of state k, clamped at the torque limit as
  the controller's estimate uses it; tau_k-1 where state k has no effort) (0 at k = 0, as
  after a compensator reset); u_prev_k = u_k-1 (0 at k = 0).

A transition t -> t+1 needs Gamma_t, Gamma_t+1 and tau_t; ticks that miss a state, a
reference or a torque break the chain and the transitions that need them are dropped and
counted (:class:`BagReport`).
"""

from dataclasses import dataclass, field
import os
import time

import numpy as np

from . import BagError, BagReader, BagWriter, cdr, default_qos, resolve_schema
from ..arm.dynamics import ARRAY_OPS
from ..control.controllers import default_gains, nnftsmc_arrays, validate_gains
from ..files import short_text
from ..learning.arm_design import Arm, arm_of, scenario_arm
from ..learning.compensator import features
from ..learning.live import (hindsight_u_star, ROW, row_bounds, row_width,
                             unpack_transitions)
from ..names import (COMMANDS_TOPIC, JOINT_NAMES, JOINT_STATES_TOPIC, REFERENCE_TOPIC,
                     TRANSITIONS_TOPIC)

STATE_TOPIC = JOINT_STATES_TOPIC
COMMAND_TOPIC = COMMANDS_TOPIC
JOINT_STATE = 'sensor_msgs/msg/JointState'
FLOAT_ARRAY = 'std_msgs/msg/Float64MultiArray'
TOPIC_TYPES = {STATE_TOPIC: JOINT_STATE, COMMAND_TOPIC: FLOAT_ARRAY,
               REFERENCE_TOPIC: JOINT_STATE, TRANSITIONS_TOPIC: FLOAT_ARRAY}
#: Law gains the compensator is deployed with (same as :data:`.training.LAW_GAINS`).
LAW_GAINS = {'e2_boundary': 0.05}
#: Tolerance of the scenario-reference check, rad and rad/s.
REFERENCE_TOLERANCE = 1e-9
#: Tolerance of the command / next effort check, N m.
TORQUE_TOLERANCE = 1e-6


class BagDatasetError(BagError):
    """A bag that cannot give transitions (wrong or missing topics); the message says why."""


@dataclass
class BagReport:
    """What one bag gave and what was dropped (counts of messages, ticks or rows)."""

    path: str
    source: str = ''
    """'streams' (rebuilt from states, references and commands) or 'transitions'."""
    messages: dict = field(default_factory=dict)
    """Messages read per used topic."""
    read: str = ''
    """The bag reader's summary (what could not be read: truncation, corrupt chunks)."""
    read_ok: bool = True
    decode_errors: int = 0
    bad_messages: int = 0
    """Messages with wrong sizes, unknown joint names or non-finite values."""
    duplicate_states: int = 0
    duplicate_references: int = 0
    unpaired_states: int = 0
    """States without a reference of the same stamp."""
    unpaired_references: int = 0
    unpaired_commands: int = 0
    repeated_commands: int = 0
    """Commands superseded in their window (lockstep republish)."""
    torque_from_effort: int = 0
    """Ticks whose torque came from the next state's effort (no command)."""
    torque_mismatch: int = 0
    """Ticks where the command and the next state's effort differ by > 1e-6 N m."""
    episodes: int = 0
    ticks: int = 0
    transitions: int = 0
    dropped_transitions: int = 0
    """Ticks t of the episodes without a complete transition t -> t+1 (the last tick too)."""
    saturated_actions: int = 0
    """Transitions whose abs(tau - tau_base) > a_max on some joint (action clipped)."""
    out_of_bounds: int = 0
    """Rebuilt transitions dropped for a value past :data:`.live.FEATURE_BOUNDS` (as the
    trainer drops live rows: e.g. a 1e300 rad state would make the losses overflow)."""
    ddqd_source: str = ''
    dropped_rows: int = 0
    """Rows of /ddpg/transitions with a non-finite value, or in malformed messages."""

    def summary(self):
        """Return a one-paragraph text of the counts."""
        keys = ('source', 'episodes', 'ticks', 'transitions', 'dropped_transitions',
                'unpaired_states', 'unpaired_references', 'unpaired_commands',
                'repeated_commands', 'torque_from_effort', 'torque_mismatch',
                'duplicate_states', 'duplicate_references', 'bad_messages', 'decode_errors',
                'saturated_actions', 'out_of_bounds', 'ddqd_source', 'dropped_rows')
        parts = [f'{k}={getattr(self, k)}' for k in keys if getattr(self, k) not in ('', 0)]
        text = f'{self.path}: ' + ', '.join(parts)
        if self.ddqd_source in ('diff', 'mixed'):
            text += ('; note: the /reference in the bag differs from the scenario, so ddq_d '
                     'is differenced and the scenario (nominal model) may not be the run one')
        if not self.read_ok:
            text += f'; bag damaged: {self.read}'
        return text

    def to_dict(self):
        """Return the report as a JSON-friendly dict."""
        return dict(self.__dict__)


_CODECS = {}


def _codec(type_name):
    """Return (decode, encode) of a message type, built from its installed .msg (cached)."""
    if type_name not in _CODECS:
        from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic
        text = resolve_schema(type_name)
        _CODECS[type_name] = (generate_dynamic(type_name, text)[type_name],
                              serialize_dynamic(type_name, text)[type_name])
    return _CODECS[type_name]


def mass_and_bias(arm, q, dq):
    """
    Return M~(q) (m, n, n) and bias~(q, dq) (m, n) of many states (NaN rows stay NaN).

    ``arm``: an :class:`.arm_design.Arm` with its nominal model (``arm_of(scenario,
    nominal=True)``).  The paper arm: the closed form of eq. 28-29 on arrays (bias C~ dq:
    gravity is in D); a URDF arm: pinocchio's CRBA and non-linear effects, one state at a time.
    """
    m, n = q.shape
    nominal = arm.nominal
    if getattr(nominal, 'terms', None) is not None:
        with np.errstate(invalid='ignore'):
            terms = nominal.terms(q[:, 1], dq[:, 0], dq[:, 1], ARRAY_OPS)
        m11, m12, m22, cd1, cd2 = (np.broadcast_to(t, (m,)) for t in terms)
        return (np.stack([np.stack([m11, m12], -1), np.stack([m12, m22], -1)], -2),
                np.stack([cd1, cd2], -1))
    mass = np.full((m, n, n), np.nan)
    bias = np.full((m, n), np.nan)
    for i in np.flatnonzero(np.isfinite(q).all(1) & np.isfinite(dq).all(1)):
        mass[i] = nominal.mass_matrix(q[i])
        bias[i] = nominal.bias(q[i], dq[i])
    return mass, bias


def _design(arm, design):
    """Return the compensator design of the arm (:func:`.arm_design.design_for`)."""
    from ..learning.arm_design import design_for
    return design_for(arm.robot, arm.n, design)


class _Columns:
    """Columns of one stream, appended message by message or in blocks, then stacked."""

    def __init__(self, **widths):
        self.widths = widths
        self.parts = {name: [] for name in widths}

    def add(self, **values):
        """Append one message or a block (all columns together)."""
        for name, value in values.items():
            self.parts[name].append(value)

    def arrays(self):
        """Return {name: array (m,) or (m, width)}, int64 for width 0, else float64."""
        out = {}
        for name, width in self.widths.items():
            parts = self.parts[name]
            if width == 0:
                out[name] = (np.concatenate([np.atleast_1d(np.asarray(p, dtype=np.int64))
                                             for p in parts]) if parts
                             else np.zeros(0, dtype=np.int64))
            else:
                out[name] = (np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1, width)
                                             for p in parts]) if parts
                             else np.zeros((0, width)))
        return out


@dataclass
class Streams:
    """
    Decoded messages of one bag as columns, each in recording order (n joints, arm order).

    ``states``: log, stamp (ns), q, dq, effort (m, n; NaN rows: no effort);
    ``references``: log, pub, stamp, q (q_d), dq (dq_d); ``commands``: log, pub, tau;
    ``transitions``: arrays of rows (m, 12 n).
    """

    n: int = 2
    states: dict = None
    references: dict = None
    commands: dict = None
    transitions: list = field(default_factory=list)

    @classmethod
    def from_messages(cls, n, states=(), references=(), commands=()):
        """
        Return streams from per-message tuples (tests, small bags).

        ``states``: (log, stamp, q, dq, effort or None); ``references``: (log, pub, stamp,
        q_d, dq_d); ``commands``: (log, pub, tau).
        """
        cols = _stream_columns(n)
        for log, stamp, q, dq, eff in states:
            cols['states'].add(log=log, stamp=stamp, q=q, dq=dq,
                               effort=np.full(n, np.nan) if eff is None else eff)
        for log, pub, stamp, q, dq in references:
            cols['references'].add(log=log, pub=pub, stamp=stamp, q=q, dq=dq)
        for log, pub, tau in commands:
            cols['commands'].add(log=log, pub=pub, tau=tau)
        return cls(n, **{k: c.arrays() for k, c in cols.items()})


def _stream_columns(n):
    return {'states': _Columns(log=0, stamp=0, q=n, dq=n, effort=n),
            'references': _Columns(log=0, pub=0, stamp=0, q=n, dq=n),
            'commands': _Columns(log=0, pub=0, tau=n)}


def _name_order(names, joint_names):
    """Return the index of each arm joint in ``names`` (empty: the arm's order), or None."""
    n = len(joint_names)
    if not names:
        return list(range(n))
    if len(names) != n or set(names) != set(joint_names):
        return None
    return [names.index(j) for j in joint_names]


def _names_refusal(path, names, arm, robot_label):
    return BagDatasetError(
        f'{short_text(str(path))}: {STATE_TOPIC} names '
        f'[{", ".join(str(x)[:40] for x in names[:12])}{", ..." if len(names) > 12 else ""}] '
        f'are not the joints of the arm of the scenario, {robot_label} '
        f'[{", ".join(arm.joint_names)}]; give the scenario of the run (its robot: key)')


def _by_row(parts):
    """Return the parts (rows, *columns) of one block joined and put back in block order."""
    rows = np.concatenate([p[0] for p in parts])
    order = np.argsort(rows, kind='stable')
    return [rows[order]] + [np.concatenate([p[i] for p in parts])[order]
                            for i in range(1, len(parts[0]))]


class _StreamDecoder:
    """Decodes the blocks of one bag into :class:`Streams` columns for an arm (counts)."""

    def __init__(self, path, arm, report):
        self.path, self.arm, self.report = path, arm, report
        self.n = arm.n
        self.cols = _stream_columns(self.n)
        self.transitions = []
        self.orders = {}
        self.checked = False

    def _order(self, names):
        if names not in self.orders:
            self.orders[names] = _name_order(list(names), self.arm.joint_names)
        return self.orders[names]

    def joint_states(self, topic, block):
        """Decode a /joint_states or /reference block."""
        n, report = self.n, self.report
        groups, bad = cdr.joint_states(block.raw, block.start, block.end)
        report.decode_errors += len(bad)
        if topic == STATE_TOPIC and not self.checked and groups:
            names = min(groups, key=lambda g: g[0][0])[1]
            if self._order(names) is None:
                raise _names_refusal(self.path, names, self.arm, self.arm.robot or 'paper_arm')
            self.checked = True
        parts = []
        for rows, names, stamp, pos, vel, eff in groups:
            order = self._order(names)
            if order is None or pos.shape[1] != n or vel.shape[1] != n:
                report.bad_messages += rows.size
                continue
            p, v = pos[:, order], vel[:, order]
            good = np.isfinite(p).all(1) & np.isfinite(v).all(1)
            report.bad_messages += int(np.count_nonzero(~good))
            if eff.shape[1] == n:
                e = eff[:, order]
                e[~np.isfinite(e).all(1)] = np.nan
            else:
                e = np.full((rows.size, n), np.nan)
            parts.append((rows[good], stamp[good], p[good], v[good], e[good]))
        if not parts:
            return
        rows, stamp, p, v, e = _by_row(parts)
        log = block.log_time[rows].astype(np.int64)
        pub = block.publish_time[rows].astype(np.int64)
        pub = np.where(pub != 0, pub, log)
        if topic == STATE_TOPIC:
            self.cols['states'].add(log=log, stamp=stamp, q=p, dq=v, effort=e)
        else:
            self.cols['references'].add(log=log, pub=pub, stamp=stamp, q=p, dq=v)

    def float_arrays(self, topic, block):
        """Decode a command or /ddpg/transitions block."""
        report = self.report
        groups, bad = cdr.float_arrays(block.raw, block.start, block.end)
        report.decode_errors += len(bad)
        if topic == TRANSITIONS_TOPIC:
            for rows, dims, data in sorted(groups, key=lambda g: g[0][0]):
                for values in data:
                    try:
                        batch = unpack_transitions(values, list(dims))
                    except (ValueError, TypeError, IndexError):
                        report.bad_messages += 1
                        continue
                    report.dropped_rows += int(dims[0][1]) - batch.shape[0]
                    self.transitions.append(batch)
            return
        parts = []
        for rows, _, data in groups:
            if data.shape[1] != self.n:
                report.bad_messages += rows.size
                continue
            good = np.isfinite(data).all(1)
            report.bad_messages += int(np.count_nonzero(~good))
            parts.append((rows[good], data[good]))
        if not parts:
            return
        rows, tau = _by_row(parts)
        log = block.log_time[rows].astype(np.int64)
        pub = block.publish_time[rows].astype(np.int64)
        self.cols['commands'].add(log=log, pub=np.where(pub != 0, pub, log), tau=tau)


def read_streams(path, arm=None):
    """
    Read and decode the run topics of one bag for ``arm``; return (Streams, BagReport).

    ``arm``: :class:`Arm` (default: the paper arm).  Raises :class:`BagDatasetError` when
    the bag holds neither /ddpg/transitions nor both /joint_states and /reference, when one
    of these topics has another type, or when the joint names of its first state are not the
    arm's joints (one line naming both lists).  A later message with other names is counted
    (``bad_messages``).  One pass over the files (:meth:`.BagReader.message_blocks`),
    messages decoded in blocks (:mod:`.cdr`) into columns.
    """
    if arm is None:
        arm = scenario_arm('')
    reader = BagReader(path)
    report = BagReport(os.path.abspath(path))
    declared = {t.name: t.msgtype for t in reader.topics()} if reader.metadata else {}

    def check(name, msgtype):
        want = TOPIC_TYPES.get(name)
        if want and msgtype and msgtype != want:
            raise BagDatasetError(f'{short_text(str(path))}: topic {short_text(name)} has type '
                                  f'{short_text(msgtype)}, expected {want}')

    for name, msgtype in declared.items():
        check(name, msgtype)
    wanted = [TRANSITIONS_TOPIC] if TRANSITIONS_TOPIC in declared else list(TOPIC_TYPES)
    decoder = _StreamDecoder(path, arm, report)
    counts = {}
    for topic, msgtype, block in reader.message_blocks(topics=wanted):
        check(topic, msgtype)
        counts[topic] = counts.get(topic, 0) + len(block)
        if TOPIC_TYPES[topic] == JOINT_STATE:
            decoder.joint_states(topic, block)
        else:
            decoder.float_arrays(topic, block)
    found = dict(reader.seen_topics, **declared)
    if TRANSITIONS_TOPIC in found:
        report.source = 'transitions'
    elif STATE_TOPIC in found and REFERENCE_TOPIC in found:
        report.source = 'streams'
    else:
        raise BagDatasetError(
            f'{short_text(str(path))}: no usable topics; need {TRANSITIONS_TOPIC} or both '
            f'{STATE_TOPIC} and {REFERENCE_TOPIC} (optionally {COMMAND_TOPIC}); the bag has: '
            + (short_text(', '.join(f'{n} [{t}]' for n, t in sorted(found.items())), 2000)
               or 'no topics'))
    streams = Streams(arm.n, transitions=decoder.transitions)
    for key, col in decoder.cols.items():
        setattr(streams, key, col.arrays())
    report.messages = ({TRANSITIONS_TOPIC: counts.get(TRANSITIONS_TOPIC, 0)}
                       if report.source == 'transitions'
                       else {t: counts.get(t, 0) for t in (STATE_TOPIC, REFERENCE_TOPIC,
                                                           COMMAND_TOPIC)
                             if t in found})
    report.read = reader.report.summary()
    report.read_ok = reader.report.ok
    if report.source == 'streams' and not streams.states['log'].size:
        raise BagDatasetError(f'{short_text(str(path))}: no readable {STATE_TOPIC} message '
                              f'({reader.report.summary()})')
    return streams, report


@dataclass
class Episodes:
    """
    Per-tick arrays of every episode of a bag, laid end to end (index i), NaN where missing.

    Consecutive ticks of an episode are consecutive indices; a gap of any length in its
    ticks is held as one missing (NaN) index, and one NaN index separates two episodes,
    since a transition, a difference or an estimate only ever joins ticks t and t + 1.  So
    the arrays never span more than three times the states of the bag, whatever its stamps
    (0 and 20,000 s, or 2^31 s, or a new episode every tick), and the rows are those of the
    dense arrays of each episode.  ``ticks[i]``: the tick of index i (a hole's: the tick
    after the one before it); ``start[i]``: index i is the first of an episode;
    ``episode[i]``: its episode (-1 for a hole between episodes); ``k0``: the first tick of
    each episode.
    """

    q: np.ndarray
    dq: np.ndarray
    effort: np.ndarray
    qd: np.ndarray
    dqd: np.ndarray
    tau_cmd: np.ndarray
    ticks: np.ndarray
    start: np.ndarray
    episode: np.ndarray
    k0: np.ndarray

    @property
    def size(self):
        """Return the number of indices (ticks and holes)."""
        return self.q.shape[0]

    @property
    def count(self):
        """Return the number of episodes."""
        return self.k0.size

    def times(self, dt):
        """Return the time (s) of every index."""
        return self.ticks * dt

    def window(self, lo, hi):
        """Return indices [lo, hi) as Episodes (views; ``k0``: of the whole)."""
        return Episodes(self.q[lo:hi], self.dq[lo:hi], self.effort[lo:hi], self.qd[lo:hi],
                        self.dqd[lo:hi], self.tau_cmd[lo:hi], self.ticks[lo:hi],
                        self.start[lo:hi], self.episode[lo:hi], self.k0)


def _ticks(stamps, dt_ns):
    """Return tick k = round(stamp / dt) of stamps (ns, int64)."""
    return (stamps + dt_ns // 2) // dt_ns


def _layout(ep, ks):
    """
    Return (index of each (episode, tick) pair, Episodes index fields) of states in log order.

    Pairs are sorted by episode then tick; one hole index after each gap and between
    episodes.  Returns (pos_of_state, first_of_pair, n_index, ticks, start, episode, k0,
    pair_keys) where ``first_of_pair`` marks the first state (log order) of each pair.
    """
    order = np.lexsort((ks, ep))  # stable: equal pairs keep their log order
    e_s, k_s = ep[order], ks[order]
    new_pair = np.ones(order.size, dtype=bool)
    new_pair[1:] = (e_s[1:] != e_s[:-1]) | (k_s[1:] != k_s[:-1])
    pair_of_sorted = np.cumsum(new_pair) - 1
    e_u, k_u = e_s[new_pair], k_s[new_pair]
    new_ep = np.ones(e_u.size, dtype=bool)
    new_ep[1:] = e_u[1:] != e_u[:-1]
    step = np.ones(e_u.size, dtype=np.int64)
    step[0] = 0
    gap = np.zeros(e_u.size, dtype=bool)
    gap[1:] = ~new_ep[1:] & (k_u[1:] - k_u[:-1] > 1)
    step[1:] += (gap[1:] | new_ep[1:]).astype(np.int64)
    position = np.cumsum(step)
    size = int(position[-1]) + 1 if position.size else 0
    ticks = np.zeros(size, dtype=np.int64)
    ticks[position] = k_u
    holes = np.ones(size, dtype=bool)
    holes[position] = False
    hole_idx = np.flatnonzero(holes)
    ticks[hole_idx] = ticks[hole_idx - 1] + 1
    start = np.zeros(size, dtype=bool)
    start[position[new_ep]] = True
    episode = np.full(size, -1, dtype=np.int64)
    episode[position] = e_u
    inner = hole_idx[~start[np.minimum(hole_idx + 1, size - 1)]]  # gap holes: inside
    episode[inner] = episode[inner - 1]
    pos_of_state = np.empty(order.size, dtype=np.int64)
    pos_of_state[order] = position[pair_of_sorted]
    first = np.zeros(order.size, dtype=bool)
    first[order[new_pair]] = True
    return pos_of_state, first, size, ticks, start, episode, k_u[new_ep], (e_u, k_u, position)


def _lookup(pairs, ep, ks):
    """Return the index of each (episode, tick) query among ``pairs``, -1 where absent."""
    e_u, k_u, position = pairs
    out = np.full(ep.size, -1, dtype=np.int64)
    if not e_u.size or not ep.size:
        return out
    # Pairs are sorted by (episode, tick): rank the ticks, then one integer key per pair.
    uniq = np.unique(np.concatenate([k_u, ks]))
    width = np.int64(uniq.size)
    key_u = e_u * width + np.searchsorted(uniq, k_u)
    key_q = ep * width + np.searchsorted(uniq, ks)
    at = np.minimum(np.searchsorted(key_u, key_q), key_u.size - 1)
    hit = (key_u[at] == key_q) & (ep >= 0)
    out[hit] = position[at[hit]]
    return out


def episodes_from_streams(streams, dt, report):
    """Split and pair the streams into one :class:`Episodes` (counts go to ``report``)."""
    n = streams.n
    dt_ns = max(1, int(round(dt * 1e9)))
    st = streams.states
    order = np.argsort(st['log'], kind='stable')
    logs = st['log'][order]
    ks = _ticks(st['stamp'][order], dt_ns)
    # A state at tick 0 after a later tick starts an episode; repeated tick-0 states (arm_sim
    # republishing state 0 until the controller answers) are duplicates of one start.
    is_start = np.zeros(ks.size, dtype=bool)
    if ks.size:
        is_start[0] = True
        is_start[1:] = (ks[1:] == 0) & (ks[:-1] != 0)
    ep = np.cumsum(is_start) - 1
    starts = logs[is_start]
    pos, first, size, ticks, start, episode, k0, pairs = _layout(ep, ks)
    nan = lambda: np.full((size, n), np.nan)  # noqa: E731
    out = Episodes(nan(), nan(), nan(), nan(), nan(), nan(), ticks, start, episode, k0)
    report.duplicate_states += int(np.count_nonzero(~first))
    keep = order[first]
    out.q[pos[first]] = st['q'][keep]
    out.dq[pos[first]] = st['dq'][keep]
    out.effort[pos[first]] = st['effort'][keep]
    # References: the episode is the last start logged before them; the stamp gives the tick.
    refs = streams.references
    r_order = np.argsort(refs['pub'], kind='stable')
    r_ep = np.searchsorted(starts, refs['log'][r_order], side='right') - 1
    r_j = _lookup(pairs, r_ep, _ticks(refs['stamp'][r_order], dt_ns))
    paired = r_j >= 0
    # Of the references of one index the first (by publish time) is kept.
    _, first_ref = np.unique(np.where(paired, r_j, -1), return_index=True)
    first_mask = np.zeros(r_j.size, dtype=bool)
    first_mask[first_ref] = True
    kept = paired & first_mask
    report.unpaired_references += int(np.count_nonzero(~paired))
    report.duplicate_references += int(np.count_nonzero(paired & ~first_mask))
    out.qd[r_j[kept]] = refs['q'][r_order[kept]]
    out.dqd[r_j[kept]] = refs['dq'][r_order[kept]]
    ref_j = np.where(kept, r_j, -1)
    # Commands: each answers the first reference published after it (controller's clock).
    cmds = streams.commands
    if cmds['log'].size and ref_j.size:
        ref_pub = refs['pub'][r_order]
        c_order = np.argsort(cmds['pub'], kind='stable')
        idx = np.searchsorted(ref_pub, cmds['pub'][c_order], side='left')
        ok = idx < ref_j.size
        ok[ok] = ref_j[idx[ok]] >= 0
        report.unpaired_commands += int(np.count_nonzero(~ok))
        # Of the commands in one window the last is kept (a lockstep republish comes first).
        taken = idx[ok]
        last = np.unique(taken[::-1], return_index=True)[1]
        last = taken.size - 1 - last
        report.repeated_commands += int(taken.size - last.size)
        out.tau_cmd[ref_j[taken[last]]] = cmds['tau'][c_order[ok][last]]
    elif cmds['log'].size:
        report.unpaired_commands += int(cmds['log'].size)
    have_state = np.isfinite(out.q[:, 0])
    report.unpaired_states += int(np.sum(have_state & ~np.isfinite(out.qd[:, 0])))
    report.episodes += int(k0.size)
    return out


#: Indices of :class:`Episodes` turned into rows at once (bounds the memory of the rebuild:
#: about 1 kB per index for seven joints).
BLOCK = 1 << 16


def _diff_acceleration(v, dt):
    """Return central differences of velocities v (m, n) over dt, one-sided next to NaN."""
    dd = np.full_like(v, np.nan)
    fwd = np.full_like(v, np.nan)
    bwd = np.full_like(v, np.nan)
    fwd[:-1] = (v[1:] - v[:-1]) / dt
    bwd[1:] = fwd[:-1]
    dd[1:-1] = (v[2:] - v[:-2]) / (2.0 * dt)
    return np.where(np.isfinite(dd), dd, np.where(np.isfinite(bwd), bwd, fwd))


def reference_choice(episodes, scenario, mode='auto'):
    """
    Return (per-episode bool: ddq_d from the scenario, source) of the episodes.

    ``mode``: 'scenario' (always the scenario's reference), 'diff' (central differences of
    the /reference velocity, one-sided at the ends and next to a gap) or 'auto' (per
    episode: the scenario when its q_d, dq_d match the bag's within
    :data:`REFERENCE_TOLERANCE`, else 'diff'); ``source``: 'scenario', 'diff' or 'mixed'.
    """
    if mode not in ('auto', 'scenario', 'diff'):
        raise ValueError(f"ddqd mode must be 'auto', 'scenario' or 'diff', got {mode!r}")
    if mode != 'auto':
        return np.full(episodes.count, mode == 'scenario'), mode
    err = np.zeros(episodes.count)
    for lo in range(0, episodes.size, BLOCK):
        w = episodes.window(lo, min(episodes.size, lo + BLOCK))
        qd_s, dqd_s, _ = scenario.reference.sample_array(w.times(scenario.dt))
        ok = np.isfinite(w.qd[:, 0]) & (w.episode >= 0)
        with np.errstate(invalid='ignore'):
            row = np.maximum(np.max(np.abs(w.qd - qd_s), axis=1),
                             np.max(np.abs(w.dqd - dqd_s), axis=1))
        np.maximum.at(err, w.episode[ok], row[ok])
    use = err <= REFERENCE_TOLERANCE
    return use, 'scenario' if use.all() else 'diff' if not use.any() else 'mixed'


def episode_rows(episodes, scenario, design=None, gains=None, ddqd='auto', report=None,
                 arm=None):
    """
    Return the transition rows (m, 12 n) of the episodes (layout of :mod:`.live`).

    ``scenario`` gives dt, the arm (unless ``arm`` is given) and (per ``ddqd``, see
    :func:`reference_choice`) the reference acceleration; ``gains`` the ddpg_nnftsmc gains
    of tau_base (default :data:`LAW_GAINS`, a number or a list of n each); ``design`` the
    compensator design (a_max, kv per joint; default :func:`.arm_design.design_for`).  Kernels of
    the live path for n joints: :func:`.controllers.nnftsmc_arrays` (eq. 11-12 with M~, bias~
    of eq. 2) and the time-delay estimate D = tau_prev - M~(q_prev) (dq - dq_prev) / dt -
    bias~(q_prev, dq_prev) of :func:`.compensator.tde_estimate_joints`, both on arrays.
    Computed :data:`BLOCK` indices at a time (each with two indices of context either side:
    a row joins t and t + 1, whose signals need t - 1 and t + 2), so the memory is the rows'.
    """
    arm = arm_of(scenario, nominal=True) if arm is None else arm
    n = arm.n
    design = _design(arm, design)
    law = _LawContext(
        arm, scenario.dt,
        validate_gains('ddpg_nnftsmc', dict(LAW_GAINS if gains is None else gains), n=n,
                       defaults=default_gains('ddpg_nnftsmc', arm.robot)),
        design, np.broadcast_to(np.asarray(design.a_max, dtype=np.float64), (n,)),
        np.broadcast_to(np.asarray(design.kv, dtype=np.float64), (n,)), scenario)
    use, source = reference_choice(episodes, scenario, ddqd)
    counts = BagReport('')
    parts = []
    for a in range(0, episodes.size, BLOCK):
        b = min(episodes.size, a + BLOCK)
        lo, hi = max(0, a - 2), min(episodes.size, b + 2)
        parts.append(_window_rows(episodes.window(lo, hi), a - lo, b - lo, use, law, counts))
    rows = np.concatenate(parts) if parts else np.zeros((0, row_width(n)))
    if report is not None:
        for key in ('ticks', 'transitions', 'dropped_transitions', 'saturated_actions',
                    'torque_from_effort', 'torque_mismatch', 'out_of_bounds'):
            setattr(report, key, getattr(report, key) + getattr(counts, key))
        report.ddqd_source = source if not report.ddqd_source or report.ddqd_source == source \
            else 'mixed'
    return rows.reshape(-1, row_width(n))


@dataclass
class _LawContext:
    """What every window of :func:`episode_rows` needs: arm, dt, gains, design, bounds."""

    arm: Arm
    dt: float
    gains: dict
    design: object
    a_max: np.ndarray
    kv: np.ndarray
    scenario: object


def _window_rows(w, a, b, use, law, counts):
    """Return the rows of the transitions t -> t+1 with t in [a, b) of window ``w``."""
    arm, dt, n = law.arm, law.dt, law.arm.n
    size = w.size
    q, dq, qd, dqd = w.q, w.dq, w.qd, w.dqd
    start = w.start
    per_row = np.zeros(size, dtype=bool)
    inside = w.episode >= 0
    per_row[inside] = use[w.episode[inside]]
    ddqd_arr = _diff_acceleration(dqd, dt) if not per_row.all() else np.full((size, n), np.nan)
    if per_row.any():
        scen = law.scenario.reference.sample_array(w.times(dt))[2]
        ddqd_arr = np.where(per_row[:, None], scen, ddqd_arr)
    # Torque applied after index i: the command, else the effort of the next state.
    tau = w.tau_cmd.copy()
    nxt_eff = np.full((size, n), np.nan)
    nxt_eff[:-1] = w.effort[1:]
    have_cmd = np.isfinite(tau[:, 0])
    both = have_cmd & np.isfinite(nxt_eff[:, 0])
    use_eff = ~have_cmd & np.isfinite(nxt_eff[:, 0])
    tau[use_eff] = nxt_eff[use_eff]
    e1, e2 = q - qd, dq - dqd
    mass, bias = mass_and_bias(arm, q, dq)
    with np.errstate(all='ignore'):  # non-finite rows are dropped below
        tau_base, s = nnftsmc_arrays(law.gains, mass, bias, e1, e2, ddqd_arr)
        raw_u = (tau - tau_base) / law.a_max
        u = np.clip(raw_u, -1.0, 1.0)
        d_hat = np.zeros((size, n))
        if size > 1:
            # The estimate uses the torque applied (the next state's effort: clamped at the
            # torque limit), as the controller does; the command where no effort is known.
            tau_app = np.where(np.isfinite(nxt_eff), nxt_eff, tau)
            acc = (dq[1:] - dq[:-1]) / dt
            d_hat[1:] = (tau_app[:-1] - np.einsum('...ij,...j->...i', mass[:-1], acc)
                         - bias[:-1])
        d_hat[start] = 0.0  # as after a compensator reset
    del mass, bias
    u_prev = np.zeros((size, n))
    u_prev[1:] = u[:-1]
    u_prev[start] = 0.0
    sig_ok = (np.isfinite(q[:, 0]) & np.isfinite(qd[:, 0]) & np.isfinite(ddqd_arr).all(1)
              & np.isfinite(tau_base).all(1))
    tau_ok = np.isfinite(tau[:, 0]) & sig_ok
    prev_ok = np.zeros(size, dtype=bool)
    prev_ok[1:] = sig_ok[:-1] & tau_ok[:-1]
    # d_hat and u_prev of an episode's first tick are known only if it is tick 0.
    gamma_ok = sig_ok & np.where(start, w.ticks == 0, prev_ok)
    ok = np.zeros(size, dtype=bool)
    ok[a:b] = gamma_ok[a:b] & tau_ok[a:b]
    tail = np.zeros(b + 1 - min(b + 1, size), dtype=bool)
    ok[a:b] &= np.concatenate([gamma_ok[a + 1:b + 1], tail])
    idx = np.flatnonzero(ok)
    raw = features(e1, e2, s, d_hat, u_prev, np.ones(5)).reshape(size, 5 * n)
    with np.errstate(all='ignore'):
        u_star = hindsight_u_star(d_hat[idx + 1], e1[idx], e2[idx], law.design, law.kv,
                                  law.a_max)
    rows = np.concatenate([raw[idx], u[idx], raw[idx + 1], u_star], axis=1)
    with np.errstate(invalid='ignore'):
        finite = np.all(np.isfinite(rows), axis=1)
        bounded = np.all(np.abs(rows) <= row_bounds(n) + 1e-9, axis=1)
    counts.out_of_bounds += int(np.count_nonzero(finite & ~bounded))
    finite &= bounded
    ticks = int(np.sum(np.isfinite(q[a:b, 0])))
    counts.ticks += ticks
    counts.transitions += int(np.count_nonzero(finite))
    counts.dropped_transitions += ticks - int(np.count_nonzero(finite))
    counts.saturated_actions += int(np.sum(np.any(np.abs(raw_u[idx][finite]) > 1.0 + 1e-9,
                                                  axis=1)))
    counts.torque_from_effort += int(np.sum((use_eff & sig_ok)[a:b]))
    with np.errstate(invalid='ignore'):
        counts.torque_mismatch += int(np.sum((both & np.any(
            np.abs(w.tau_cmd - nxt_eff) > TORQUE_TOLERANCE, axis=1))[a:b]))
    return rows[finite]


def bag_rows(path, scenario=None, design=None, gains=None, ddqd='auto'):
    """
    Return (rows (m, 12 n), BagReport) of one bag, n the joints of the scenario's arm.

    A bag with /ddpg/transitions gives its rows as they are; otherwise they are rebuilt from
    /joint_states, /reference and /effort_controller/commands (module docstring).
    ``scenario``: the :class:`.scenario.Scenario` the run used (default paper_default): its
    ``robot:`` is the arm, whose joints the bag's states must name.
    """
    if scenario is None:
        from ..arm.scenario import load_scenario
        scenario = load_scenario()
    arm = arm_of(scenario, nominal=True)
    streams, report = read_streams(path, arm)
    if report.source == 'transitions':
        rows = (np.concatenate(streams.transitions) if streams.transitions
                else np.zeros((0, ROW)))
        report.transitions = rows.shape[0]
        return rows, report
    episodes = episodes_from_streams(streams, scenario.dt, report)
    return episode_rows(episodes, scenario, design, gains, ddqd, report, arm), report


def load_bags(paths, scenarios=None, design=None, gains=None, ddqd='auto'):
    """
    Return (rows (m, 12 n), reports) of several bags.

    ``scenarios``: None (paper_default for all), one Scenario for all, or a list (one per
    bag); all of one arm (n joints).  Errors of a bag (missing, wrong topics, another arm's
    joints) raise with the bag's path.
    """
    paths = list(paths)
    if scenarios is None or not isinstance(scenarios, (list, tuple)):
        scenarios = [scenarios] * len(paths)
    if len(scenarios) != len(paths):
        raise ValueError(f'{len(scenarios)} scenarios for {len(paths)} bags')
    rows, reports = [], []
    for path, scenario in zip(paths, scenarios):
        r, rep = bag_rows(path, scenario, design, gains, ddqd)
        if rows and r.shape[1] != rows[0].shape[1]:
            raise BagDatasetError(f'{path}: rows of {r.shape[1] // 12} joints, the bags before '
                                  f'it have {rows[0].shape[1] // 12} (one arm per training)')
        rows.append(r)
        reports.append(rep)
    return (np.concatenate(rows) if rows else np.zeros((0, ROW))), reports


def write_episode_bag(path, episode, compression='zstd', commands=True, references=True,
                      start_ns=None, custom_data=None, joint_names=None):
    """
    Write a headless :class:`.simulate.Episode` as a bag of the ROS run it stands for.

    Per tick k: /joint_states (stamp k dt; effort = torque of tick k - 1, 0 at k = 0), then
    /effort_controller/commands (the torque answering it), then /reference (stamp k dt).  Log
    and publish times are those of a real-time run started at ``start_ns`` (ns since the
    epoch; default: now): tick k at ``start_ns`` + k dt, its messages 1 us apart, so the bag
    has a real start, the run's duration and rate.  ``custom_data``: the bag information's
    ``custom_data`` (str -> str); ``joint_names``: the arm's joints (default the paper arm's,
    their number must be the episode's).  Serialised with mcap_ros2's CDR encoder (no rclpy).
    Returns the message counts per topic.
    """
    enc_js = _codec(JOINT_STATE)[1]
    enc_fa = _codec(FLOAT_ARRAY)[1]
    dt_ns = max(1, int(round(episode.dt * 1e9)))
    step_ns = max(1, min(1000, dt_ns // 4))  # between the messages of one tick
    start_ns = time.time_ns() if start_ns is None else int(start_ns)
    qos = [default_qos()]
    names = list(JOINT_NAMES if joint_names is None else joint_names)
    if len(names) != episode.q.shape[1]:
        raise ValueError(f'{len(names)} joint names for an episode of {episode.q.shape[1]} '
                         'joints')
    zero = [0.0] * len(names)
    with BagWriter(path, compression=compression, fsync=False,
                   custom_data=custom_data) as bag:
        bag.add_topic(STATE_TOPIC, JOINT_STATE, qos)
        if commands:
            bag.add_topic(COMMAND_TOPIC, FLOAT_ARRAY, qos)
        if references:
            bag.add_topic(REFERENCE_TOPIC, JOINT_STATE, qos)
        layout = {'dim': [], 'data_offset': 0}
        for k in range(len(episode.t)):
            clock = start_ns + k * dt_ns
            stamp = {'sec': (k * dt_ns) // 1_000_000_000, 'nanosec': (k * dt_ns) % 1_000_000_000}
            header = {'stamp': stamp, 'frame_id': ''}
            eff = episode.tau[k - 1].tolist() if k > 0 else zero
            bag.write(STATE_TOPIC, bytes(enc_js({
                'header': header, 'name': names, 'position': episode.q[k].tolist(),
                'velocity': episode.dq[k].tolist(), 'effort': eff})), clock)
            clock += step_ns
            if commands:
                bag.write(COMMAND_TOPIC, bytes(enc_fa({'layout': layout,
                                                       'data': episode.tau[k].tolist()})),
                          clock)
                clock += step_ns
            if references:
                bag.write(REFERENCE_TOPIC, bytes(enc_js({
                    'header': header, 'name': names,
                    'position': episode.qd[k].tolist(), 'velocity': episode.dqd[k].tolist(),
                    'effort': []})), clock)
        return bag.counts()
