"""In-process tests of the arm_sim node (private rclpy Context, no other process)."""

import math

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.simulate import build_plant
from nnftsmc_ros.nodes.arm_sim import ArmSim
from nnftsmc_ros.ros.messages import stamp_to_tick
import pytest
from rclpy.parameter import Parameter
from ros_graph_test_utils import Probe, write_scenario
from std_srvs.srv import Trigger

pytestmark = pytest.mark.ros


def make_sim(ros, **params):
    """Create an arm_sim with parameter overrides."""
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return ros.add(ArmSim(context=ros.context, parameter_overrides=overrides))


def test_parameters_from_overrides(ros, tmp_path):
    """Overrides reach the node; the scenario sets dt, steps and the initial state."""
    path = write_scenario(tmp_path / 's.yaml', 0.25,
                          initial_state={'position': [0.1, -0.2], 'velocity': [0.0, 0.3]})
    sim = make_sim(ros, scenario_file=path, mode='realtime', torque_limit=40.0,
                   watchdog_torque=[1.0, -2.0], watchdog_timeout=0.2)
    assert sim.mode == 'realtime'
    assert sim.steps == 250 and sim.dt == 0.001
    assert sim.plant.x == (0.1, -0.2, 0.0, 0.3)
    assert sim.plant.torque_limit == (40.0, 40.0)
    assert sim.watchdog_torque == (1.0, -2.0)
    assert sim.watchdog_timeout == 0.2


def test_bad_parameters_refused(ros):
    """An unknown mode or a non-finite safe torque stops the node at construction."""
    with pytest.raises(ValueError, match='mode'):
        ArmSim(context=ros.context, parameter_overrides=[Parameter('mode', value='fast')])
    with pytest.raises(ValueError, match='watchdog_torque'):
        ArmSim(context=ros.context,
               parameter_overrides=[Parameter('watchdog_torque', value=[0.0, math.nan])])


def test_lockstep_bad_commands(ros, tmp_path):
    """Reject NaN / Inf / wrong length (state kept); clamp beyond the limit."""
    path = write_scenario(tmp_path / 's.yaml', 0.5)
    sim = make_sim(ros, scenario_file=path, torque_limit=50.0, command_timeout=0.2,
                   warn_period=10.0)
    probe = ros.add(Probe(ros.context))
    assert ros.spin_until(lambda: len(probe.states) == 1)
    x0 = sim.plant.x
    for bad, counter in (([math.nan, 0.0], 'rejected_nonfinite'),
                         ([0.0, math.inf], 'rejected_nonfinite'),
                         ([1.0, 2.0, 3.0], 'rejected_length'), ([], 'rejected_length')):
        before = sim.counters[counter]
        probe.command(bad)
        assert ros.spin_until(lambda: sim.counters[counter] == before + 1)
        assert sim.k == 0 and sim.plant.x == x0
    assert sim.counters['commands'] == 0
    # The unanswered state is published again after command_timeout: the sim keeps talking.
    assert ros.spin_until(lambda: sim.counters['republished'] >= 1, 2.0)
    assert all(stamp_to_tick(m.header.stamp, sim.dt_ns) == 0 for m in probe.states)
    probe.command([100.0, -75.0])

    def tick1():
        return [m for m in probe.states if stamp_to_tick(m.header.stamp, sim.dt_ns) == 1]
    assert ros.spin_until(tick1)
    assert sim.k == 1 and sim.counters['clamped'] == 1
    msg = tick1()[0]
    assert list(msg.effort) == [50.0, -50.0]
    # The same step done by the core plant, torque clamped.
    plant = build_plant(load_scenario(path))
    plant.torque_limit = 50.0
    plant.step(100.0, -75.0)
    assert (msg.position[0], msg.position[1], msg.velocity[0], msg.velocity[1]) == plant.x
    assert list(msg.name) == ['joint1', 'joint2']


