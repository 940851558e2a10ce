"""
arm_sim's loop without ROS: the plant, the lockstep and real-time state machines, limits, faults.

The node (``nodes/arm_sim.py``) turns messages into calls of :class:`ArmSimCore` and publishes
what it returns; every time is passed in (steady seconds, ``time.monotonic``), so the whole
loop runs in plain pytest.

Tick k (t_k = k dt) as in the headless loop (:mod:`nnftsmc_ros.control.simulate`): state k
goes out, the command answering it is held over [t_k, t_k+1) (zero-order hold), clamped to
the torque limit (N m per joint) and integrated with RK4 (eq. 1); so lockstep reproduces the
headless run bit for bit.

- **Lockstep** (:class:`Lockstep`): state k is published and the core waits for the command
  answering it.  A state left unanswered for ``command_timeout`` s (before the first command:
  0.1 s, discovery may still be going on; not with a start gate) is published again; the
  controller then answers it twice, and the second, identical answer is dropped once per
  republish (``duplicates_dropped``) instead of being taken for the next state.
- **Real time** (:class:`RealtimeSchedule`, :class:`Watchdog`): a step every dt of steady
  time with the latest valid command held; a late wake-up steps the missed periods at once
  (``late_ticks``), more than ``max_catch_up`` are given up (``dropped_periods``: sim time
  then lags wall time by those).  No valid command for ``watchdog_timeout`` s: the safe torque
  ``watchdog_torque`` is applied until commands come back (said on ``~/watchdog``, latched).
- **Commands**: the wrong length or a non-finite value is rejected and counted
  (``rejected_length``, ``rejected_nonfinite``); beyond the torque limit it is clamped and
  counted (``clamped``).  A torque beyond :data:`~.limits.MAX_TORQUE` (no limit set) is a
  fault, never integrated.
- **Faults** (:class:`~.limits.FaultLatch`): a step that would leave a non-finite state or one
  beyond the bounds of :mod:`.limits` (|q| > 1e5 rad, |dq| > 1e3 rad/s) is undone; the arm is
  then held where it was (brakes: velocity 0), the safe torque is reported as the effort, and
  no non-finite value is ever published.  The fault stays latched (ticks go on) until
  :meth:`ArmSimCore.begin_episode` (the node's ``~/reset``).
"""

import json
import math
import operator
import os
import time

import numpy as np

from .dynamics import Plant, rk4_step
from .limits import (FaultLatch, MAX_TORQUE, parse_torque_limit, state_fault,
                     torque_fault)
from .robot_plant import plant_and_model
from .sim_params import ParameterError

#: Actions returned to the node.
PUBLISH = 'publish'  # publish the state of tick k
FINISHED = 'finished'  # the run reached its duration: publish the final state, end the run

#: The counter a warning kind of :meth:`ArmSimCore._warn` counts (named in its log line).
WARNING_COUNTERS = {'callback': 'callback_errors', 'length': 'rejected_length',
                    'nonfinite': 'rejected_nonfinite', 'timeout': 'republished'}
COUNTERS = ('states', 'commands', 'rejected_length', 'rejected_nonfinite', 'clamped',
            'ignored_not_running', 'republished', 'duplicates_dropped', 'watchdog_trips',
            'watchdog_ticks', 'late_ticks', 'dropped_periods', 'faults', 'fault_ticks',
            'callback_errors')


