"""
DDPG transitions rebuilt from rosbag2 MCAP bags of recorded runs (numpy only, no rclpy).

A bag of a run (any of the five laws, over ROS or written headless) holds

- ``/joint_states`` (sensor_msgs/JointState): q, dq of sample k, stamp = k dt (sim time), and
  as effort the torque applied over the step that ended at sample k;
- ``/effort_controller/commands`` (std_msgs/Float64MultiArray [tau1, tau2]): the command
  answering each state (no stamp);
- ``/reference`` (sensor_msgs/JointState): q_d, dq_d, with the stamp of the state it answers;
- optionally ``/ddpg/transitions`` (the live loop's rows, :mod:`.live`): used as they are.

From the state, reference and command streams this module rebuilds, tick by tick, the signals
the DDPG-NNFTSMC compensator would have seen, then the transition rows of :mod:`.live`
(Gamma_t, u_t, Gamma_t+1, u*_t) with the same core functions as the live path
(:func:`.controllers.nnftsmc_kernel`, :func:`.compensator.tde_estimate`,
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
- tau_base_k is the ddpg_nnftsmc law without compensation (nnftsmc_kernel, ddpg gains, the
  scenario's nominal model rho^ = (1 + model_error) rho), and the action is
  u_k = clip((tau_k - tau_base_k) / a_max, -1, 1): bags of any law are off-policy data;
- d_hat_k is the time-delay estimate over [t_k-1, t_k] from q2, dq of k - 1, dq of k and
  the torque applied over that step (the effort of state k, clamped at the torque limit as
  the controller's estimate uses it; tau_k-1 where state k has no effort) (0 at k = 0, as
  after a compensator reset); u_prev_k = u_k-1 (0 at k = 0).

A transition t -> t+1 needs Gamma_t, Gamma_t+1 and tau_t; ticks that miss a state, a
reference or a torque break the chain and the transitions that need them are dropped and
counted (:class:`BagReport`).
"""

from dataclasses import dataclass, field
import math
import os
import time

import numpy as np

from . import BagError, BagReader, BagWriter, default_qos, resolve_schema
from ..arm.dynamics import ARRAY_OPS, NominalModel
from ..control.controllers import nnftsmc_batch
from ..learning.compensator import CompensatorDesign, features, tde_estimate
from ..learning.live import hindsight_u_star, ROW, unpack_transitions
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
    """Transitions whose |tau - tau_base| > a_max on some joint (action clipped)."""
    ddqd_source: str = ''
    dropped_rows: int = 0
    """Rows of /ddpg/transitions with a non-finite value, or in malformed messages."""

    def summary(self):
        """Return a one-paragraph text of the counts."""
        keys = ('source', 'episodes', 'ticks', 'transitions', 'dropped_transitions',
                'unpaired_states', 'unpaired_references', 'unpaired_commands',
                'repeated_commands', 'torque_from_effort', 'torque_mismatch',
                'duplicate_states', 'duplicate_references', 'bad_messages', 'decode_errors',
                'saturated_actions', 'ddqd_source', 'dropped_rows')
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


@dataclass
class Streams:
    """Decoded messages of one bag, each in recording order."""

    states: list = field(default_factory=list)
    """(log_ns, stamp_ns, q (2,), dq (2,), effort (2,) or None)."""
    references: list = field(default_factory=list)
    """(log_ns, publish_ns, stamp_ns, qd (2,), dqd (2,))."""
    commands: list = field(default_factory=list)
    """(log_ns, publish_ns, tau (2,))."""
    transitions: list = field(default_factory=list)
    """Arrays of rows (n, 24)."""


def _floats(values):
    """Return a list of Python floats (from a list or an array)."""
    return values.tolist() if hasattr(values, 'tolist') else [float(v) for v in values]


