"""
The controller's tick, without ROS: state in, torque, reference and diagnostics out.

:class:`ControllerStep` holds what the controller node holds between two states: the law,
the compensator (and a swap waiting for the next tick), the tick timeline, the fault latch,
the counters, the episode record and the last compute times.  Per state
(:meth:`ControllerStep.step`), in the headless loop's order (``control/simulate.py``):

1. check the state (:func:`.state_check.check_joint_state`) and its tick
   (:class:`.state_check.Timeline`, ``max_state_age``): a rejected state gets no answer;
2. a republish of the last answered tick gets the same command again, not a second law step;
   tick 0 starts a new episode (law, compensator and record reset);
3. sample the reference at t_k = k dt, ``law.compute`` (eq. 11-12 and the others), check
   the torque: an exception, a non-finite torque or |tau| > ``fault_torque`` latches a
   **fault**: from then on every valid state is answered with :data:`SAFE_TORQUE` (zero:
   torque off, as arm_sim's watchdog does) without running the law, until :meth:`reset`
   (the node's ``~/reset``).  A new episode does not clear it.

Before the law computes, the state's effort (the torque arm_sim applied) gives the loop delay
of the commands (:class:`.loop_delay.LoopDelay`); while its median over the last 20 ticks is
at least ``max_loop_delay`` periods (a real-time controller too slow for the stiff
time-delay loop), a law with a time-delay estimate (tde_nnftsmc, ddpg_nnftsmc) hands over
to NNFTSMC with its own gains (eq. 11-12, switching term included), until the median is back
to 0; the law then starts with a fresh estimate (``handed_over`` on /diagnostics, WARN).

:func:`state_layout` is the ``/controller/state`` vector of n joints (:meth:`fill_state`):
4 + 4 n values, :data:`STATE_LAYOUT` the paper arm's 12.  A URDF arm (the scenario's
``robot:``) is served the same way: the law on its nominal model, states naming its joints
(:func:`model_joint_names`), n torques per command.
"""

import math
import time

import numpy as np

from .controllers import STAGE_LAWS, validate_gains
from .loop_delay import LoopDelay
from .parameters import PARAMETERS, plan_changes
from .record import EpisodeRecord
from .simulate import build_law
from .state_check import (check_age, check_joint_state, EPISODE, joint_order, MAX_JUMP_S,
                          max_tick, Rejected, REPEAT, RESYNC, Timeline)
from ..arm.joint_trajectory import Hold, TrajectoryRefused
from ..arm.limits import MAX_TORQUE, within
from ..names import JOINT_NAMES


def state_layout(n):
    """
    Return the names of the ``~/state`` entries of an arm of n joints (4 + 4 n), in order.

    e1 = q - q_d (rad), e2 = dq - dq_d (rad/s), a = DDPG compensation (N m, 0 for the other
    laws), compensator_version = -1 without a compensator, compute_us = law.compute time (us).
    """
    per = [tuple(f'{block}{j}' for j in range(1, n + 1)) for block in ('s', 'e1_', 'e2_', 'a')]
    return ('k', 't') + sum(per, ()) + ('compensator_version', 'compute_us')


#: The paper arm's ``~/state`` entries (12).
STATE_LAYOUT = state_layout(2)
#: N m; the torque answered while a fault is latched (the paper arm's; n zeros in general).
SAFE_TORQUE = (0.0, 0.0)
#: Kinds of :class:`Answer`.
COMMAND, REPEATED, SAFE, REJECTED = 'command', 'repeat', 'safe', 'rejected'
#: Counters, all reported on /diagnostics (``ticks``: states answered with a new tick,
#: ``commands``: commands sent, republishes included; ``rejected_*``: states not answered).
COUNTERS = ('states', 'ticks', 'commands', 'rejected_size', 'rejected_names', 'rejected_nonfinite',
            'rejected_out_of_bounds', 'rejected_tick', 'rejected_stale', 'rejected_jump',
            'resynced', 'repeated', 'nonfinite_torque', 'torque_out_of_bounds', 'law_errors',
            'faults', 'fault_ticks', 'callback_errors', 'episodes', 'waiting_weights',
            'effort_ignored', 'rejected_period')
#: Compute times kept for the p50 / p99 on /diagnostics.
COMPUTE_WINDOW = 1000