class Lockstep:
    """
    The lockstep handshake: which state is awaited, republish timing, duplicate answers.

    ``awaiting``: the state of the current tick was published and no command answered it yet.
    """

    #: s; the republish period before the first command (DDS discovery may be going on).
    FIRST_RETRY = 0.1

    def __init__(self):
        """Start with nothing published."""
        self.reset()

    def reset(self):
        """Forget everything (a new episode)."""
        self.awaiting = False
        self.last_publish = None
        self.last_tau = None
        # The last command taken, and the duplicates of it that may still come: one per
        # republish of tick dup_tick.
        self.dup_tick, self.dup_budget = -1, 0

    def published(self, now, awaiting=True):
        """Note that the state went out at ``now``."""
        self.last_publish = now
        self.awaiting = awaiting

    def take(self, tau, k):
        """
        Return 'take' (the answer to state k), 'late' (no state awaited) or 'duplicate'.

        A duplicate is the controller's second answer to state k - 1 published twice: the
        same torque as the last one taken, while republishes of k - 1 are unaccounted for.
        """
        if not self.awaiting:
            return 'late'
        if self.dup_budget > 0 and self.dup_tick == k - 1 and tau == self.last_tau:
            self.dup_budget -= 1
            return 'duplicate'
        self.awaiting = False
        self.last_tau = tau
        return 'take'

    def due(self, now, k, command_timeout, gated):
        """Return whether state k must be published again at ``now`` (and count it as due)."""
        if not self.awaiting or self.last_publish is None:
            return False
        timeout = (command_timeout if (self.last_tau is not None or gated)
                   else min(self.FIRST_RETRY, command_timeout))
        if now - self.last_publish <= timeout:
            return False
        if self.dup_tick != k:
            self.dup_tick, self.dup_budget = k, 0
        self.dup_budget += 1
        return True


class RealtimeSchedule:
    """Steady-clock schedule of the real-time loop: tick k is due at start + k dt."""

    def __init__(self, dt, max_catch_up=10):
        """Period ``dt`` s; at most ``max_catch_up`` (>= 1) missed periods stepped at once."""
        self.dt = float(dt)
        self.max_catch_up = max(1, int(max_catch_up))
        self.start = None

    def begin(self, now):
        """Start the schedule at ``now`` (state 0 goes out then)."""
        self.start = now

    def deadline(self, k):
        """Return when step k (to state k + 1) is due, s."""
        return self.start + (k + 1) * self.dt

    def steps_due(self, now, k):
        """
        Return (steps to take now, periods given up) at tick k.

        At least one step (this call is the period's); more when the wake-up came late by
        whole periods, at most ``max_catch_up``; beyond that the missed periods are given up
        and the schedule moves on by them.
        """
        behind = int((now - self.start) / self.dt) - k
        dropped = 0
        if behind > self.max_catch_up:
            dropped = behind - self.max_catch_up
            self.start += dropped * self.dt
        return max(1, min(behind, self.max_catch_up)), dropped


class Watchdog:
    """
    The real-time command watchdog: no valid command for ``timeout`` s -> the safe torque.

    ``active`` while the safe torque is applied; ``trips`` counts the times it engaged.
    """

    def __init__(self, timeout, safe_torque):
        """``timeout`` in s (> 0), ``safe_torque`` (one per joint) in N m."""
        self.timeout = float(timeout)
        self.safe_torque = tuple(safe_torque)
        self.reset()

    def reset(self):
        """No command yet, not engaged (a new episode)."""
        self.command = None
        self.command_time = None
        self.active = False

    def command_in(self, tau, now):
        """Note a valid command at ``now``."""
        self.command, self.command_time = tau, now

    def torque(self, now):
        """Return (torque to apply, change): True (engaged), False (released) or None."""
        if self.command_time is None or now - self.command_time > self.timeout:
            change = None if self.active else True
            self.active = True
            return self.safe_torque, change
        change = False if self.active else None
        self.active = False
        return self.command, change


def run_periodic(deadline, tick, keep_going, spin=0.0, clock=time.monotonic, sleep=time.sleep):
    """
    Run ``tick()`` at each ``deadline()`` (s, ``clock``) while ``keep_going()`` (a loop thread).

    Sleeps to ``spin`` s before the deadline, then busy-waits the rest (a sleep wakes up late
    by 50-100 us or more).  ``deadline()`` returns None to stop.
    """
    while keep_going():
        target = deadline()
        if target is None:
            return
        delay = target - clock() - spin
        if delay > 0.0:
            sleep(delay)
        while spin > 0.0 and clock() < target:
            pass
        if not keep_going():
            return
        tick()


