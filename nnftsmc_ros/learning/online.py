"""
Online training of the DDPG compensator from live transitions, without ROS (no rclpy).

:class:`OnlineTrainer` is everything the trainer node (:mod:`nnftsmc_ros.nodes.trainer`) runs:

- the arm of ``scenario_file`` (:func:`.arm_design.scenario_arm`: the paper's arm without one, else
  the scenario's URDF arm of n joints): one agent, one replay buffer and one held-out set per
  joint, the design of the needed compensation for that arm (:func:`.arm_design.arm_design`),
  a checkpoint whose actor count is not n refused (one line), transition batches of another
  arm refused and counted (``refused_joints``);
- the replay buffers, filled with validated transition rows
  (:func:`.live.check_rows`: finite and bounded; the rest dropped and counted); every
  ``holdout_every``-th live row goes to a held-out set instead (never replayed);
- the phases of :class:`.schedule.PhaseSchedule` (supervised warm start on the hindsight u*,
  critic warm-up, DDPG of eq. 23-26 with a BC term, TD3+BC Q scaling, clipped gradients,
  delayed actor updates and target smoothing, all in :class:`.agent.DDPGConfig`);
- the publication guard (:meth:`OnlineTrainer.guard_check`): per joint, a candidate replaces the
  published actor only if its parameters and held-out scores are finite and, with ``bc``, its
  MSE to u* on the held-out transitions is not worse than the published actor's; with
  ``closed_loop`` (:mod:`.closed_loop_guard`) only if headless closed-loop rollouts on guard
  scenarios score it not worse than the published pair; a rejected DDPG actor is reset to the
  published one; with ``guard_async`` the guard's rollouts (a closed-loop check, the own rows
  of ``guard_own_rows``) run in one worker process (:class:`.closed_loop_guard.GuardWorker`),
  so the caller's thread keeps ingesting and reporting: a closed-loop check lets training go
  on (a check due while one runs is skipped, ``guard_skipped``), the own rows (recorded from
  the start) hold training before its first check until they are in; a worker that dies is
  counted (``guard_worker_deaths``; a check lost with it ``guard_dropped``) and replaced;
- versions: published version = initial version + updates at acceptance; the initial version
  is the newest of ``checkpoint_in`` and ``checkpoint_out`` (:func:`starting_point`), so a
  restarted trainer never writes an older version over ``checkpoint_out``; each run has an
  ``epoch`` (ns since 1970, above the epoch saved in ``checkpoint_out``) that the weight MAC
  covers (:mod:`.weights_auth`);
- failures of a training step (an exception, a non-finite loss or parameter) are caught,
  counted and reported; the agents restart from the last good snapshot;
- admission of a batch (:meth:`OnlineTrainer.add_message`): with a ``key``, only batches
  signed under it (:func:`.weights_auth.verify_transitions`), at a time within ``max_age``
  of the trainer's clock, whose source (the source dim, :func:`.live.transition_source`)
  moves forward: within a session the sequence number must increase, a new session must be
  signed later than the source's last batch (a replayed, reordered or older batch is
  refused); every refusal is counted per kind (``refused_*``) and in ``rejected``;
- per actor: batches and rows received, and batches lost from gaps in the sequence numbers
  (:class:`ActorCounts`), in a table of at most ``max_actors`` entries (the least recently
  seen is dropped for a new one, counted ``actors_evicted``); the status lists the
  :data:`STATUS_ACTORS` most recently seen;
- the status (:meth:`OnlineTrainer.status_dict`, strict JSON: NaN as null) and flat values for
  ``/diagnostics`` (:meth:`OnlineTrainer.diagnostic_values`).
"""

from collections import OrderedDict
import copy
from dataclasses import dataclass, field
import math
import os
import time

import numpy as np

from .arm_design import arm_design, scenario_arm
from .closed_loop_guard import (choose_job, ClosedLoopConfig, ClosedLoopGuard, Decision,
                                Evaluation, guard_scenarios, GuardWorker, own_rows_job,
                                record_rows, WorkerDied)
from .compensator import (ActorWeights, CompensatorDesign, load_checkpoint, OBS_DIM,
                          save_checkpoint, WeightError)
from .compensator import joint_scales, normalise_features
from .ddpg_config import DDPGConfig
from .live import (add_rows_to_buffers, check_rows, JointCountError, row_width, split_rows,
                   transition_source, unpack_all_transitions)
from .replay import ReplayBuffer
from .schedule import DDPG, PhaseSchedule, WARM
from .weights_auth import AuthError, check_age, MAX_AGE_S, split_transition_auth, \
    verify_transitions
from ..names import GUARDS

#: Actors listed in ``~/status`` and ``/diagnostics`` (the most recently seen); all of them
#: are counted in ``actors_tracked``.
STATUS_ACTORS = 32
#: Largest rise (RMS per joint, normalised action) of a candidate's distance to the u* of the
#: trainer's own held-out rows over the start actor's (``guard_own_rows``).
OWN_ROWS_SLACK = 0.05
#: Own-rows jobs lost with a dying worker before the trainer records them itself (inline).
OWN_ROWS_ATTEMPTS = 3
#: Kinds of refused transition batches (``refused_<kind>`` counters).
REFUSALS = ('no_key', 'unsigned', 'bad_mac', 'expired', 'replayed', 'unlabelled', 'joints')

#: The DDPG hyper-parameters of online training (the trainer node's parameter defaults).
ONLINE_DDPG = DDPGConfig(actor_lr=1e-5, bc_weight=20.0, grad_clip=1.0, policy_delay=2,
                         target_noise=0.02, q_normalise=True, logit_bound=3.0)


#: The closed-loop guard's defaults: the ``guard_*`` fields below take theirs from it.
_CLOSED_LOOP = ClosedLoopConfig()