class Answer:
    """What to do with one state: ``kind``, tick ``k``, torque ``tau`` (N m), ``reason``."""

    __slots__ = ('kind', 'k', 'tau', 'reason', 'computed')

    def __init__(self, kind, k, tau=None, reason=None, computed=False):
        """Store the answer (``computed``: the law ran this tick)."""
        self.kind, self.k, self.tau, self.reason, self.computed = kind, k, tau, reason, computed


def applied_torque(names, effort, joint_names=JOINT_NAMES):
    """
    Return the effort, N m, in ``joint_names`` order, or None if it is not usable.

    ``names`` are the state's joint names (already checked by ``check_joint_state``);
    usable = one finite value within ``MAX_TORQUE`` per name.
    """
    if len(effort) != len(names):
        return None
    try:
        if tuple(names) == tuple(joint_names):
            tau = tuple(map(float, effort))
        else:
            tau = tuple(float(effort[i]) for i in joint_order(names, joint_names, True))
    except (TypeError, ValueError, Rejected):
        return None
    if within(tau, MAX_TORQUE):  # NaN fails too
        return tau
    return None


def model_joint_names(scenario):
    """Return the joints of the scenario's arm, in the order of the law's arrays."""
    robot = getattr(scenario, 'robot', None)
    return JOINT_NAMES if robot is None else tuple(robot.joint_names)


def arm_gains(scenario, law, gains):
    """
    Return the gains to build ``law`` with on the scenario's arm (``controllers.make_law``).

    The node's parameters default to the paper arm's gains; on a URDF arm only the gains that
    differ from those are passed on, the others are the arm's own defaults
    (``controllers.default_gains``), as the headless benchmark uses.
    """
    if getattr(scenario, 'robot', None) is None:
        return gains
    paper = validate_gains(law)
    return {key: value for key, value in gains.items() if paper.get(key) != value}


def load_checkpoint_compensator(scenario, path):
    """
    Return the compensator of checkpoint ``path`` bound to the scenario's nominal model.

    The paper's arm: the closed form rho^ = (1 + model_error) rho (eq. 2, 28-29); a URDF arm:
    the nominal model of ``arm.robot_plant.plant_and_model`` (the one the law uses).  Any bad
    file raises :class:`nnftsmc_ros.learning.compensator.WeightError` (a ValueError) with a
    one-line reason.
    """
    from ..learning.compensator import load_compensator
    if getattr(scenario, 'robot', None) is None:
        from ..arm.dynamics import NominalModel
        nominal = NominalModel.from_params(scenario.params, scenario.model_error)
    else:
        from ..arm.robot_plant import plant_and_model
        nominal = plant_and_model(scenario)[1]
    return load_compensator(path, nominal, scenario.dt)