class SimRecord:
    """
    The npz record of one run: row k = (t_k, q_1 .. q_n, dq_1 .. dq_n, tau_1 .. tau_n) of tick k.

    Also per tick: real-time (on_time, latency_s, watchdog); steady times of state k
    published and step k begun; the arrival of every valid command (the benchmark's latency
    pairing).
    """

    def __init__(self, steps, dt, joints=2):
        """Allocate for ``steps`` ticks of ``dt`` s of an arm of ``joints`` joints."""
        n = int(steps) + 1
        self.dt = dt
        self.rows = np.full((n, 1 + 3 * joints), np.nan)
        self.realtime = np.full((n, 3), np.nan)
        self.times = np.full((n + 1, 2), np.nan)
        self.arrivals = np.full(2 * n + 16, np.nan)
        self.n_arrivals = 0
        self._published = -1  # the last tick noted (ticks only grow within a record)

    def published(self, k, now):
        """Note the first publication of state k."""
        if self._published < k < len(self.times):
            self.times[k, 0] = now
            self._published = k

    def arrival(self, now):
        """Note the arrival of a valid command."""
        if self.n_arrivals < len(self.arrivals):
            self.arrivals[self.n_arrivals] = now
            self.n_arrivals += 1

    def step(self, k, now, x, applied):
        """Note step k: begun at ``now`` from state x with the applied torque."""
        if k < len(self.times):
            self.times[k, 1] = now
        if k < len(self.rows):
            self.rows[k] = (k * self.dt, *x, *applied)  # 1 + 2 n + n values

    def realtime_row(self, k, on_time, latency, watchdog):
        """Note the real-time columns of tick k."""
        if k < len(self.realtime):
            self.realtime[k] = (1.0 if on_time else 0.0, latency if on_time else math.nan,
                                1.0 if watchdog else 0.0)

    def write(self, path, k, wall_s, mode, counters):
        """Write rows 0..k-1 to ``path`` (npz, written atomically: a temporary file renamed)."""
        n = min(k, len(self.rows))
        tmp = path + '.tmp.npz'
        np.savez(tmp, rows=self.rows[:n], realtime=self.realtime[:n], times=self.times[:n + 1],
                 arrivals=self.arrivals[:self.n_arrivals], dt=self.dt,
                 wall_s=wall_s, mode=mode, counters=json.dumps(counters))
        os.replace(tmp, path)