def _joint_arrays(msg, need_effort=False):
    """Return (position, velocity, effort or None) in joint1, joint2 order, or None if bad."""
    names = list(msg.name)
    pos, vel, eff = _floats(msg.position), _floats(msg.velocity), _floats(msg.effort)
    if len(pos) != 2 or len(vel) != 2:
        return None
    if not names or names == list(JOINT_NAMES):
        order = (0, 1)
    elif names == list(JOINT_NAMES[::-1]):
        order = (1, 0)
    else:
        return None
    p = [pos[i] for i in order]
    v = [vel[i] for i in order]
    if not all(map(math.isfinite, p + v)):
        return None
    e = [eff[i] for i in order] if len(eff) == 2 else None
    if e is not None and not all(map(math.isfinite, e)):
        e = None
    return np.array(p), np.array(v), None if e is None else np.array(e)


def read_streams(path):
    """
    Read and decode the run topics of one bag; return (Streams, BagReport).

    Raises :class:`BagDatasetError` when the bag holds neither /ddpg/transitions nor both
    /joint_states and /reference, or when one of these topics has another type.
    """
    reader = BagReader(path)
    report = BagReport(os.path.abspath(path))
    found = {t.name: t.msgtype for t in reader.topics()}
    for name, want in TOPIC_TYPES.items():
        if name in found and found[name] and found[name] != want:
            raise BagDatasetError(f'{path}: topic {name} has type {found[name]}, expected '
                                  f'{want}')
    if TRANSITIONS_TOPIC in found:
        wanted = [TRANSITIONS_TOPIC]
        report.source = 'transitions'
    elif STATE_TOPIC in found and REFERENCE_TOPIC in found:
        wanted = [STATE_TOPIC, REFERENCE_TOPIC] + ([COMMAND_TOPIC] if COMMAND_TOPIC in found
                                                   else [])
        report.source = 'streams'
    else:
        raise BagDatasetError(
            f'{path}: no usable topics; need {TRANSITIONS_TOPIC} or both {STATE_TOPIC} and '
            f'{REFERENCE_TOPIC} (optionally {COMMAND_TOPIC}); the bag has: '
            + (', '.join(f'{n} [{t}]' for n, t in sorted(found.items())) or 'no topics'))
    streams = Streams()
    decode_js = _codec(JOINT_STATE)[0]
    decode_fa = _codec(FLOAT_ARRAY)[0]
    counts = dict.fromkeys(wanted, 0)
    for topic, _, data, log_time, publish_time in reader.messages(topics=wanted):
        counts[topic] += 1
        try:
            msg = (decode_js if TOPIC_TYPES[topic] == JOINT_STATE else decode_fa)(data)
        except Exception:  # noqa: B902 - any decoding failure of one message: count, go on
            report.decode_errors += 1
            continue
        if topic == TRANSITIONS_TOPIC:
            dims = [(d.label, d.size, d.stride) for d in msg.layout.dim]
            try:
                rows = unpack_transitions(msg.data, dims)
            except (ValueError, TypeError, IndexError):
                report.bad_messages += 1
                continue
            report.dropped_rows += int(dims[0][1]) - rows.shape[0]
            streams.transitions.append(rows)
            continue
        if topic == COMMAND_TOPIC:
            tau = np.asarray(msg.data, dtype=np.float64)
            if tau.shape != (2,) or not np.all(np.isfinite(tau)):
                report.bad_messages += 1
                continue
            streams.commands.append((log_time, publish_time or log_time, tau))
            continue
        arrays = _joint_arrays(msg)
        if arrays is None:
            report.bad_messages += 1
            continue
        stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        if topic == STATE_TOPIC:
            streams.states.append((log_time, stamp, arrays[0], arrays[1], arrays[2]))
        else:
            streams.references.append((log_time, publish_time or log_time, stamp, arrays[0],
                                       arrays[1]))
    report.messages = counts
    report.read = reader.report.summary()
    report.read_ok = reader.report.ok
    if report.source == 'streams' and not streams.states:
        raise BagDatasetError(f'{path}: no readable {STATE_TOPIC} message '
                              f'({reader.report.summary()})')
    return streams, report