class ControllerStep:
    """
    One controller's tick logic for a scenario (reference, dt, nominal model).

    Parameters
    ----------
    scenario : nnftsmc_ros.arm.scenario.Scenario
    law_name : str
        One of ``LAW_NAMES``.
    gains : dict
        {law: full gain dict} for every law (validated).
    compensator : object or None
        The ddpg_nnftsmc compensator (``reset()``, ``__call__(signals)``).
    version_of : callable or None
        Returns the compensator version to report (live learning); default: the
        compensator's ``version`` attribute, -1 without one.
    fault_torque : float
        N m; a computed |tau| above it latches a fault.
    max_state_age : float
        s; states older than this by the caller's clock are stale (0: no age check).
    max_loop_delay : float
        Periods; the median loop delay at which a time-delay law hands over to NNFTSMC (0:
        never; the delay is measured and reported in any case).
    saturation : str
        The output stage of ddpg_nnftsmc / tde_nnftsmc at the effort limits ('clamp', 'scale',
        'allocate'; '': the arm's default, ``controllers.default_saturation``); the other
        laws (the NNFTSMC fallback among them) clamp.

    """

    def __init__(self, scenario, law_name, gains, compensator=None, version_of=None,
                 fault_torque=1e4, max_state_age=0.0,
                 max_loop_delay=PARAMETERS['max_loop_delay'].default, saturation=''):
        """Build the law and the empty record."""
        self.scenario = scenario
        self.saturation = saturation or None
        self.dt = scenario.dt
        self._sample = scenario.reference.sample
        self.gains = gains
        self.compensator = compensator
        self.compensator_version = None  # None: ask the compensator (its ``version``)
        self.version_of = version_of
        self.fault_torque = float(fault_torque)
        self.max_state_age = float(max_state_age)
        self.loop = LoopDelay(limit=max_loop_delay)
        self._fallback_law = self._fallback_gains = None
        self._fallen_back = False
        self._pending = None
        last = max_tick(scenario.steps)
        self.timeline = Timeline(last, max(1, int(round(MAX_JUMP_S / self.dt))))
        self.counters = dict.fromkeys(COUNTERS, 0)
        self.fault = None
        self.last_command = None
        self.last_tick = None
        self._compute = np.zeros(COMPUTE_WINDOW)
        self._computed = 0
        self.law_name = law_name
        self.law = self.build(law_name, gains[law_name])
        self._active = self.law  # the law that computed the last tick (the fallback or it)
        self.n = self.law.n
        self.safe_torque = (0.0,) * self.n
        self.layout = state_layout(self.n)
        self.record = EpisodeRecord(last + 1, joints=self.n)
        self.joint_names, self.extra_ok = model_joint_names(scenario), False
        if len(self.joint_names) != self.n:  # a scenario bug: the law and the model disagree
            raise ValueError(f'{law_name}: {self.n} joints, but the model names '
                             f'{len(self.joint_names)}: {list(self.joint_names)}')
        self.follower = self.stamps = None  # see use_trajectories, use_stamps
        self.now = 0.0  # s: the time of the last answered tick

    # ------------------------------------------------------------------ reference and time
    def use_trajectories(self, follower, hold_first=False):
        """
        Take the reference from ``follower`` (a ``joint_trajectory.TrajectoryFollower``).

        At every episode start it is reset to its base: the scenario's reference (arm_sim's
        ticks), or, with :meth:`use_stamps` or ``hold_first``, the hold of the first state's
        position.  While a trajectory runs its path tolerance is checked on every tick (a
        violation holds q).
        """
        self.follower = follower
        self.hold_first = bool(hold_first)
        self._sample = follower.sample

    def use_stamps(self, stamps, joint_names, extra_ok=True):
        """
        Run against a real driver: ticks and times from ``stamps`` (a ``StampClock``).

        ``joint_names``: the driven joints, in the order of the law's arrays; ``extra_ok``:
        states may name more joints (a joint_state_broadcaster).  No fixed run length: the
        record keeps its first ticks only (its capacity).
        """
        self.stamps = stamps
        self.joint_names, self.extra_ok = tuple(joint_names), bool(extra_ok)

    def trajectory_time(self, stamp_ns):
        """Return a trajectory's start time (s) on the ticks' timeline; None for stamp 0."""
        if stamp_ns == 0:
            return None
        return self.stamps.time(stamp_ns) if self.stamps is not None else stamp_ns * 1e-9

    def submit_trajectory(self, names, points, stamp_ns=0, clock=None):
        """
        Queue a trajectory on the follower: start at ``stamp_ns`` (the states' clock; 0: now).

        ``points``: (positions, velocities, accelerations, time_from_start s) each; ``clock``
        (s, monotonic) feeds the flood limit.  Returns the ``Goal``; raises
        ``TrajectoryRefused`` (counted), also before the first answered state
        (``refused_no_state``: the reference starts there).
        """
        last = self.stamps.last if self.stamps is not None else self.timeline.last_k
        if last is None:
            self.follower.counters['refused_no_state'] += 1
            raise TrajectoryRefused('refused_no_state', 'refused: no joint state answered yet '
                                    '(the reference starts at the first one)')
        return self.follower.submit(names, points, self.trajectory_time(stamp_ns), self.now,
                                    clock)

    def _reset_reference(self, q):
        if self.follower is not None:
            hold = q is not None and (self.stamps is not None or self.hold_first)
            self.follower.reset(Hold(q) if hold else self.scenario.reference)

    # ------------------------------------------------------------------ law and compensator
    def build(self, name, gains):
        """Return a fresh law ``name`` with ``gains`` (the compensator for ddpg_nnftsmc)."""
        comp = self.compensator if name == 'ddpg_nnftsmc' else None
        stage = self.saturation if name in STAGE_LAWS else None
        return build_law(self.scenario, name, arm_gains(self.scenario, name, gains), comp,
                         stage)

    def _fallback(self):
        """Return the NNFTSMC law (its current gains) that stands in for a too-slow loop."""
        gains = self.gains['nnftsmc']
        if self._fallback_law is None or self._fallback_gains is not gains:
            self._fallback_law, self._fallback_gains = self.build('nnftsmc', gains), gains
        return self._fallback_law

    def set_compensator(self, compensator, version=None):
        """
        Swap the DDPG-NNFTSMC compensator between two ticks (None: a = 0).

        ``version`` (a number) is reported on ``~/state``.  Safe to call from another
        thread: the swap happens at the start of the next answered tick.
        """
        self._pending = (compensator, None if version is None else float(version))

    def version(self):
        """Return the version of the compensator in use (-1 without one)."""
        if self.version_of is not None:
            return float(self.version_of())
        if self.compensator_version is not None:
            return self.compensator_version
        return float(getattr(self.compensator, 'version', -1))

    def _apply_pending(self):
        pending, self._pending = self._pending, None
        self.compensator, self.compensator_version = pending
        if self.law_name == 'ddpg_nnftsmc':
            self.law.set_compensator(self.compensator)

    def change(self, changes):
        """
        Validate and apply run-time parameter changes {name: value}; return (ok, reason, plan).

        On any bad value nothing changes (the running law object, its gains and the
        compensator stay) and ``reason`` says why.  A checkpoint that does not load is
        refused the same way.  ``plan.settings`` are the other run-time parameters (valid).
        """
        try:
            plan = plan_changes(self.law_name, self.gains, changes)
            for law, gains in plan.gains.items():  # per-joint lists: one per joint of the arm
                validate_gains(law, gains, bounds={}, n=self.law.n)
        except ValueError as exc:
            return False, str(exc), None
        compensator = None
        if plan.checkpoint:
            try:
                compensator = load_checkpoint_compensator(self.scenario, plan.checkpoint)
            except (OSError, ValueError) as exc:
                return False, f'checkpoint {plan.checkpoint!r} refused: {exc}', None
        new_law = None
        if plan.rebuild:
            try:
                new_law = self.build(plan.law_name, plan.gains[plan.law_name])
            except ValueError as exc:
                return False, str(exc), None
        # Everything is valid: commit (between two ticks: callbacks never overlap).
        self.gains = plan.gains
        if new_law is not None:
            self.law, self.law_name = new_law, plan.law_name
        elif plan.gains_changed:
            self.law.gains = arm_gains(self.scenario, plan.law_name, plan.gains[plan.law_name])
        for name in ('max_state_age', 'fault_torque'):
            if name in plan.settings:
                setattr(self, name, plan.settings[name])
        if 'max_loop_delay' in plan.settings:
            self.loop.limit = float(plan.settings['max_loop_delay'])
        if plan.checkpoint is not None:
            self.set_compensator(compensator, getattr(compensator, 'version', None))
        return True, '', plan

    # ------------------------------------------------------------------ the tick
    def step(self, names, position, velocity, k, stamp_ns=0, now_ns=0, effort=None):
        """
        Answer one joint state (names, positions rad, velocities rad/s) at tick k.

        ``stamp_ns`` and ``now_ns`` (the caller's clock) serve the ``max_state_age`` check.
        ``effort`` (N m, in ``names`` order; arm_sim: the torque applied over the step that
        ended at this state) is handed to a law with a time-delay estimate
        (``controllers.AppliedTorque.set_applied``) before it computes; an empty one is
        ignored, one that is not n finite values within ``MAX_TORQUE`` is ignored and counted
        (``effort_ignored``): the law then uses its own output clamped to the scenario's
        torque limit.
        Returns an :class:`Answer`: COMMAND (publish ``tau``, n torques, the reference and
        :meth:`fill_state`), REPEATED (publish ``tau`` again), SAFE (publish ``tau`` =
        ``safe_torque``, zeros, and the reference; a fault is latched) or REJECTED (publish
        nothing; ``reason`` is the :class:`Rejected`).
        """
        counters = self.counters
        counters['states'] += 1
        names = tuple(names)  # once: both checks below compare it with joint_names
        try:
            q, dq = check_joint_state(names, position, velocity, self.joint_names,
                                      self.extra_ok)
            if self.stamps is None:
                decision = self.timeline.classify(k, self.last_command is not None)
                t = k * self.dt
            else:  # a real driver: k and t from the stamps
                decision, k, t = self.stamps.classify(stamp_ns)
            if decision == REPEAT:
                counters['repeated'] += 1
                counters['commands'] += 1
                return Answer(REPEATED, k, self.last_command)
            if decision == EPISODE:
                self.start_episode()
                self._reset_reference(q)
            if self.max_state_age > 0.0:
                check_age(stamp_ns, now_ns, self.max_state_age)
        except Rejected as rejected:
            counters[rejected.counter] += 1
            return Answer(REJECTED, k, reason=rejected)
        if decision == RESYNC:
            counters['resynced'] += 1
            self.record.truncate(k)
        if self._pending is not None:
            self._apply_pending()
        qd, dqd, ddqd = self._sample(t)
        if self.follower is not None and self.follower.check_path(q, qd) is not None:
            qd, dqd, ddqd = self._sample(t)  # aborted: the hold of q
        self._reference = (qd, dqd)
        self._reference_acc = ddqd
        self._measured = (q, dq)
        self.now = t
        if self.stamps is None:
            self.timeline.accept(k)
        else:
            self.stamps.accept(stamp_ns, k)
        counters['ticks'] += 1
        counters['commands'] += 1
        if self.fault is not None:
            counters['fault_ticks'] += 1
            return self._safe(k, qd, dqd, 0, False)
        law = self.law
        if effort is not None and len(effort):
            applied = applied_torque(names, effort, self.joint_names)
            if applied is not None:  # finite floats: no second conversion
                self.loop.observe_finite(k, applied)
            if hasattr(law, 'set_applied'):
                if applied is None:
                    counters['effort_ignored'] += 1
                else:
                    law.set_applied(applied)
        if hasattr(law, 'forget_estimate'):  # a time-delay loop: too slow -> NNFTSMC
            if self.loop.degraded:
                self._fallen_back = True
                law = self._fallback()
            elif self._fallen_back:
                self._fallen_back = False
                law.forget_estimate()
        self._active = law
        c0 = time.perf_counter_ns()
        try:
            tau = tuple(law.compute(t, q, dq, qd, dqd, ddqd))
        except (ArithmeticError, ValueError) as exc:
            compute_ns = time.perf_counter_ns() - c0
            self._latch('law_errors', f'{self.law_name} raised {type(exc).__name__}: {exc} '
                        f'at t = {t} s')
            return self._safe(k, qd, dqd, compute_ns, True)
        compute_ns = time.perf_counter_ns() - c0
        self._compute[self._computed % COMPUTE_WINDOW] = compute_ns
        self._computed += 1
        limit = self.fault_torque
        # One pass when the bound is finite (a NaN or an infinity fails it), else the two.
        if not (limit < math.inf and within(tau, limit)):
            if not all(map(math.isfinite, tau)):
                self._latch('nonfinite_torque', f'{self.law_name} gave a non-finite torque '
                            f'({", ".join(map(str, tau))}) at t = {t} s')
                return self._safe(k, qd, dqd, compute_ns, True)
            if max(map(abs, tau)) > limit:  # tau finite here
                self._latch('torque_out_of_bounds', f'{self.law_name} gave |tau| > '
                            f'fault_torque {limit:g} N m '
                            f'({", ".join(f"{v:.6g}" for v in tau)}) at t = {t} s')
                return self._safe(k, qd, dqd, compute_ns, True)
        self.last_command = tau
        self.loop.sent(k, tau)
        self._last = (k, t, q, dq, qd, dqd, compute_ns)
        self._put(k, (*qd, *dqd, *law.s, *tau, compute_ns, np.nan))
        return Answer(COMMAND, k, tau, computed=True)

    def _put(self, k, row):
        if k < self.record.capacity:  # a real driver's run may be longer than the record
            self.record.put(k, row)

    def _latch(self, counter, text):
        self.counters[counter] += 1
        self.counters['faults'] += 1
        self.fault = f'{counter}: {text}'

    def _safe(self, k, qd, dqd, compute_ns, computed):
        self.last_command = self.safe_torque
        nan = (np.nan,) * self.n
        self._put(k, (*qd, *dqd, *nan, *self.safe_torque, compute_ns, np.nan))
        return Answer(SAFE, k, self.safe_torque, self.fault, computed)

    @property
    def reference(self):
        """Return (q_d, dq_d) of the last answered tick (rad, rad/s)."""
        return self._reference

    @property
    def reference_acceleration(self):
        """Return ddq_d of the last answered tick (rad/s^2)."""
        return self._reference_acc

    @property
    def measured(self):
        """Return (q, dq) of the last answered tick (rad, rad/s)."""
        return self._measured

    def fill_state(self, d):
        """Write the ``layout`` vector (:func:`state_layout`) of the last COMMAND into ``d``."""
        k, t, q, dq, qd, dqd, compute_ns = self._last
        law, n = self._active, self.n
        s = law.s
        a = getattr(law, 'compensation', None)
        d[0], d[1] = k, t
        for j in range(n):
            d[2 + j] = s[j]
            d[2 + n + j] = q[j] - qd[j]
            d[2 + 2 * n + j] = dq[j] - dqd[j]
            d[2 + 3 * n + j] = 0.0 if a is None else a[j]
        d[2 + 4 * n] = self.version() if self.law_name == 'ddpg_nnftsmc' else -1.0
        d[3 + 4 * n] = compute_ns * 1e-3

    # ------------------------------------------------------------------ episodes, faults
    def start_episode(self):
        """Tick 0: reset the law (as the headless loop does), the timeline and the record."""
        self.law.reset()
        self.timeline.reset()
        self.loop.reset()
        self._fallen_back = False
        self._active = self.law
        self.last_command = None
        self.counters['episodes'] += 1
        self.record.clear()

    def reset(self):
        """Clear a latched fault and start a new episode (the node's ``~/reset``)."""
        self.fault = None
        self.start_episode()
        if self.stamps is not None:  # a real driver: the next state is tick 0, held there
            self.stamps.reset()
        else:
            self._reset_reference(None)

    def compute_percentiles(self):
        """Return (p50, p99) of the last COMPUTE_WINDOW law.compute times, us (NaN: none)."""
        n = min(self._computed, COMPUTE_WINDOW)
        if n == 0:
            return math.nan, math.nan
        p50, p99 = np.percentile(self._compute[:n], (50, 99)) * 1e-3
        return float(p50), float(p99)

    def loop_summary(self):
        """Return the loop delay: p50 / p99 / max (periods, 'none' before any), counts, flag."""
        d50, d99, dmax = self.loop.percentiles()
        out = {f'loop_delay_{name}': value if value == value else 'none'
               for name, value in (('p50', d50), ('p99', d99), ('max', dmax))}
        out.update({f'loop_delay_{key}': n for key, n in self.loop.counts.items()})
        out['degraded'] = self.loop.degraded  # the delay is too long (any law)
        out['handed_over'] = self._fallen_back  # NNFTSMC computes for a time-delay law
        return out

    def status(self, previous=None):
        """
        Return (level, message, values) for /diagnostics.

        level 2 (ERROR) while a fault is latched, 1 (WARN) while NNFTSMC stands in for a
        time-delay law (the loop delay) or if states were rejected or callbacks failed since the
        ``previous`` counters (a dict copy), else 0 (OK).  ``values`` also hold the loop
        delay (p50 / p99 / max periods, counts).
        ``values`` holds every counter, the fault, the law, the compensator version and the
        compute time p50 / p99 (us; 'none' before the first tick).
        """
        c = self.counters
        rejected = sum(v for key, v in c.items() if key.startswith('rejected_'))
        before = previous or {}
        new = rejected - sum(v for key, v in before.items() if key.startswith('rejected_'))
        errors = c['callback_errors'] - before.get('callback_errors', 0)
        p50, p99 = self.compute_percentiles()
        values = dict(c, states_rejected=rejected, fault=self.fault or 'none',
                      law=self.law_name, compensator_version=self.version(),
                      compute_us_p50=p50 if p50 == p50 else 'none',
                      compute_us_p99=p99 if p99 == p99 else 'none', **self.loop_summary())
        if self.follower is not None:
            values.update(self.follower.counters, trajectory=self.follower.status())
        if self.stamps is not None:
            values.update(self.stamps.summary())
        if self.fault is not None:
            return 2, f'fault latched, answering zero torque until ~/reset: {self.fault}', values
        if self._fallen_back:
            return 1, (f'loop delay median >= {self.loop.limit:g} periods: NNFTSMC stands '
                       f'in for {self.law_name}'), values
        if new or errors:
            return 1, f'{new} states rejected, {errors} callback errors since the last report', \
                values
        return 0, f'{self.law_name} running', values