class ArmSimCore:
    """
    The simulated arm of a scenario, stepped by commands (lockstep) or by time (real time).

    Methods return :data:`PUBLISH`, :data:`FINISHED` or None; ``events`` collects what the
    node must say, ``(level, text, flag)``: level 'info', 'warning' or 'error'; flag None,
    ``('watchdog', engaged)`` (publish it on ``~/watchdog``) or ``('fault', reason)``.
    Warnings of one kind come at most once per ``warn_period`` s.

    Parameters
    ----------
    scenario : Scenario
        Plant (the paper arm or a URDF arm, ``robot:``), dt, duration, initial state and the
        default torque limit.
    mode : str
        ``lockstep`` or ``realtime``.
    torque_limit : float, tuple or None
        Limit, N m, one number (every joint) or one per joint, overriding the scenario's;
        None: the scenario's.
    command_timeout, watchdog_timeout : float
        s (see the module docstring).
    watchdog_torque : tuple
        The safe torque, N m, one per joint (clamped to the limit); empty or all zero: zero
        on every joint.
    max_catch_up : int
        Most missed real-time periods stepped at once.
    warn_period : float
        s between two warnings of a kind.
    plant : optional
        The plant of :func:`.robot_plant.plant_and_model` if the caller built it already.

    ``n`` and ``joint_names`` are the plant's (the order of states and commands).

    """

    def __init__(self, scenario, mode='lockstep', torque_limit=None, command_timeout=1.0,
                 watchdog_timeout=0.05, watchdog_torque=(0.0, 0.0), max_catch_up=10,
                 warn_period=1.0, plant=None):
        """Build the plant of ``scenario`` and start an episode (not running yet)."""
        self.scenario = scenario
        self.mode = mode
        self.dt = scenario.dt
        self.steps = scenario.steps
        if plant is None:  # the paper arm: no nominal model needed (it refuses no limit)
            plant = (Plant(scenario.params, scenario.dt, scenario.torque_limit)
                     if scenario.robot is None else plant_and_model(scenario)[0])
        self.plant = plant
        self.n = self.plant.n
        self.joint_names = tuple(self.plant.joint_names)
        # The paper arm keeps its scalar RK4 path (bit for bit the headless run, and fast).
        self._paper = isinstance(self.plant, Plant)
        self.command_timeout = float(command_timeout)
        self.lockstep = Lockstep()
        self.schedule = RealtimeSchedule(self.dt, max_catch_up)
        self.watchdog = Watchdog(watchdog_timeout, (0.0,) * self.n)
        self.set_torque_limit(torque_limit)
        self.set_safe_torque(watchdog_torque)
        self.fault = FaultLatch()
        self.counters = dict.fromkeys(COUNTERS, 0)
        self.events = []
        self.warn_period = float(warn_period)
        self._last_warn = {}
        self.gated = False  # the run started through a start gate: no early republish
        self.begin_episode()

    # ------------------------------------------------------------------ settings
    def check_parameter(self, name, value):
        """
        Return a validated parameter value checked against the joint count, else raise.

        ``torque_limit``: a number or n numbers; ``watchdog_torque``: n numbers (empty or all
        zero: zero on every joint).  Raises :class:`~.sim_params.ParameterError`.
        """
        if name == 'torque_limit' and value is not None:
            try:
                return parse_torque_limit(value, name, self.n)
            except ValueError as exc:
                raise ParameterError(f'{exc} (one per joint: {", ".join(self.joint_names)})'
                                     ) from None
        if name == 'watchdog_torque':
            tau = tuple(float(v) for v in value)
            if not any(tau):
                return (0.0,) * self.n
            if len(tau) != self.n:
                raise ParameterError(f'watchdog_torque: expected {self.n} numbers (one per '
                                     f'joint: {", ".join(self.joint_names)}), got {list(tau)}')
            return tau
        return value

    def set_torque_limit(self, limit):
        """Set the torque limit (N m, a number or one per joint); None: the scenario's."""
        limit = self.check_parameter('torque_limit', limit)
        self.plant.torque_limit = limit if limit is not None else self.scenario.torque_limit
        # The limit as Python floats, once: the per-command checks and the clamp of a URDF
        # arm then cost no numpy call per tick (None: no limit).
        upper = self.plant.torque_limit
        self._upper = None if upper is None else tuple(float(v) for v in upper)
        self._lower = None if upper is None else tuple(-v for v in self._upper)
        # Every limit within MAX_TORQUE: a clamped, finite command cannot be a torque fault.
        self._limit_bounds = upper is not None and all(v <= MAX_TORQUE for v in self._upper)
        if hasattr(self, '_safe_request'):
            self.set_safe_torque(self._safe_request)

    def set_safe_torque(self, tau):
        """Set the safe torque (N m, one per joint), clamped to the torque limit."""
        self._safe_request = self.check_parameter('watchdog_torque', tau)
        self.watchdog.safe_torque = self._clamp(self._safe_request)

    def _clamp(self, tau):
        """
        Return tau (n values, N m) clamped to the torque limit, as a tuple of floats.

        A URDF arm: per joint min(max(tau, -limit), limit), the values of
        ``RobotPlant.clamp_joints`` (np.minimum / np.maximum: exact), without numpy.
        """
        if self._paper:
            return self.plant.clamp(tau[0], tau[1])
        if self._upper is None:
            return tuple(map(float, tau))
        return tuple(map(min, map(max, tau, self._lower), self._upper))

    def apply_parameter(self, name, value):
        """Apply a validated run-time parameter change (:mod:`.sim_params`); others: ignored."""
        if name == 'torque_limit':
            self.set_torque_limit(value)
        elif name == 'command_timeout':
            self.command_timeout = value
        elif name == 'watchdog_timeout':
            self.watchdog.timeout = value
        elif name == 'watchdog_torque':
            self.set_safe_torque(value)
        elif name == 'max_catch_up':
            self.schedule.max_catch_up = value
        elif name == 'warn_period':
            self.warn_period = value

    @property
    def torque_limit(self):
        """Return the torque limit in use, N m: a list of n floats, or None (no limit)."""
        limit = self.plant.torque_limit
        return None if limit is None else [float(v) for v in limit]

    @property
    def safe_torque(self):
        """Return the safe torque actually applied, N m."""
        return self.watchdog.safe_torque

    # ------------------------------------------------------------------ episode
    def begin_episode(self):
        """Reset the plant, tick, record, watchdog and fault latch: tick 0, not running."""
        self.plant.reset(self.scenario.position, self.scenario.velocity)
        self.k = 0
        self.done = False
        self.running = False
        self.applied = (0.0,) * self.n
        self.lockstep.reset()
        self.watchdog.reset()
        self.fault.clear()
        self._clamp_said = False
        self.record = SimRecord(self.steps, self.dt, self.n)
        self.wall_start = None
        self.wall_s = 0.0
        self._x_of = (None, None)  # (tick, the plant's state then), see _x
        self._fresh = False  # real time: a command came since the last state went out
        self._first_command_latency = None

    def start(self, now, gated=False):
        """Start the run at ``now``; return :data:`PUBLISH` (state 0 goes out)."""
        self.running = True
        self.gated = gated
        self.wall_start = now
        if self.mode == 'realtime':
            self.schedule.begin(now)
        return PUBLISH

    def _x(self):
        """
        Return the plant's state of tick k (2 n floats), as ``plant.x``.

        The state :meth:`_advance` read after its step, while the tick is still k (the plant
        changes only through this core: a reset or a fault reads it again).
        """
        tick, x = self._x_of
        return x if tick == self.k and x is not None else self.plant.x

    def state(self):
        """Return (position, velocity, effort) of tick k: rad, rad/s, N m (always finite)."""
        x, n = self._x(), self.n
        return x[:n], x[n:], self.applied

    def published(self, now):
        """Note that the node published the state of tick k at ``now``."""
        self.counters['states'] += 1
        self.record.published(self.k, now)
        self.lockstep.published(now, awaiting=not self.done)
        self._fresh = False

    # ------------------------------------------------------------------ commands
    def _warn(self, kind, text, now):
        if now - self._last_warn.get(kind, -math.inf) >= self.warn_period:
            self._last_warn[kind] = now
            counter = WARNING_COUNTERS.get(kind)
            count = f' ({counter}={self.counters[counter]})' if counter else ''
            self.events.append(('warning', f'{text}{count}', None))

    def callback_error(self, where, exc, now):
        """Count an exception that a node callback caught (the node goes on); warn."""
        self.counters['callback_errors'] += 1
        self._warn('callback', f'{where} failed: {type(exc).__name__}: {exc}', now)

    def take_events(self):
        """Return the events noted since the last call, and forget them."""
        events, self.events = self.events, []
        return events

    def validate(self, data, now=0.0):
        """Return the command's data as n torques (N m, a tuple), or None (rejected, counted)."""
        checked = self._checked(data, now)
        return None if checked is None else checked[0]

    def _checked(self, data, now):
        """
        Return (tau, applied) of a valid command (:meth:`validate`), else None.

        ``applied``: tau clamped to the torque limit (:meth:`_clamp`), computed once here for
        a URDF arm (a command beyond the limit is the one the clamp changes), else None.
        """
        try:
            n = len(data)
        except TypeError:
            n = -1
        if n != self.n:
            self.counters['rejected_length'] += 1
            self._warn('length', f'rejected a command of length {n} (expected {self.n}: '
                       f'{", ".join(self.joint_names)})', now)
            return None
        try:
            finite = all(map(math.isfinite, data))
        except TypeError:
            finite = False
        if not finite:
            self.counters['rejected_nonfinite'] += 1
            self._warn('nonfinite', f'rejected a non-finite command ({", ".join(map(str, data))})',
                       now)
            return None
        tau = tuple(map(float, data))
        limit, applied = self._upper, None
        if limit is not None and not self._paper:
            applied = self._clamp(tau)
            beyond = applied != tau  # finite values: the clamp changed one
        else:
            beyond = limit is not None and any(map(operator.gt, map(abs, tau), limit))
        if beyond:
            self.counters['clamped'] += 1
            if not self._clamp_said:
                # Expected once per episode: a stiff law's start-up transient reaches the
                # limit (ddpg_nnftsmc on the default scenario: its first ~30 ticks).
                self._clamp_said = True
                self.events.append(('info', f'command ({", ".join(f"{t:.1f}" for t in tau)}) '
                                    f'N m beyond the torque limit: clamped to '
                                    f'+/-{self.torque_limit} N m (the '
                                    "scenario's plant.torque_limit or torque_limit); each "
                                    "clamp is counted ('clamped'), said once per episode",
                                    None))
        return tau, applied

    def command(self, data, now):
        """Take a command's data at ``now``; return :data:`PUBLISH`, :data:`FINISHED` or None."""
        if self.done or not self.running:
            self.counters['ignored_not_running'] += 1
            return None
        checked = self._checked(data, now)
        if checked is None:
            return None
        tau, applied = checked
        self.counters['commands'] += 1
        self.record.arrival(now)
        if self.mode == 'realtime':
            self.watchdog.command_in(tau, now)
            if not self._fresh and self.lockstep.last_publish is not None:
                self._fresh = True
                self._first_command_latency = now - self.lockstep.last_publish
            return None
        verdict = self.lockstep.take(tau, self.k)
        if verdict == 'duplicate':
            self.counters['duplicates_dropped'] += 1
        if verdict != 'take':
            return None
        self._advance(tau, now, applied)
        return FINISHED if self.done else PUBLISH

    def poll(self, now):
        """Lockstep housekeeping: return :data:`PUBLISH` if the state is to go out again."""
        if self.mode != 'lockstep' or not self.running or self.done:
            return None
        if not self.lockstep.due(now, self.k, self.command_timeout, self.gated):
            return None
        self.counters['republished'] += 1
        if self.lockstep.last_tau is not None:
            self._warn('timeout', f'no command for state {self.k} within '
                       f'{self.command_timeout} s: publishing it again', now)
        return PUBLISH

    # ------------------------------------------------------------------ real time
    def realtime_tick(self, now):
        """
        Real time: step dt per period due with the latest valid command (or the safe torque).

        Returns :data:`PUBLISH` (the last state goes out), :data:`FINISHED` or None (done).
        """
        if self.done:
            return None
        n, dropped = self.schedule.steps_due(now, self.k)
        self.counters['dropped_periods'] += dropped
        for i in range(n):
            if self.done:
                break
            on_time = self._fresh and i == 0
            self._fresh = False
            self._realtime_step(now, on_time)
        return FINISHED if self.done else PUBLISH

    def _realtime_step(self, now, on_time):
        tau, change = self.watchdog.torque(now)
        if change is True:
            self.counters['watchdog_trips'] += 1
            self.events.append(('warning', f'watchdog: no valid command for '
                                f'{self.watchdog.timeout} s, applying the safe torque '
                                f'{self.safe_torque} N m', ('watchdog', True)))
        elif change is False:
            self.events.append(('info', 'watchdog: commands are back', ('watchdog', False)))
        if self.watchdog.active:
            self.counters['watchdog_ticks'] += 1
        if not on_time:
            self.counters['late_ticks'] += 1
        self.record.realtime_row(self.k, on_time, self._first_command_latency,
                                 self.watchdog.active)
        self._advance(tau, now)

    # ------------------------------------------------------------------ integration
    def _advance(self, tau, now, applied=None):
        """
        Hold tau over [t_k, t_k+1), integrate (or hold on a fault), record row k.

        ``applied``: tau already clamped (:meth:`_checked`), else None (clamped here).
        """
        k = self.k
        x = after = self._x()
        if self.fault.active:
            applied = self.safe_torque
            self.counters['fault_ticks'] += 1
        else:
            if applied is None:
                applied = self._clamp(tau)
            # A torque limit within MAX_TORQUE holds every command (validated finite, or the
            # safe torque) to it: the check can only fail without one.
            reason = None if self._limit_bounds else torque_fault(applied)
            if reason is None:
                try:
                    if self._paper:
                        self.plant.x = rk4_step(self.plant.model, x, applied[0], applied[1],
                                                self.plant.dt)
                    else:
                        self.plant.step_joints(applied)
                    after = self.plant.x
                    reason = state_fault(after)
                except (ValueError, OverflowError, ZeroDivisionError) as exc:
                    reason = f'integration failed: {exc}'
            if reason is not None:
                applied = self._trip(reason, x)
                after = None  # held where it was: read again
        self.applied = applied
        self.record.step(k, now, x, applied)
        self._x_of = (k + 1, after)
        self.k = k + 1
        if self.k >= self.steps:
            self.done = True
            self.running = False
            self.wall_s = now - self.wall_start if self.wall_start is not None else 0.0

    def _trip(self, reason, x):
        """Latch a fault at tick k: hold the arm at x (velocity 0); return the safe torque."""
        q = tuple(x[:self.n])
        self.plant.x = q + (0.0,) * self.n
        if self.fault.trip(reason, self.k):
            self.counters['faults'] += 1
            self.events.append(('error', f'fault at tick {self.k}: {reason}; holding the arm '
                                f'at q = ({", ".join(f"{v:.6g}" for v in q)}) rad with the '
                                f'safe torque '
                                f'{self.safe_torque} N m until ~/reset', ('fault', reason)))
        return self.safe_torque

    # ------------------------------------------------------------------ reporting
    def write_record(self, path):
        """Write the run's record (npz) to ``path``."""
        self.record.write(path, self.k, self.wall_s, self.mode, self.counters)

    def status(self):
        """
        Return (level, message, values) of the arm_sim status for /diagnostics.

        level: 'ERROR' while a fault is latched; 'WARN' while the watchdog holds the safe
        torque, or when commands were rejected or clamped since the previous call; else 'OK'.
        values: a dict of counters and state (the node formats them as key-value strings).
        """
        c = self.counters
        rejected = c['rejected_length'] + c['rejected_nonfinite']
        seen, self._status_seen = getattr(self, '_status_seen', (0, 0)), (rejected, c['clamped'])
        new_rejected, new_clamped = rejected - seen[0], c['clamped'] - seen[1]
        if self.fault.active:
            level, message = 'ERROR', f'fault: {self.fault.reason}'
        elif self.watchdog.active and self.running:
            level, message = 'WARN', 'watchdog: applying the safe torque'
        elif new_rejected > 0 or new_clamped > 0:
            level, message = 'WARN', (f'{new_rejected} commands rejected, {new_clamped} '
                                      'clamped since the last status')
        else:
            level, message = 'OK', 'done' if self.done else (
                'running' if self.running else 'waiting to start')
        limit = self.torque_limit
        values = {
            'mode': self.mode,
            'state': 'done' if self.done else ('running' if self.running else 'waiting'),
            'tick': self.k,
            'ticks': self.steps,
            'states published': c['states'],
            'commands received': c['commands'],
            'commands rejected': rejected,
            'commands rejected (length)': c['rejected_length'],
            'commands rejected (non-finite)': c['rejected_nonfinite'],
            'commands clamped': c['clamped'],
            'torque limit (N m)': 'none' if limit is None else limit,
            'watchdog trips': c['watchdog_trips'],
            'watchdog active': self.watchdog.active,
            'fault': self.fault.active,
            'fault reason': self.fault.reason or '',
            'faults': c['faults'],
            'republished': c['republished'],
            'duplicates dropped': c['duplicates_dropped'],
            'late ticks': c['late_ticks'],
            'dropped periods': c['dropped_periods'],
            'callback errors': c['callback_errors'],
        }
        return level, message, values