@dataclass(frozen=True)
class OnlineConfig:
    """Everything that defines an online trainer (the node's parameters of the same names)."""

    seed: int = 0
    scenario_file: str = ''
    """Scenario file of the arm trained for (its ``robot:``; empty: the paper's arm)."""
    buffer_size: int = 200000
    batch_size: int = 256
    min_buffer: int = 1000
    publish_every: int = 200
    warm_updates: int = 3000
    critic_warmup: int = 1000
    holdout_every: int = 10
    holdout_size: int = 5000
    guard: str = 'bc'
    guard_tolerance: float = 0.0
    guard_rollback: bool = True
    guard_draws: int = _CLOSED_LOOP.draws
    guard_seed: int = _CLOSED_LOOP.seed
    guard_scenarios: tuple = _CLOSED_LOOP.scenarios
    guard_window: float = _CLOSED_LOOP.window_s
    guard_scenario_tolerance: float = _CLOSED_LOOP.scenario_tolerance
    guard_metric_tolerance: float = _CLOSED_LOOP.metric_tolerance
    guard_async: bool = False
    """The guard's rollouts in a worker process (closed_loop checks, the own rows)."""
    guard_own_rows: bool = False
    resume_newest: bool = True
    max_actors: int = 256
    transitions_max_age: float = MAX_AGE_S
    ddpg: DDPGConfig = ONLINE_DDPG
    design: CompensatorDesign = field(default_factory=CompensatorDesign)

    def validate(self):
        """Raise ValueError with the reason for a value that cannot work."""
        if self.guard not in GUARDS:
            raise ValueError(f'guard must be one of {GUARDS}, not {self.guard!r}')
        if not float(self.transitions_max_age) > 0.0:
            raise ValueError(f'transitions_max_age must be > 0 s, got '
                             f'{self.transitions_max_age!r}')
        for name in ('buffer_size', 'batch_size', 'holdout_size', 'publish_every',
                     'max_actors'):
            if int(getattr(self, name)) < 1:
                raise ValueError(f'{name} must be >= 1, got {getattr(self, name)!r}')
        for name in ('min_buffer', 'warm_updates', 'critic_warmup', 'holdout_every'):
            if int(getattr(self, name)) < 0:
                raise ValueError(f'{name} must be >= 0, got {getattr(self, name)!r}')
        if not (math.isfinite(self.guard_tolerance) and self.guard_tolerance >= 0.0):
            raise ValueError(f'guard_tolerance must be finite and >= 0, got '
                             f'{self.guard_tolerance!r}')
        if self.guard == 'closed_loop':
            self.closed_loop_config().validate()

    def closed_loop_config(self):
        """Return the :class:`.closed_loop_guard.ClosedLoopConfig` of the guard_* fields."""
        scenarios = self.guard_scenarios
        scenarios = (scenarios,) if isinstance(scenarios, str) else tuple(
            str(p) for p in scenarios or () if str(p))
        return ClosedLoopConfig(draws=int(self.guard_draws), seed=int(self.guard_seed),
                                scenarios=scenarios, window_s=float(self.guard_window),
                                tolerance=float(self.guard_tolerance),
                                scenario_tolerance=float(self.guard_scenario_tolerance),
                                metric_tolerance=float(self.guard_metric_tolerance),
                                scenario_file=str(self.scenario_file or ''))


def _checkpoint_epoch(meta):
    try:
        return int(meta.get('epoch', 0))
    except (TypeError, ValueError):
        return 0


def starting_point(checkpoint_in='', checkpoint_out='', resume_newest=True,
                   with_metadata=False):
    """
    Return (weights or None, base version, previous epoch, notes) to start a trainer from.

    ``weights`` are those of ``checkpoint_in`` (None: fresh actors), or those of
    ``checkpoint_out`` when that file holds a newer version and ``resume_newest`` is set (a
    restarted trainer continues where it stopped).  The base version is the highest of the
    two, so versions continue upward; the previous epoch is the one saved in
    ``checkpoint_out`` (0 if none); ``with_metadata`` appends the metadata of the checkpoint
    the weights come from.  A bad ``checkpoint_in`` raises :class:`WeightError`; an unreadable
    ``checkpoint_out`` is reported in ``notes`` and will be overwritten.
    """
    notes = []
    weights, base, epoch, metadata = None, 0, 0, {}
    if checkpoint_in:
        weights, metadata = load_checkpoint(checkpoint_in)
        base = weights.version
    if checkpoint_out and os.path.exists(checkpoint_out):
        try:
            out, meta = load_checkpoint(checkpoint_out)
        except WeightError as exc:
            notes.append(f'checkpoint_out {checkpoint_out} is unreadable and will be '
                         f'overwritten: {exc}')
        else:
            epoch = _checkpoint_epoch(meta)
            if out.version > base:
                if resume_newest:
                    notes.append(f'checkpoint_out {checkpoint_out} (version {out.version}) is '
                                 f'newer than checkpoint_in (version {base}): resuming from it')
                    weights, metadata = out, meta
                else:
                    notes.append(f'checkpoint_out {checkpoint_out} holds version '
                                 f'{out.version}: versions continue above it')
                base = out.version
    return (weights, base, epoch, notes) + ((metadata,) if with_metadata else ())