@dataclass
class Episode:
    """
    Per-tick arrays of one episode (index i = tick ``ticks[i]``), NaN where missing.

    Consecutive ticks are consecutive indices; a gap of any length in the bag's ticks is held
    as one missing (NaN) index, since a transition, a difference or an estimate only ever
    joins ticks t and t + 1.  So the arrays never span more than twice the states of the
    bag, whatever its stamps (0 and 20,000 s, or 2^31 s), and the rows are those of the dense
    array.  ``ticks``: None when the episode has no gap (then ``ticks[i] = k0 + i``).
    """

    k0: int
    q: np.ndarray
    dq: np.ndarray
    effort: np.ndarray
    qd: np.ndarray
    dqd: np.ndarray
    tau_cmd: np.ndarray
    ticks: np.ndarray = None

    @property
    def n(self):
        """Return the number of ticks spanned."""
        return self.q.shape[0]

    def times(self, dt):
        """Return the time (s) of every index (a gap's index: the tick after its start)."""
        ticks = self.k0 + np.arange(self.n) if self.ticks is None else self.ticks
        return ticks * dt


def _episode_ids(log_times, starts):
    """Return, per message, the index of the last episode start at or before its log time."""
    return np.searchsorted(starts, np.asarray(log_times, dtype=np.int64), side='right') - 1


class _TickIndex:
    """Index of each tick of an episode in its arrays, one NaN index standing for each gap."""

    def __init__(self, ticks):
        self.unique = np.unique(ticks)
        gap = np.diff(self.unique) > 1
        self.position = np.arange(self.unique.size) + np.concatenate([[0], np.cumsum(gap)])
        self.n = int(self.position[-1]) + 1
        self.ticks = None
        if gap.any():
            self.ticks = self.unique[0] + np.arange(self.n)  # filled below where held
            self.ticks[self.position] = self.unique
            holes = self.position[:-1][gap] + 1
            self.ticks[holes] = self.unique[:-1][gap] + 1

    def __call__(self, k):
        """Return the index of tick k, or -1 if the episode has no state at it."""
        i = int(np.searchsorted(self.unique, k))
        return int(self.position[i]) if i < self.unique.size and self.unique[i] == k else -1