def test_lockstep_end_of_run_and_reset(ros, tmp_path):
    """The run ends at the duration (latched done); ~/reset starts over from tick 0."""
    path = write_scenario(tmp_path / 's.yaml', 0.05,
                          initial_state={'position': [0.3, 0.0], 'velocity': [0.0, 0.0]})
    sim = make_sim(ros, scenario_file=path, record_file=str(tmp_path / 'rec.npz'))
    probe = ros.add(Probe(ros.context, answer=lambda m: [1.0, 2.0]))
    assert ros.spin_until(lambda: sim.done, 5.0)
    assert sim.k == 50
    ros.spin_for(0.1)
    assert probe.done[-1] is True
    assert (tmp_path / 'rec.npz').exists()
    # A late subscriber still learns that the run is over (transient local).
    late = ros.add(Probe(ros.context))
    assert ros.spin_until(lambda: late.done == [True])
    # Commands after the end are ignored; the state stays where it ended.
    x_end = sim.plant.x
    probe.answer = None
    probe.command([5.0, 5.0])
    ros.spin_for(0.1)
    assert sim.plant.x == x_end and sim.k == 50

    client = probe.create_client(Trigger, '/arm_sim/reset')
    assert client.wait_for_service(timeout_sec=2.0)
    n = len(probe.states)
    future = client.call_async(Trigger.Request())
    assert ros.spin_until(future.done)
    assert future.result().success
    assert sim.k == 0 and not sim.done and sim.plant.x == (0.3, 0.0, 0.0, 0.0)
    assert ros.spin_until(lambda: len(probe.states) > n and probe.done[-1] is False)
    first = probe.states[n]
    assert stamp_to_tick(first.header.stamp, sim.dt_ns) == 0
    assert list(first.position) == [0.3, 0.0] and list(first.effort) == [0.0, 0.0]
    probe.answer = lambda m: [1.0, 2.0]
    probe.command([1.0, 2.0])
    assert ros.spin_until(lambda: sim.done, 5.0)


def _watchdog_agrees_with_arrivals(sim):
    """
    Check every real-time tick so far: watchdog flag == no valid command for the timeout.

    Tick k's watchdog column must be set exactly when the last valid command that arrived
    before its step (the record's arrival times, same steady clock as the step) is more than
    ``watchdog_timeout`` s old, or none came yet; the trip counter must equal the number of
    times the flag went on.  Returns (step times, flags, arrival times) of the ticks.
    """
    import numpy as np
    with sim._lock:
        k = sim.core.k
        record = sim.core.record
        arrivals = np.array(record.arrivals[:record.n_arrivals])
        flags = np.array(record.realtime[:k, 2]) == 1.0
        steps = np.array(record.times[:k, 1])
        trips = sim.counters['watchdog_trips']
    assert np.all(np.diff(arrivals) >= 0.0) and np.all(np.isfinite(steps))
    last = np.searchsorted(arrivals, steps, side='right') - 1  # last arrival <= step time
    age = np.where(last >= 0, steps - arrivals[np.maximum(last, 0)], np.inf)
    wrong = np.flatnonzero((age > sim.watchdog_timeout) != flags)
    assert wrong.size == 0, (wrong[:5], age[wrong[:5]], flags[wrong[:5]])
    assert trips == _went_on(flags), (trips, _went_on(flags))
    return steps, flags, arrivals


def _went_on(flags):
    """Return how often the watchdog flag went on (off before the first tick)."""
    return sum(1 for before, now in zip([False] + list(flags), flags) if now and not before)