class ActorCounts:
    """
    Batches, rows and lost batches of one actor, from the sequence numbers of its batches.

    Sequence numbers count 0, 1, 2, ... per session.  A gap (seq > last + 1) counts
    seq - last - 1 lost batches; a new session (another session token, or seq back to 0
    without tokens: a restarted actor) is not a loss, but batches missing before its first
    one are (its seq); a seq not above the last one of the session is counted
    ``out_of_order`` (a duplicate or a late batch: its rows are stored, the loss stays).  Batches
    lost after the last one received cannot be seen.
    """

    def __init__(self):
        """Start with nothing received."""
        self.batches = self.rows = self.lost = self.sessions = self.out_of_order = 0
        self.session = None
        self.last_seq = -1
        self.last_time = None
        self.last_stamp = None  # signing time (ns) of the last batch taken, if signed

    def refusal(self, session, seq, stamp=None):
        """
        Return why a batch (session, seq, signing time ns or None) must be refused, or ''.

        Within the current session seq must increase (a replayed or reordered batch is
        refused, counted ``out_of_order``); another session is a restarted actor only if its
        batch is signed later than the last one taken (an old session's batch replayed is
        refused); unsigned, another session (or seq 0 without tokens) is taken.
        """
        if self.session is None:
            return ''
        new = session != self.session or (not session and seq == 0)
        if not new and seq <= self.last_seq:
            why = f'seq {seq} not above {self.last_seq} of session {session!r}'
        elif new and stamp is not None and self.last_stamp is not None \
                and stamp <= self.last_stamp:
            why = f'session {session!r} signed before the last batch taken'
        else:
            return ''
        self.out_of_order += 1
        return why

    def add(self, session, seq, rows, now=None):
        """Count one batch of ``rows`` rows; return the batches it shows lost."""
        lost = 0
        if self.session is None or session != self.session or (not session and seq == 0):
            self.sessions += 1
            self.session = session
            lost = seq
        elif seq > self.last_seq:
            lost = seq - self.last_seq - 1
        else:
            self.out_of_order += 1
            seq = self.last_seq
        self.last_seq = seq
        self.lost += lost
        self.batches += 1
        self.rows += int(rows)
        self.last_time = time.monotonic() if now is None else now
        return lost

    def taken(self, session, seq, rows, stamp=None):
        """Count a batch that passed :meth:`refusal`; return the batches it shows lost."""
        lost = self.add(session, seq, rows)
        if stamp is not None:
            self.last_stamp = stamp
        return lost

    def to_dict(self):
        """Return the counters (JSON)."""
        return {'batches': self.batches, 'rows': self.rows, 'lost': self.lost,
                'sessions': self.sessions, 'out_of_order': self.out_of_order,
                'last_seq': self.last_seq}


def _finite_module(module):
    return all(bool(np.all(np.isfinite(p.detach().numpy()))) for p in module.parameters())


def _same_module(a, b):
    return all(bool((p.detach() == r.detach()).all())
               for p, r in zip(a.parameters(), b.parameters()))