def episodes_from_streams(streams, dt, report):
    """Split and pair the streams into :class:`Episode` objects (counts go to ``report``)."""
    dt_ns = max(1, int(round(dt * 1e9)))
    states = sorted(streams.states, key=lambda m: m[0])
    ks = np.array([(m[1] + dt_ns // 2) // dt_ns for m in states], dtype=np.int64)
    logs = np.array([m[0] for m in states], dtype=np.int64)
    # A state at tick 0 after a later tick starts an episode; repeated tick-0 states (arm_sim
    # republishing state 0 until the controller answers) are duplicates of one start.
    start_idx = [0] + [i for i in range(1, len(states)) if ks[i] == 0 and ks[i - 1] != 0]
    starts = logs[start_idx]
    ep_of_state = np.searchsorted(np.array(start_idx), np.arange(len(states)), side='right') - 1
    episodes, index = [], []
    for e, first in enumerate(start_idx):
        last = start_idx[e + 1] if e + 1 < len(start_idx) else len(states)
        index.append(_TickIndex(ks[first:last]))
        n = index[-1].n
        nan2 = lambda: np.full((n, 2), np.nan)  # noqa: E731
        episodes.append(Episode(int(index[-1].unique[0]), nan2(), nan2(), nan2(), nan2(),
                                nan2(), nan2(), index[-1].ticks))
    for i, (_, _, q, dq, eff) in enumerate(states):
        ep = episodes[ep_of_state[i]]
        j = index[ep_of_state[i]](ks[i])
        if np.isfinite(ep.q[j, 0]):
            report.duplicate_states += 1
            continue
        ep.q[j], ep.dq[j] = q, dq
        if eff is not None:
            ep.effort[j] = eff
    # References: the episode is the last start logged before them; the stamp gives the tick.
    refs = sorted(streams.references, key=lambda m: m[1])
    ref_k = np.array([(m[2] + dt_ns // 2) // dt_ns for m in refs], dtype=np.int64)
    ref_ep = _episode_ids([m[0] for m in refs], starts)
    ref_j = np.full(len(refs), -1, dtype=np.int64)
    for r, (_, _, _, qd, dqd) in enumerate(refs):
        e = ref_ep[r]
        if e < 0:
            report.unpaired_references += 1
            continue
        ep = episodes[e]
        j = index[e](ref_k[r])
        if j < 0 or not np.isfinite(ep.q[j, 0]):
            report.unpaired_references += 1
            continue
        if np.isfinite(ep.qd[j, 0]):
            report.duplicate_references += 1
            continue
        ep.qd[j], ep.dqd[j] = qd, dqd
        ref_j[r] = j
    # Commands: each answers the first reference published after it (controller's clock).
    if streams.commands and refs:
        ref_pub = np.array([m[1] for m in refs], dtype=np.int64)
        cmds = sorted(streams.commands, key=lambda m: m[1])
        idx = np.searchsorted(ref_pub, np.array([m[1] for m in cmds], dtype=np.int64),
                              side='left')
        taken = {}
        for c, r in enumerate(idx):
            if r >= len(refs) or ref_j[r] < 0:
                report.unpaired_commands += 1
                continue
            if r in taken:
                report.repeated_commands += 1
            taken[r] = cmds[c][2]
        for r, tau in taken.items():
            episodes[ref_ep[r]].tau_cmd[ref_j[r]] = tau
    elif streams.commands:
        report.unpaired_commands += len(streams.commands)
    for ep in episodes:
        have_state = np.isfinite(ep.q[:, 0])
        report.unpaired_states += int(np.sum(have_state & ~np.isfinite(ep.qd[:, 0])))
    report.episodes = len(episodes)
    return episodes


def reference_acceleration(episode, scenario, dt, mode='auto'):
    """
    Return (ddq_d (n, 2), source) of an episode: from the scenario or by differencing.

    ``mode``: 'scenario' (always the scenario's reference), 'diff' (central differences of
    the /reference velocity, one-sided at the ends, NaN next to a gap) or 'auto' (the scenario
    when its q_d, dq_d match the bag's within :data:`REFERENCE_TOLERANCE`, else 'diff').
    """
    qd_s, dqd_s, ddqd_s = scenario.reference.sample_array(episode.times(dt))
    if mode not in ('auto', 'scenario', 'diff'):
        raise ValueError(f"ddqd mode must be 'auto', 'scenario' or 'diff', got {mode!r}")
    if mode == 'auto':
        ok = np.isfinite(episode.qd[:, 0])
        err = max(float(np.max(np.abs(episode.qd[ok] - qd_s[ok]), initial=0.0)),
                  float(np.max(np.abs(episode.dqd[ok] - dqd_s[ok]), initial=0.0)))
        mode = 'scenario' if err <= REFERENCE_TOLERANCE else 'diff'
    if mode == 'scenario':
        return ddqd_s, 'scenario'
    v = episode.dqd
    dd = np.full_like(v, np.nan)
    if v.shape[0] >= 3:
        dd[1:-1] = (v[2:] - v[:-2]) / (2.0 * dt)
    if v.shape[0] >= 2:
        dd[0] = (v[1] - v[0]) / dt
        dd[-1] = (v[-1] - v[-2]) / dt
    # Fall back to one-sided differences next to a missing reference.
    fwd = np.full_like(v, np.nan)
    bwd = np.full_like(v, np.nan)
    fwd[:-1] = (v[1:] - v[:-1]) / dt
    bwd[1:] = (v[1:] - v[:-1]) / dt
    dd = np.where(np.isfinite(dd), dd, np.where(np.isfinite(bwd), bwd, fwd))
    return dd, 'diff'


def episode_rows(episode, scenario, design=CompensatorDesign(), gains=None, ddqd='auto',
                 report=None):
    """
    Return the transition rows (m, 24) of one episode (layout of :mod:`.live`).

    ``scenario`` gives dt, the nominal model and (per ``ddqd``) the reference acceleration;
    ``gains`` the ddpg_nnftsmc gains of tau_base (default :data:`LAW_GAINS`).
    """
    dt = scenario.dt
    nominal = NominalModel.from_params(scenario.params, scenario.model_error)
    gains = dict(LAW_GAINS if gains is None else gains)
    a_max = np.asarray(design.a_max, dtype=np.float64)
    ddqd_arr, source = reference_acceleration(episode, scenario, dt, ddqd)
    n = episode.n
    q, dq, qd, dqd = episode.q, episode.dq, episode.qd, episode.dqd
    # Torque applied after tick i: the command, else the effort of the next state.
    tau = episode.tau_cmd.copy()
    nxt_eff = np.full((n, 2), np.nan)
    nxt_eff[:-1] = episode.effort[1:]
    have_cmd = np.isfinite(tau[:, 0])
    both = have_cmd & np.isfinite(nxt_eff[:, 0])
    use_eff = ~have_cmd & np.isfinite(nxt_eff[:, 0])
    tau[use_eff] = nxt_eff[use_eff]
    e1, e2 = q - qd, dq - dqd
    with np.errstate(invalid='ignore'):
        t1, t2, s1, s2 = nnftsmc_batch(gains, nominal, q[:, 1], dq[:, 0], dq[:, 1],
                                       e1[:, 0], e1[:, 1], e2[:, 0], e2[:, 1],
                                       ddqd_arr[:, 0], ddqd_arr[:, 1])
        tau_base = np.stack([t1, t2], axis=1)
        s = np.stack([s1, s2], axis=1)
        raw_u = (tau - tau_base) / a_max
        u = np.clip(raw_u, -1.0, 1.0)
        d_hat = np.zeros((n, 2))
        if n > 1:
            # The estimate uses the torque applied (the next state's effort: clamped at the
            # torque limit), as the controller does; the command where no effort is known.
            tau_app = np.where(np.isfinite(nxt_eff), nxt_eff, tau)
            d1, d2 = tde_estimate(nominal, q[:-1, 1], dq[:-1, 0], dq[:-1, 1], dq[1:, 0],
                                  dq[1:, 1], tau_app[:-1, 0], tau_app[:-1, 1], dt, ARRAY_OPS)
            d_hat[1:] = np.stack([d1, d2], axis=1)
    u_prev = np.zeros((n, 2))
    u_prev[1:] = u[:-1]
    sig_ok = (np.isfinite(q[:, 0]) & np.isfinite(qd[:, 0]) & np.isfinite(ddqd_arr).all(1)
              & np.isfinite(tau_base).all(1))
    tau_ok = np.isfinite(tau[:, 0]) & sig_ok
    gamma_ok = sig_ok.copy()
    if episode.k0 != 0:
        gamma_ok[0] = False  # d_hat and u_prev of the bag's first tick are unknown
    gamma_ok[1:] &= sig_ok[:-1] & tau_ok[:-1]
    ok = np.zeros(n, dtype=bool)
    ok[:-1] = gamma_ok[:-1] & gamma_ok[1:] & tau_ok[:-1]
    raw = features(e1, e2, s, d_hat, u_prev, np.ones(5)).reshape(n, 10)
    u_star = hindsight_u_star(d_hat[1:], e1[:-1], e2[:-1], design)
    idx = np.flatnonzero(ok)
    rows = np.concatenate([raw[idx], u[idx], raw[idx + 1], u_star[idx]], axis=1)
    finite = np.all(np.isfinite(rows), axis=1)
    rows = rows[finite]
    if report is not None:
        report.ticks += int(np.sum(np.isfinite(q[:, 0])))
        report.transitions += rows.shape[0]
        report.dropped_transitions += int(np.sum(np.isfinite(q[:, 0]))) - rows.shape[0]
        report.saturated_actions += int(np.sum(np.any(np.abs(raw_u[idx][finite]) > 1.0 + 1e-9,
                                                      axis=1)))
        report.torque_from_effort += int(np.sum(use_eff & sig_ok))
        report.torque_mismatch += int(np.sum(
            both & np.any(np.abs(episode.tau_cmd - nxt_eff) > TORQUE_TOLERANCE, axis=1)))
        report.ddqd_source = source if not report.ddqd_source or report.ddqd_source == source \
            else 'mixed'
    return rows.reshape(-1, ROW)


def bag_rows(path, scenario=None, design=CompensatorDesign(), gains=None, ddqd='auto'):
    """
    Return (rows (n, 24), BagReport) of one bag.

    A bag with /ddpg/transitions gives its rows as they are; otherwise they are rebuilt from
    /joint_states, /reference and /effort_controller/commands (module docstring).
    ``scenario``: the :class:`.scenario.Scenario` the run used (default paper_default).
    """
    if scenario is None:
        from ..arm.scenario import load_scenario
        scenario = load_scenario()
    streams, report = read_streams(path)
    if report.source == 'transitions':
        rows = (np.concatenate(streams.transitions) if streams.transitions
                else np.zeros((0, ROW)))
        report.transitions = rows.shape[0]
        return rows, report
    chunks = [episode_rows(ep, scenario, design, gains, ddqd, report)
              for ep in episodes_from_streams(streams, scenario.dt, report)]
    rows = np.concatenate(chunks) if chunks else np.zeros((0, ROW))
    return rows, report


def load_bags(paths, scenarios=None, design=CompensatorDesign(), gains=None, ddqd='auto'):
    """
    Return (rows (n, 24), reports) of several bags.

    ``scenarios``: None (paper_default for all), one Scenario for all, or a list (one per
    bag).  Errors of a bag (missing, wrong topics) raise with the bag's path.
    """
    paths = list(paths)
    if scenarios is None or not isinstance(scenarios, (list, tuple)):
        scenarios = [scenarios] * len(paths)
    if len(scenarios) != len(paths):
        raise ValueError(f'{len(scenarios)} scenarios for {len(paths)} bags')
    rows, reports = [], []
    for path, scenario in zip(paths, scenarios):
        r, rep = bag_rows(path, scenario, design, gains, ddqd)
        rows.append(r)
        reports.append(rep)
    return (np.concatenate(rows) if rows else np.zeros((0, ROW))), reports


def write_episode_bag(path, episode, compression='zstd', commands=True, references=True,
                      start_ns=None, custom_data=None):
    """
    Write a headless :class:`.simulate.Episode` as a bag of the ROS run it stands for.

    Per tick k: /joint_states (stamp k dt; effort = torque of tick k - 1, 0 at k = 0), then
    /effort_controller/commands (the torque answering it), then /reference (stamp k dt).  Log
    and publish times are those of a real-time run started at ``start_ns`` (ns since the
    epoch; default: now): tick k at ``start_ns`` + k dt, its messages 1 us apart, so the bag
    has a real start, the run's duration and rate.  ``custom_data``: the bag information's
    ``custom_data`` (str -> str).  Serialised with mcap_ros2's CDR encoder (no rclpy).
    Returns the message counts per topic.
    """
    enc_js = _codec(JOINT_STATE)[1]
    enc_fa = _codec(FLOAT_ARRAY)[1]
    dt_ns = max(1, int(round(episode.dt * 1e9)))
    step_ns = max(1, min(1000, dt_ns // 4))  # between the messages of one tick
    start_ns = time.time_ns() if start_ns is None else int(start_ns)
    qos = [default_qos()]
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
            eff = episode.tau[k - 1].tolist() if k > 0 else [0.0, 0.0]
            bag.write(STATE_TOPIC, bytes(enc_js({
                'header': header, 'name': list(JOINT_NAMES), 'position': episode.q[k].tolist(),
                'velocity': episode.dq[k].tolist(), 'effort': eff})), clock)
            clock += step_ns
            if commands:
                bag.write(COMMAND_TOPIC, bytes(enc_fa({'layout': layout,
                                                       'data': episode.tau[k].tolist()})),
                          clock)
                clock += step_ns
            if references:
                bag.write(REFERENCE_TOPIC, bytes(enc_js({
                    'header': header, 'name': list(JOINT_NAMES),
                    'position': episode.qd[k].tolist(), 'velocity': episode.dqd[k].tolist(),
                    'effort': []})), clock)
        return bag.counts()