@pytest.mark.parametrize('loop', ['thread', 'timer'])
def test_realtime_watchdog(ros, tmp_path, loop):
    """
    Real time: no command -> safe torque, said on ~/watchdog; commands -> back to them.

    Under load the probe's answers (spun by this test thread) can come later than the 20 ms
    timeout, and the watchdog then rightly trips between them.  So the trips of the
    commands phase are not taken to be zero; instead every tick is checked against the
    arrival times of the commands (:func:`_watchdog_agrees_with_arrivals`), and the two
    phases without a valid command (before the first, after the last) must trip it exactly
    once each and hold it.  The run is 60 s long so that a slow machine does not reach its
    end before the last phase (the test ends it long before).
    """
    path = write_scenario(tmp_path / 's.yaml', 60.0)
    sim = make_sim(ros, scenario_file=path, mode='realtime', wait_for_controller=False,
                   realtime_loop=loop,
                   watchdog_timeout=0.02, watchdog_torque=[1.5, -1.5])
    probe = ros.add(Probe(ros.context))
    assert ros.spin_until(lambda: len(probe.states) > 20)
    assert ros.spin_until(lambda: True in probe.watchdog)
    assert sim.counters['watchdog_trips'] == 1
    assert list(probe.states[-1].effort) == [1.5, -1.5]
    # The clock goes on while the watchdog holds the arm (late wake-ups step the missed
    # periods at once and publish the last state only).
    ticks = [stamp_to_tick(m.header.stamp, sim.dt_ns) for m in probe.states]
    assert all(b > a for a, b in zip(ticks, ticks[1:]))
    probe.answer = lambda m: [3.0, 4.0]
    probe.command([3.0, 4.0])
    assert ros.spin_until(lambda: probe.watchdog[-1] is False
                          and list(probe.states[-1].effort) == [3.0, 4.0], 20.0)
    assert sim.counters['commands'] > 0
    # A NaN command in real time is rejected; the last valid one stays applied.
    probe.answer = lambda m: [math.nan, 0.0]
    assert ros.spin_until(lambda: sim.counters['rejected_nonfinite'] > 3, 20.0)
    assert all(math.isfinite(v) for v in sim.plant.x)
    # ... until the watchdog sees no valid command for watchdog_timeout.
    assert ros.spin_until(lambda: probe.watchdog[-1] is True
                          and list(probe.states[-1].effort) == [1.5, -1.5], 20.0)
    ros.spin_for(0.1)
    assert sim.core.watchdog.active and probe.watchdog[-1] is True
    steps, flags, arrivals = _watchdog_agrees_with_arrivals(sim)
    assert len(steps) > 20 and len(arrivals) > 0 and sim.counters['watchdog_trips'] >= 2
    before_first = steps < arrivals[0]
    after_last = steps > arrivals[-1]
    assert before_first.any() and after_last.any()
    assert _went_on(flags[before_first]) == 1 and flags[before_first][-1]
    assert _went_on(flags[after_last]) == 1 and flags[after_last][-1]
    assert not flags.all()  # the commands released it


def test_lockstep_republish_and_duplicate_answer(ros, tmp_path):
    """A state published again may get two answers: the second one is not taken for the next."""
    path = write_scenario(tmp_path / 's.yaml', 0.5)
    sim = make_sim(ros, scenario_file=path, command_timeout=0.3)
    probe = ros.add(Probe(ros.context))
    # No answer yet: state 0 goes out again every 0.1 s (start-up retry).
    assert ros.spin_until(lambda: sim.counters['republished'] >= 2, 2.0)
    probe.command([1.0, 2.0])
    assert ros.spin_until(lambda: sim.k == 1)
    probe.command([1.0, 2.0])  # the controller's answer to the republished state 0
    assert ros.spin_until(lambda: sim.counters['duplicates_dropped'] == 1)
    assert sim.k == 1
    probe.command([3.0, 4.0])
    assert ros.spin_until(lambda: sim.k == 2)
    assert sim.applied == (3.0, 4.0)
    # After the first command, the republish waits command_timeout.
    n = sim.counters['republished']
    ros.spin_for(0.2)
    assert sim.counters['republished'] == n
    assert ros.spin_until(lambda: sim.counters['republished'] == n + 1, 1.0)


def test_use_sim_time_follows_its_own_clock(ros, tmp_path):
    """With use_sim_time, arm_sim's node clock is its /clock; the loop runs on steady time."""
    path = write_scenario(tmp_path / 's.yaml', 0.05)
    sim = make_sim(ros, scenario_file=path, use_sim_time=True)
    ros.add(Probe(ros.context, answer=lambda m: [0.0, 0.0]))
    assert ros.spin_until(lambda: sim.done, 5.0)
    assert ros.spin_until(lambda: sim.get_clock().now().nanoseconds == 50 * sim.dt_ns)