def _json_safe(value):
    """Return ``value`` with every non-finite float replaced by None (strict JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.generic):
        return _json_safe(value.item())
    return value


class OnlineTrainer:
    """
    Replay buffers, held-out set, phase schedule, guard, versions and checkpoints.

    Parameters
    ----------
    config : OnlineConfig
        The trainer's settings.
    checkpoint_in, checkpoint_out : str
        Initial actors (npz; empty: fresh) and where accepted actors are saved (empty: not
        saved); see :func:`starting_point`.
    on_publish : callable or None
        Called with the accepted :class:`ActorWeights` each time actors are published.
    log : callable or None
        ``log(level, text)`` for notes ('info', 'warning', 'error').
    epoch : int or None
        This run's epoch (default: ns since 1970, above the one in ``checkpoint_out``).
    key : bytes or None
        The key transition batches must be signed with (None: none checked).
    require_signed : bool or None
        Refuse unsigned batches (default: when there is a ``key``; with ``require_signed``
        and no key every batch is refused, ``refused_no_key``).

    """

    def __init__(self, config=OnlineConfig(), checkpoint_in='', checkpoint_out='',
                 on_publish=None, log=None, epoch=None, key=None, require_signed=None):
        config.validate()
        self.config = config
        self.on_publish = on_publish
        self._log = log or (lambda level, text: None)
        self.arm = scenario_arm(config.scenario_file)  # ScenarioError (one line) on a bad file
        n = self.n_joints = self.arm.n
        seed = int(config.seed)
        from .agent import DDPGAgent, expert_priors  # torch: only once the config is checked
        self.agents = [DDPGAgent(OBS_DIM, 1, config.ddpg, seed=seed + j) for j in range(n)]
        weights, self.base_version, previous_epoch, notes, meta = starting_point(
            checkpoint_in, checkpoint_out, config.resume_newest, with_metadata=True)
        for text in notes:
            self._log('warning', text)
        if weights is not None and weights.n_joints != n:
            raise WeightError(f'the checkpoint has {weights.n_joints} actors, the arm '
                              f'{self.arm.label} {n} joints')
        self.design = arm_design(n, self.arm.robot, weights, meta, config.design)
        if weights is not None:
            for agent, layers in zip(self.agents, weights.layers):
                agent.load_actor_arrays(layers)
        self.scale = joint_scales(self.design.feature_scale, n)  # (n, 5): per joint
        for agent, prior in zip(self.agents, expert_priors(self.design, self.scale, n)):
            agent.set_prior(prior)  # actors with the expert prior keep it (residual policy)
            if prior is not None and weights is None:
                agent.zero_residual()  # fresh residual actors start as the expert
        self.epoch = int(epoch) if epoch is not None else max(time.time_ns(),
                                                              previous_epoch + 1)
        clip = self.design.feature_clip
        self.clip = None if clip is None else np.asarray(clip, dtype=np.float64)
        self.squash = self.design.feature_squash
        self.buffers = [ReplayBuffer(int(config.buffer_size), OBS_DIM, 1, aux_dim=1,
                                     seed=seed + 20 + j) for j in range(n)]
        self.batch_size = int(config.batch_size)
        self.min_buffer = max(int(config.min_buffer), self.batch_size)
        self.publish_every = max(1, int(config.publish_every))
        self.schedule = PhaseSchedule(int(config.warm_updates), int(config.critic_warmup))
        self.checkpoint_out = checkpoint_out
        self.holdout_every = max(0, int(config.holdout_every))
        self.holdout = [ReplayBuffer(max(1, int(config.holdout_size)), OBS_DIM, 1, aux_dim=1,
                                     seed=seed + 40 + j) for j in range(n)]
        self._rows_seen = 0
        self.guard = str(config.guard)
        self.guard_tolerance = float(config.guard_tolerance)
        self.guard_rollback = bool(config.guard_rollback)
        self.published = [copy.deepcopy(agent.actor) for agent in self.agents]
        self.warm_actors = None
        self.published_version = self.base_version
        self.guard_accepted = [0] * n
        self.guard_rejected = [0] * n
        self.guard_nonfinite = [0] * n
        self.guard_log = []
        self.closed_loop = None
        self._pending = None  # an asynchronous closed-loop check in flight
        self.worker = GuardWorker()  # its process starts at the first job
        self.guard_async = bool(config.guard_async)
        self.guard_times = []  # s per closed-loop check (the last 50)
        if self.guard == 'closed_loop':
            self.closed_loop = ClosedLoopGuard(config.closed_loop_config())
        self.own_rows = None  # per joint (Gamma, u*) of the trainer's own rollouts
        self.own_rows_start = None  # the start actors' RMS distance to their u*
        # recorded at the first check (the published actors are still the start ones then),
        # so that a trainer starts publishing at once
        self._own_rows_due = bool(config.guard_own_rows) and self.guard in ('bc', 'q', 'both')
        self._own_job = None  # guard_async: the own rows being recorded in the worker
        self._own_attempts = 0
        self.updates = 0
        self.last_loss = float('nan')
        self.counters = {'accepted': 0, 'rejected': 0, 'dropped_rows': 0, 'nonfinite_rows': 0,
                         'out_of_bounds_rows': 0, 'training_errors': 0, 'nonfinite_losses': 0,
                         'restored': 0, 'save_errors': 0, 'published': 0,
                         'guard_skipped': 0, 'guard_dropped': 0, 'actors_evicted': 0,
                         **{f'refused_{kind}': 0 for kind in REFUSALS}}
        self.last_error = ''
        self.bag_reports = []
        self.key = key
        self.require_signed = (key is not None) if require_signed is None else \
            bool(require_signed)
        self.max_actors = int(config.max_actors)
        self.max_age = float(config.transitions_max_age)
        self.actors = OrderedDict()  # actor id -> ActorCounts, least recently seen first
        self._lost_evicted = 0  # batches lost by actors no longer in the table
        self.unlabelled_batches = 0
        self._good = None
        self._snapshot()
        if self._own_rows_due and self.guard_async:  # ready by the first check, if it can be
            self._own_rows_due = False
            self._submit_own_rows()

    def _record_own_rows(self):
        """Record the own held-out rows: rollouts of the start actors on the guard draws."""
        self._own_rows_due = False
        self._set_own_rows(record_rows(
            self.weights(), guard_scenarios(self.config.closed_loop_config()), self.design))

    def _submit_own_rows(self):
        """
        Record the own rows in the worker process (``guard_async``), from the start.

        The start actors are known at once: the worker's start (about 10 s wall at load
        average 13) and the rollouts then overlap the filling of the replay; training pauses
        before its first guard check until the rows are in (:meth:`train_steps`), so that
        check judges as the synchronous one.
        After :data:`OWN_ROWS_ATTEMPTS` jobs lost with a dying worker they are recorded here.
        """
        self._own_attempts += 1
        if self._own_attempts > OWN_ROWS_ATTEMPTS:
            self._log('error', f'guard_own_rows: the worker died {self.worker.deaths} times: '
                      'recording the own rows in the trainer itself')
            self._record_own_rows()
            return
        try:
            from .training import LAW_GAINS
            self._own_job = self.worker.submit(
                own_rows_job, self.weights(), guard_scenarios(self.config.closed_loop_config()),
                self.design, LAW_GAINS)
        except WorkerDied as exc:
            self._log('warning', f'guard_own_rows: {exc}')
            self._submit_own_rows()

    def _poll_own_rows(self, wait=False):
        """Take the own rows when the worker has them; return True if none is awaited."""
        job = self._own_job
        if job is None:
            return True
        if not wait and not job.done():
            return False
        self._own_job = None
        try:
            rows = self.worker.result(job)
        except WorkerDied as exc:
            self._log('warning', f'guard_own_rows: {exc}: started again')
            self._submit_own_rows()
            return self._own_job is None
        except Exception as exc:  # noqa: B902 - the guard goes on without its own rows
            self.counters['training_errors'] += 1
            self.last_error = f'guard_own_rows failed: {type(exc).__name__}: {exc}'
            self._log('error', self.last_error)
            return True
        self._set_own_rows(rows)
        if self.closed_loop is None:
            self.worker.close()  # its only job is done: free the process
        return True

    def _set_own_rows(self, rows):
        """Keep the valid own rows (normalised per joint) and the start actors' distance."""
        rows = rows[check_rows(rows)[0]]
        if not rows.shape[0]:
            self._log('warning', 'guard_own_rows: no valid row from the rollouts')
            return
        n = self.n_joints
        obs, _, _, u_star = split_rows(rows, n)
        self.own_rows = [(normalise_features(obs[:, j], self.scale[j], self.clip, self.squash),
                          u_star[:, j:j + 1]) for j in range(n)]
        self.own_rows_start = [self.own_rms(j, self.published[j]) for j in range(n)]

    def own_rms(self, j, actor=None):
        """Return the RMS distance of joint j's actor to the u* of the own rows (nan: none)."""
        if self.own_rows is None:
            return float('nan')
        obs, u_star = self.own_rows[j]
        return math.sqrt(self.agents[j].actor_mse(obs, u_star, actor))

    # ------------------------------------------------------------------ versions, weights
    @property
    def version(self):
        """Return the version of the published (accepted) weights."""
        return self.published_version

    @property
    def train_version(self):
        """Return the version the actors being trained would have (initial + updates)."""
        return self.base_version + self.updates

    @property
    def phase(self):
        """Return 'warm' (supervised warm start) or 'ddpg'."""
        return 'warm' if self.schedule.is_warm(self.updates) else 'ddpg'

    def weights(self):
        """Return the published (accepted) actors as :class:`ActorWeights`."""
        from .agent import DDPGAgent
        layers = [DDPGAgent.module_arrays(actor) for actor in self.published]
        return ActorWeights.for_design(layers, self.design, self.published_version)

    def training_weights(self):
        """Return the actors being trained (not necessarily accepted) as ActorWeights."""
        from .training import make_weights
        return make_weights(self.agents, self.design, self.train_version)

    def metadata(self):
        """Return the JSON metadata saved with a checkpoint."""
        return _json_safe({'source': 'trainer node', 'robot': self.arm.label,
                           'n_joints': self.n_joints,
                           'config': {'design': self.design.to_dict()},
                           'updates': self.updates,
                           'transitions': len(self.buffers[0]), 'guard': self.guard,
                           'guard_accepted': self.guard_accepted,
                           'guard_rejected': self.guard_rejected,
                           'guard_log': self.guard_log[-50:], 'epoch': self.epoch,
                           'guard_closed_loop': self._closed_loop_meta(),
                           'schedule': self.schedule.to_dict()})

    def _closed_loop_meta(self):
        if self.closed_loop is None:
            return None
        c = self.closed_loop.config
        return {'draws': c.draws, 'seed': c.seed, 'scenarios': list(c.scenarios),
                'window_s': c.window_s, 'tolerance': c.tolerance,
                'scenario_tolerance': c.scenario_tolerance,
                'metric_tolerance': c.metric_tolerance,
                'cost': {'pos': c.cost.pos, 'vel': c.cost.vel, 'tv': c.cost.tv},
                'start_cost': (None if self.closed_loop.start is None
                               else self.closed_loop.start.cost),
                'check_s': self.guard_timing()}

    def publish(self):
        """Save the published actors (if ``checkpoint_out``) and hand them to ``on_publish``."""
        weights = self.weights()
        self.save()
        if self.on_publish is not None:
            self.on_publish(weights)
        self.counters['published'] += 1
        return weights

    def save(self):
        """Write the published actors to ``checkpoint_out`` (atomically); False on failure."""
        if not self.checkpoint_out:
            return False
        tmp = self.checkpoint_out + '.tmp.npz'
        try:
            save_checkpoint(tmp, self.weights(), self.metadata())
            os.replace(tmp, self.checkpoint_out)
        except (OSError, WeightError) as exc:
            self.counters['save_errors'] += 1
            self.last_error = f'could not save {self.checkpoint_out}: {exc}'
            self._log('error', self.last_error)
            return False
        return True

    # ------------------------------------------------------------------ transitions in
    def add_message(self, data, dims, now_ns=None):
        """
        Admit one transition message (data, dims) and store its good rows.

        Returns (accepted, reason).  Refused as a whole (counted in ``rejected`` and, for the
        admission checks of the module docstring, in ``refused_<kind>``): a bad layout; with
        ``require_signed`` a batch without a valid MAC under ``key``, signed more than
        ``transitions_max_age`` s from ``now_ns`` (ns since 1970, default now), without a
        source, or not moving its source forward (:meth:`ActorCounts.refusal`).  Rows that
        are non-finite or out of bounds are dropped and counted, the others stored
        (:meth:`add_rows`).
        """
        stamp = None
        try:
            if self.require_signed:
                if self.key is None:
                    return self._refuse('no_key', 'no key to check transition batches')
                dims, stamp = verify_transitions(self.key, data, dims)
                late = check_age(stamp, time.time_ns() if now_ns is None else now_ns,
                                 self.max_age)
                if late:
                    return self._refuse('expired', f'transition batch {late}')
            else:
                dims, _ = split_transition_auth(dims)  # unchecked without a key
            rows = unpack_all_transitions(data, dims, self.n_joints)
            source = transition_source(dims)
        except AuthError as exc:
            return self._refuse('unsigned' if 'unsigned' in str(exc) else 'bad_mac', str(exc))
        except JointCountError as exc:
            return self._refuse('joints', str(exc))
        except (ValueError, TypeError) as exc:
            self.counters['rejected'] += 1
            return False, str(exc)[:300]
        if source is None:
            if self.require_signed:
                return self._refuse('unlabelled', 'signed batch without a source dim')
            self.unlabelled_batches += 1
        else:
            actor, session, seq = source
            counts = self.actors.get(actor)
            if counts is not None:
                why = counts.refusal(session, seq, stamp)
                if why:
                    return self._refuse('replayed', f'actor {actor[:80]!r}: {why[:200]}')
                self.actors.move_to_end(actor)
            else:
                counts = self.actors[actor] = ActorCounts()
                while len(self.actors) > self.max_actors:
                    self._lost_evicted += self.actors.popitem(last=False)[1].lost
                    self.counters['actors_evicted'] += 1
            counts.taken(session, seq, rows.shape[0], stamp)
        self.counters['accepted'] += 1
        if rows.shape[0] == 0:
            return True, '0 rows stored'
        n = self.add_rows(rows)
        dropped = rows.shape[0] - n
        return True, f'{n} rows stored, {dropped} dropped' if dropped else f'{n} rows stored'

    def _refuse(self, kind, reason):
        """Count a refused batch (``rejected`` and ``refused_<kind>``); return (False, reason)."""
        self.counters['rejected'] += 1
        self.counters[f'refused_{kind}'] += 1
        return False, f'refused ({kind}): {reason}'

    def add_rows(self, rows, holdout=True):
        """
        Store raw transition rows (m, 12 n) with their reward (:func:`.live.reward`).

        Rows that fail :func:`.live.check_rows` are dropped and counted.  Every
        ``holdout_every``-th good row (counted over the rows received live) goes to the
        held-out set of the guard instead of the replay; ``holdout=False`` (rows preloaded
        from bags) stores them all in the replay.  Returns the number of rows stored.
        """
        rows = np.asarray(rows, dtype=np.float64).reshape(-1, row_width(self.n_joints))
        good, nonfinite, bounds = check_rows(rows, self.n_joints)
        if nonfinite or bounds:
            self.counters['nonfinite_rows'] += nonfinite
            self.counters['out_of_bounds_rows'] += bounds
            self.counters['dropped_rows'] += nonfinite + bounds
            rows = rows[good]
        stored = rows.shape[0]
        if holdout and self.holdout_every > 0:
            held = (self._rows_seen + np.arange(rows.shape[0])) % self.holdout_every == 0
            self._rows_seen += rows.shape[0]
            if held.any():
                add_rows_to_buffers(self.holdout, rows[held], self.scale, clip=self.clip,
                                    squash=self.squash)
            rows = rows[~held]
        if rows.shape[0]:
            add_rows_to_buffers(self.buffers, rows, self.scale, clip=self.clip,
                                squash=self.squash)
        return stored

    def load_bags(self, paths, scenario_path=None):
        """Preload the replay with the transitions of bags (raises BagError on a bad bag)."""
        from ..arm.scenario import load_scenario
        from ..bags.dataset import load_bags
        scenario = load_scenario(scenario_path or self.config.scenario_file or None)
        rows, reports = load_bags(paths, scenario, self.design)
        for report in reports:
            self._log('info', f'bag: {report.summary()}')
        self.bag_reports.extend(reports)
        if rows.shape[0]:
            self.add_rows(rows, holdout=False)
        return rows.shape[0]

    # ------------------------------------------------------------------ the guard
    def holdout_scores(self, j, actor=None):
        """
        Return (MSE to u*, critic value) of an actor of joint j on the held-out transitions.

        ``actor`` defaults to the one being trained; (nan, nan) without held-out transitions.
        """
        buf = self.holdout[j]
        if len(buf) == 0:
            return float('nan'), float('nan')
        batch = buf.batch_at(np.arange(len(buf)))
        agent = self.agents[j]
        return (agent.actor_mse(batch.obs, batch.aux, actor),
                agent.critic_value(batch.obs, actor))

    def guard_check(self):
        """
        Offer the actors being trained for publication; return True if one was accepted.

        Per joint, a candidate with a non-finite parameter or held-out MSE is never accepted
        (whatever the guard).  Otherwise it replaces the published actor if the guard accepts
        it on the held-out transitions (both actors scored on the same, most recent ones):
        ``bc`` its MSE to the hindsight u* is not above the published actor's times
        (1 + tolerance); ``q`` (DDPG phase after the critic warm-up only; in the warm start
        it falls back to ``bc``) the critic's Q(Gamma, mu(Gamma)) is not below the published
        actor's minus tolerance |Q|; ``both`` both; ``off`` always; ``closed_loop`` the
        closed-loop rollouts of :mod:`.closed_loop_guard` (run here, synchronously) score
        the candidate pair, or one joint's candidate with the other's published actor, not
        worse than the published pair.  With ``guard_rollback`` a rejected DDPG actor is reset
        to the published one (its optimiser state is kept).
        """
        ctx = self._guard_begin()
        if ctx is None:
            return False
        if self.guard == 'closed_loop':
            decision = self.closed_loop.choose(ctx['candidate'], ctx['published'],
                                               ctx['changed'])
            return self._guard_finish(ctx, decision)
        return self._guard_finish(ctx, None)

    def _guard_begin(self):
        """Score the held-out set, reset non-finite candidates; return the check's context."""
        last = self.schedule.phase(self.updates - 1)  # phase of the last update run
        ddpg = last != WARM  # the steps since the last check were DDPG
        critic_ready = last == DDPG
        if ddpg and not critic_ready:
            return None  # critic warm-up: the actors did not change
        if self._own_rows_due:
            self._record_own_rows()
        tol = self.guard_tolerance
        entry = {'updates': self.updates, 'phase': 'ddpg' if ddpg else 'warm'}
        ok, finite = [], []
        for j, agent in enumerate(self.agents):
            mse_c, q_c = self.holdout_scores(j)
            mse_p, q_p = self.holdout_scores(j, self.published[j])
            fin = _finite_module(agent.actor) and not (len(self.holdout[j]) and not (
                math.isfinite(mse_c) and math.isfinite(q_c)))
            bc_ok = not mse_c > mse_p * (1.0 + tol)  # nan (no held-out set): accept
            if self.own_rows is not None:  # rows no transition source feeds
                own = self.own_rms(j)
                own_ok = not own > self.own_rows_start[j] + OWN_ROWS_SLACK
                bc_ok = bc_ok and own_ok
                entry_own = {'own_rms': own, 'own_rms_start': self.own_rows_start[j],
                             'own_ok': own_ok}
            else:
                own_ok, entry_own = True, {}
            q_ok = not q_c < q_p - tol * abs(q_p)
            ok.append(fin and {'off': True, 'bc': bc_ok, 'closed_loop': True,
                               'q': (q_ok and own_ok) if critic_ready else bc_ok,
                               'both': bc_ok and (q_ok or not critic_ready)}[self.guard])
            finite.append(fin)
            entry[f'j{j + 1}'] = {'mse': mse_c, 'mse_published': mse_p, 'q': q_c,
                                  'q_published': q_p, 'accepted': bool(ok[-1]), **entry_own}
            if self.warm_actors is not None:
                entry[f'j{j + 1}']['mse_warm_start'] = self.holdout_scores(
                    j, self.warm_actors[j])[0]
            if not fin:  # never offered, never trained on
                self._reset_actor(j)
        ctx = {'entry': entry, 'ddpg': ddpg, 'ok': ok, 'finite': finite}
        if self.guard == 'closed_loop':
            changed = tuple(j for j in range(self.n_joints) if finite[j] and not _same_module(
                self.agents[j].actor, self.published[j]))
            ctx.update(candidate=self.training_weights(), published=self.weights(),
                       changed=changed)
        return ctx

    def _guard_finish(self, ctx, decision):
        """Apply a check's outcome (per joint: publish or reject and roll back)."""
        entry, ok = ctx['entry'], list(ctx['ok'])
        if decision is not None:
            taken = decision.joints
            ok = [ok[j] and j in taken for j in range(self.n_joints)]
            entry['closed_loop'] = decision.summary()
            for j in range(self.n_joints):
                entry[f'j{j + 1}']['accepted'] = bool(ok[j])
            self.guard_times = (self.guard_times + [decision.wall_s])[-50:]
        any_accepted = False
        snapshot = ctx.get('snapshot')  # asynchronous: the actors judged, not the current ones
        for j, agent in enumerate(self.agents):
            if ok[j]:
                self.published[j].load_state_dict(
                    snapshot[j] if snapshot else agent.actor.state_dict())
                self.guard_accepted[j] += 1
                any_accepted = True
            else:
                self.guard_rejected[j] += 1
                if not ctx['finite'][j]:
                    self.guard_nonfinite[j] += 1
                elif ctx['ddpg'] and self.guard_rollback:
                    self._reset_actor(j)
        self.guard_log.append(entry)
        if any_accepted:
            self.published_version = ctx.get('version', self.train_version)
        return any_accepted

    def _reset_actor(self, j):
        """Return joint j's actor (and its target) to the published one."""
        self.agents[j].actor.load_state_dict(self.published[j].state_dict())
        self.agents[j].actor_target.load_state_dict(self.published[j].state_dict())

    @property
    def guard_pending(self):
        """Return True while the worker runs a closed-loop check or records the own rows."""
        return self._pending is not None or self._own_job is not None

    @property
    def guard_job(self):
        """Return what the worker runs now: 'closed_loop', 'own_rows' or ''."""
        return 'closed_loop' if self._pending is not None else (
            'own_rows' if self._own_job is not None else '')

    def _guard_submit(self):
        """
        Start a closed-loop check of the current actors in the worker process.

        Training and ingestion go on meanwhile (the rollouts do not hold this process's GIL).
        When the verdict arrives (:meth:`_guard_poll`), accepted actors are the ones judged
        (kept at submission) and take the version they had then; a rejected DDPG actor is
        reset to the published one (the steps trained since are dropped for that joint).
        """
        ctx = self._guard_begin()
        if ctx is None:
            return
        # Training goes on meanwhile: keep the candidate that is being judged.
        ctx['snapshot'] = [copy.deepcopy(agent.actor.state_dict()) for agent in self.agents]
        ctx['version'] = self.train_version
        try:
            future = self.worker.submit(choose_job, self.closed_loop, ctx['candidate'],
                                        ctx['published'], ctx['changed'])
        except WorkerDied as exc:
            self._drop_check(exc)
            return
        self._pending = (ctx, future)

    def _drop_check(self, exc):
        """Count a closed-loop check lost with its worker: nothing published, nothing reset."""
        self.counters['guard_dropped'] += 1
        self._log('warning', f'closed-loop guard: {exc}: the check is dropped (the next '
                  'one runs in a new worker)')

    def _guard_poll(self, wait=False):
        """Apply a finished asynchronous check; return True if none is in flight any more."""
        if self._pending is None:
            return True
        ctx, future = self._pending
        if not wait and not future.done():
            return False
        self._pending = None
        try:
            decision, self.closed_loop = self.worker.result(future)
        except WorkerDied as exc:
            self._drop_check(exc)
            return True
        except Exception as exc:  # noqa: B902 - a failed check publishes nothing
            self.counters['training_errors'] += 1
            self.last_error = f'closed-loop guard failed: {type(exc).__name__}: {exc}'
            self._log('error', self.last_error)
            bad = Evaluation(np.full((1, self.n_joints), np.inf), [], 0.0, self.last_error)
            decision = Decision('', bad, bad, {}, 0.0)
        if self._guard_finish(ctx, decision):
            self.publish()
        self._snapshot()
        return True

    def close(self, wait=True):
        """
        Stop the worker process; ``wait``: first finish and apply the jobs in flight.

        Without ``wait`` (a node that stops) a job in flight is abandoned and said.
        """
        if wait:
            self._guard_poll(wait=True)
            self._poll_own_rows(wait=True)
        elif self.guard_job:
            self._log('info', f'the guard worker stops with its {self.guard_job} job '
                      'unfinished')
            self._pending = self._own_job = None
        self.worker.close()

    # ------------------------------------------------------------------ training
    def _snapshot(self):
        """Keep the agents' full state (networks, targets, optimisers) as the last good one."""
        self._good = [copy.deepcopy(agent.state_dict()) for agent in self.agents]

    def _restore(self):
        """Return the agents to the last good snapshot (after a failed step)."""
        for agent, state in zip(self.agents, self._good):
            agent.actor.load_state_dict(state['actor'])
            agent.critic.load_state_dict(state['critic'])
            agent.actor_target.load_state_dict(state['actor_target'])
            agent.critic_target.load_state_dict(state['critic_target'])
            agent.actor_opt.load_state_dict(state['actor_opt'])
            agent.critic_opt.load_state_dict(state['critic_opt'])
        self.counters['restored'] += 1

    def train_steps(self, n):
        """
        Run up to n gradient steps on both agents; return how many ran.

        Every ``publish_every`` steps (and at the end of the warm start) the guard is asked
        and accepted actors are published.  A non-finite loss stops the burst: it is counted,
        the agents return to the last good snapshot and the step is not counted.
        """
        self._guard_poll()  # apply a finished asynchronous closed-loop check
        self._poll_own_rows()
        if len(self.buffers[0]) < self.min_buffer:
            return 0
        for ran in range(n):
            k = self.updates
            if self._own_job is not None and self._check_due(k):
                return ran  # the check after this step needs the own rows: not in yet
            warm = self.schedule.is_warm(k)
            if self.schedule.starts_ddpg(k):
                self._start_ddpg()
            losses = []
            for agent, buf in zip(self.agents, self.buffers):
                batch = buf.sample(self.batch_size)
                if warm:
                    losses.append(agent.bc_update(batch.obs, batch.aux))
                else:
                    losses.append(agent.update(batch, update_actor=self.schedule.trains_actor(k))
                                  .critic_loss)
            loss = float(np.mean(losses))
            if not math.isfinite(loss):
                self.counters['nonfinite_losses'] += 1
                self.last_error = f'non-finite loss {loss} at update {k}: agents restored'
                self._log('error', self.last_error)
                self._restore()
                return ran
            self.last_loss = loss
            self.updates += 1
            if self._check_due(k):
                if self.closed_loop is not None and self.guard_async:
                    if self._pending is None:
                        self._guard_submit()
                    else:
                        self.counters['guard_skipped'] += 1  # the last one still runs
                    self._snapshot()
                    continue
                if self.guard_check():
                    self.publish()
                self._snapshot()
        return n

    def _check_due(self, k):
        """Return True if the guard is asked after update ``k`` (0-based) has run."""
        return (k + 1) % self.publish_every == 0 or self.schedule.ends_warm(k)

    def step(self, n):
        """
        Run :meth:`train_steps` and catch any failure; return how many steps ran (0 on error).

        An exception is counted (``training_errors``), logged and kept in ``last_error``; the
        agents return to the last good snapshot, and the next call trains on.
        """
        try:
            return self.train_steps(n)
        except Exception as exc:  # noqa: B902 - a trainer must outlive any bad step
            self.counters['training_errors'] += 1
            self.last_error = f'training step failed: {type(exc).__name__}: {exc}'
            self._log('error', self.last_error)
            try:
                self._restore()
            except Exception as again:  # noqa: B902
                self._log('error', f'could not restore the agents: {again}')
            return 0

    def _start_ddpg(self):
        """Sync the targets and keep the warm-start actors (the reference of the log)."""
        for agent in self.agents:
            agent.sync_targets()
        self.warm_actors = [copy.deepcopy(agent.actor) for agent in self.agents]

    # ------------------------------------------------------------------ reports
    def status_dict(self):
        """Return the content of ``~/status`` (strict JSON: non-finite numbers are None)."""
        last = self.guard_log[-1] if self.guard_log else {}
        c = self.counters
        return _json_safe({
            'transitions': len(self.buffers[0]), 'held_out': len(self.holdout[0]),
            'updates': self.updates, 'version': self.version,
            'train_version': self.train_version, 'epoch': self.epoch, 'loss': self.last_loss,
            'phase': self.phase, 'accepted': c['accepted'], 'rejected': c['rejected'],
            'dropped_rows': c['dropped_rows'], 'nonfinite_rows': c['nonfinite_rows'],
            'out_of_bounds_rows': c['out_of_bounds_rows'],
            'training_errors': c['training_errors'],
            'nonfinite_losses': c['nonfinite_losses'], 'save_errors': c['save_errors'],
            'last_error': self.last_error, 'guard': self.guard,
            'guard_accepted': self.guard_accepted, 'guard_rejected': self.guard_rejected,
            'guard_nonfinite': self.guard_nonfinite, 'guard_last': last,
            'guard_pending': self.guard_pending, 'guard_job': self.guard_job,
            'guard_worker': {'jobs': self.worker.jobs, 'deaths': self.worker.deaths},
            'guard_check_s': self.guard_timing(),
            'actors': self.actor_counts(), 'actors_tracked': len(self.actors),
            'actors_evicted': c['actors_evicted'],
            'refused': {kind: c[f'refused_{kind}'] for kind in REFUSALS},
            'lost_batches': self.lost_batches(),
            'unlabelled_batches': self.unlabelled_batches})

    def guard_timing(self):
        """Return {last, max, mean} s of the closed-loop checks (empty without any)."""
        t = self.guard_times
        if not t:
            return {}
        return {'last': t[-1], 'max': max(t), 'mean': sum(t) / len(t), 'checks': len(t)}

    def recent_actors(self):
        """Return [(actor id, ActorCounts)] of the :data:`STATUS_ACTORS` most recently seen."""
        recent = list(self.actors.items())[-STATUS_ACTORS:]
        return sorted(recent)

    def actor_counts(self):
        """Return {actor id: counters of :class:`ActorCounts`} (the most recently seen)."""
        return {actor: counts.to_dict() for actor, counts in self.recent_actors()}

    def lost_batches(self):
        """Return the batches lost over all actors (from sequence gaps)."""
        return self._lost_evicted + sum(counts.lost for counts in self.actors.values())

    def health(self):
        """Return (level, message): 0 OK, 1 WARN (inputs dropped or saves failed), 2 ERROR."""
        c = self.counters
        if c['training_errors'] or c['nonfinite_losses']:
            return 2, self.last_error or 'training steps failed'
        if c['save_errors']:
            return 1, self.last_error
        if self.worker.deaths:
            return 1, f'the guard worker process died {self.worker.deaths} times'
        lost = self.lost_batches()
        if lost:
            return 1, f'{lost} transition batches lost (sequence gaps)'
        if c['rejected'] or c['dropped_rows']:
            return 1, (f"{c['rejected']} transition messages rejected, "
                       f"{c['dropped_rows']} rows dropped")
        return 0, f'{self.phase}, version {self.version}'

    def diagnostic_values(self):
        """Return the flat key/value pairs of the trainer's ``/diagnostics`` status."""
        values = {'version': self.version, 'train_version': self.train_version,
                  'epoch': self.epoch, 'updates': self.updates, 'phase': self.phase,
                  'transitions': len(self.buffers[0]), 'held_out': len(self.holdout[0]),
                  'loss': self.last_loss, 'guard_accepted': sum(self.guard_accepted),
                  'guard_rejected': sum(self.guard_rejected), 'guard_job': self.guard_job,
                  'guard_worker_deaths': self.worker.deaths}
        values.update(self.counters)
        values.update({'actors': len(self.actors), 'lost_batches': self.lost_batches(),
                       'unlabelled_batches': self.unlabelled_batches})
        for actor, counts in self.recent_actors():
            for key in ('batches', 'rows', 'lost', 'sessions'):
                values[f'actor {actor} {key}'] = getattr(counts, key)
        return values