def _diagnostics(probe):
    """Subscribe ``probe`` to /diagnostics; return the list of arm_sim statuses received."""
    from diagnostic_msgs.msg import DiagnosticArray
    from nnftsmc_ros.names import DIAGNOSTICS_TOPIC
    from nnftsmc_ros.ros.diagnostics import status_dict
    from nnftsmc_ros.ros.qos import stream_qos
    got = []

    def on_array(msg):
        got.extend(status_dict(s) for s in msg.status if s.name == 'arm_sim')
    probe.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, on_array, stream_qos(10))
    return got


def _finite_states(probe):
    return all(math.isfinite(v) for m in probe.states
               for v in list(m.position) + list(m.velocity) + list(m.effort))


def test_huge_nan_and_wrong_size_commands_fault_and_reset(ros, tmp_path):
    """1e6 N m is clamped; divergence latches a fault (on /diagnostics), never NaN; reset."""
    path = write_scenario(tmp_path / 's.yaml', 1.0)
    sim = make_sim(ros, scenario_file=path, torque_limit=[1e5, 1e5], diagnostics_period=0.05,
                   watchdog_torque=[0.0, 0.0], warn_period=10.0)
    probe = ros.add(Probe(ros.context, answer=lambda m: [1e6, -1e6]))
    diag = _diagnostics(probe)
    assert ros.spin_until(lambda: sim.core.fault.active, 5.0)
    assert sim.counters['clamped'] >= 1 and sim.counters['faults'] == 1
    assert ros.spin_until(lambda: any(d[0] == 'ERROR' and d[2]['fault'] == 'true'
                                      for d in diag))
    error = [d for d in diag if d[0] == 'ERROR'][-1]
    assert error[1].startswith('fault') and int(error[2]['commands clamped']) >= 1
    for key in ('tick', 'commands received', 'commands rejected', 'watchdog trips', 'mode'):
        assert key in error[2]
    # The loop goes on with the arm held: states are finite, the effort is the safe torque.
    k = sim.k
    assert ros.spin_until(lambda: sim.k > k + 5)
    assert list(probe.states[-1].effort) == [0.0, 0.0]
    probe.answer = None
    for bad, counter in (([math.nan, 0.0], 'rejected_nonfinite'), ([math.inf, 1.0],
                         'rejected_nonfinite'), ([1.0], 'rejected_length'),
                         ([1.0, 2.0, 3.0], 'rejected_length'), ([], 'rejected_length')):
        before = sim.counters[counter]  # one at a time: the subscription keeps the last one
        probe.command(bad)
        assert ros.spin_until(lambda: sim.counters[counter] == before + 1)
    assert _finite_states(probe)
    client = probe.create_client(Trigger, '/arm_sim/reset')
    assert client.wait_for_service(timeout_sec=2.0)
    future = client.call_async(Trigger.Request())
    assert ros.spin_until(future.done) and future.result().success
    assert not sim.core.fault.active and sim.k == 0
    n = len(diag)
    assert ros.spin_until(lambda: any(d[2]['fault'] == 'false' for d in diag[n:]))
    probe.answer = lambda m: [1.0, 2.0]
    probe.command([1.0, 2.0])
    assert ros.spin_until(lambda: sim.k > 10 and not sim.core.fault.active)
    assert _finite_states(probe)


def test_default_limit_clamps_1e30(ros, tmp_path):
    """The scenario's default limit [400, 200] N m clamps 1e30 N m commands: no fault."""
    path = write_scenario(tmp_path / 's.yaml', 0.05)
    sim = make_sim(ros, scenario_file=path, warn_period=10.0)
    assert sim.plant.torque_limit == (400.0, 200.0)
    probe = ros.add(Probe(ros.context, answer=lambda m: [1e30, -1e30]))
    assert ros.spin_until(lambda: sim.done, 5.0)
    assert sim.counters['clamped'] == 50 and not sim.core.fault.active
    assert list(probe.states[-1].effort) == [400.0, -200.0] and _finite_states(probe)


def test_runtime_parameter_changes_checked(ros, tmp_path):
    """ros2 param set: a bad value is refused with the reason; a good one applies."""
    path = write_scenario(tmp_path / 's.yaml', 0.05)
    sim = make_sim(ros, scenario_file=path)
    for name, value, text in (('watchdog_timeout', math.nan, 'must be finite'),
                              ('watchdog_timeout', -1.0, 'must be > 0'),
                              ('command_timeout', -1.0, 'must be > 0'),
                              ('torque_limit', 'abc', 'expected a number'),
                              ('watchdog_torque', [0.0, math.inf], 'finite'),
                              ('mode', 'realtime', 'read-only')):
        [result] = sim.set_parameters([Parameter(name, value=value)])
        assert not result.successful and text in result.reason, (name, result.reason)
    assert sim.watchdog_timeout == 0.05 and sim.core.command_timeout == 1.0
    [result] = sim.set_parameters([Parameter('watchdog_timeout', value=0.2)])
    assert result.successful and sim.watchdog_timeout == 0.2
    [result] = sim.set_parameters([Parameter('torque_limit', value=[50.0, 20.0])])
    assert result.successful and sim.plant.torque_limit == (50.0, 20.0)


@pytest.mark.parametrize('name,value,text', [
    ('watchdog_timeout', math.nan, 'watchdog_timeout: must be finite'),
    ('watchdog_timeout', -1.0, 'watchdog_timeout: must be > 0'),
    ('command_timeout', -1.0, 'command_timeout: must be > 0'),
    ('torque_limit', 'abc', 'torque_limit: expected a number'),
    ('qos_depth', 1.5, 'qos_depth: expected an integer'),
])
def test_bad_parameters_refused_at_start(ros, name, value, text):
    """At construction the schema refuses the value with a one-line reason."""
    with pytest.raises(ValueError, match=text):
        ArmSim(context=ros.context, parameter_overrides=[Parameter(name, value=value)])


def test_fuzz_command_messages_over_dds(ros, tmp_path):
    """Hypothesis: random command contents over DDS; every published state stays finite."""
    from hypothesis import given, HealthCheck, settings, strategies as st
    path = write_scenario(tmp_path / 's.yaml', 10.0)
    sim = make_sim(ros, scenario_file=path, torque_limit=[1e5, 1e5], warn_period=100.0)
    probe = ros.add(Probe(ros.context))
    assert ros.spin_until(lambda: len(probe.states) >= 1)

    def handled():
        c = sim.counters
        return c['commands'] + c['rejected_length'] + c['rejected_nonfinite']

    values = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                       st.sampled_from([1e6, -1e30, 1e308, math.nan, math.inf, 0.0]))

    @settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
    @given(data=st.lists(values, max_size=5))
    def one_command(data):
        before = handled()
        probe.command(data)
        assert ros.spin_until(lambda: handled() == before + 1, 2.0)
        assert _finite_states(probe)

    one_command()
    assert handled() >= 40 and _finite_states(probe)
    # Hypothesis may draw no valid command at all (length 2, finite) in 40 examples, so one
    # is sent here: after the fuzz the loop must still step on a valid command. Before its
    # first command arm_sim republishes state 0 every 0.1 s (discovery may still go on), so
    # a new state alone is not a step: wait for a state of tick >= 1.
    states = len(probe.states)
    probe.command([1.0, -1.0])
    assert ros.spin_until(lambda: sim.counters['commands'] >= 1 and any(
        stamp_to_tick(m.header.stamp, sim.dt_ns) >= 1 for m in probe.states[states:]), 2.0)
    assert _finite_states(probe)


def test_callback_failure_counted_node_goes_on(ros, tmp_path):
    """An exception inside a callback is caught, counted and reported; the loop goes on."""
    path = write_scenario(tmp_path / 's.yaml', 0.05)
    sim = make_sim(ros, scenario_file=path)
    probe = ros.add(Probe(ros.context))
    assert ros.spin_until(lambda: len(probe.states) == 1)
    real = sim.core.command

    def broken(data, now):
        sim.core.command = real
        raise RuntimeError('injected')
    sim.core.command = broken
    probe.command([1.0, 2.0])
    assert ros.spin_until(lambda: sim.counters['callback_errors'] == 1)
    assert sim.core.status()[2]['callback errors'] == 1
    probe.answer = lambda m: [1.0, 2.0]
    probe.command([1.0, 2.0])
    assert ros.spin_until(lambda: sim.done, 5.0)
