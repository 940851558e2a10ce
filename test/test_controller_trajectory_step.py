"""The controller's tick with a trajectory input and against a real driver's stamps (no ROS)."""

from nnftsmc_ros.arm.joint_trajectory import (Hold, JointLimits, TrajectoryFollower,
                                              TrajectoryRefused)
from nnftsmc_ros.arm.scenario import load_scenario, scenario_from_dict, ScenarioError
from nnftsmc_ros.control.controllers import DEFAULT_GAINS, validate_gains
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.control.state_check import (check_joint_state, EPISODE, NEXT, Rejected,
                                             REPEAT, RESYNC, StampClock)
from nnftsmc_ros.control.step import (applied_torque, COMMAND, ControllerStep, REJECTED,
                                      REPEATED)
from nnftsmc_ros.package_files import find_shipped_file
import numpy as np
import pytest
import yaml

pytestmark = pytest.mark.unit

NAMES = ('joint1', 'joint2')
DRIVER = ('shoulder', 'elbow')
WALL = 1_766_000_000_123_456_789  # ns: a wall-clock stamp of 2025


def gains():
    return {law: validate_gains(law) for law in DEFAULT_GAINS}


def follower_for(step, names=NAMES, **kw):
    return TrajectoryFollower(names, step.scenario.reference,
                              JointLimits.uniform(len(names), 10.0, 10.0), **kw)


def driver_step(law='nnftsmc', **kw):
    step = ControllerStep(load_scenario(), law, gains())
    step.use_stamps(StampClock(0.0005, 0.002, 0.001), DRIVER)
    step.use_trajectories(follower_for(step, DRIVER, **kw))
    return step


def test_lockstep_without_a_trajectory_answers_as_before():
    scenario = load_scenario()
    plain = ControllerStep(scenario, 'nnftsmc', gains())
    traced = ControllerStep(scenario, 'nnftsmc', gains())
    traced.use_trajectories(follower_for(traced))
    rng = np.random.default_rng(1)
    for k in range(300):
        q, dq = tuple(rng.uniform(-1, 1, 2)), tuple(rng.uniform(-1, 1, 2))
        a = plain.step(NAMES, q, dq, k)
        b = traced.step(NAMES, q, dq, k)
        assert (a.kind, a.tau) == (b.kind, b.tau)


def test_lockstep_trajectory_replaces_the_scenario_reference_from_its_start():
    step = ControllerStep(load_scenario(), 'nnftsmc', gains())
    step.use_trajectories(follower_for(step))
    for k in range(500):
        step.step(NAMES, (0.0, 0.0), (0.0, 0.0), k)
    before = step.reference
    step.follower.submit(NAMES, [((0.2, -0.3), (0.0, 0.0), (), 1.0)], step.trajectory_time(0),
                         step.now)
    step.step(NAMES, (0.0, 0.0), (0.0, 0.0), 500)
    assert step.reference[0] == pytest.approx((np.sin(0.5),) * 2, abs=2e-3)  # continuous
    assert abs(step.reference[0][0] - before[0][0]) < 2e-3
    for k in range(501, 1600):
        step.step(NAMES, (0.0, 0.0), (0.0, 0.0), k)
    assert step.reference == ((0.2, -0.3), (0.0, 0.0))
    step.reset()  # a new episode: the scenario's reference again
    step.step(NAMES, (0.0, 0.0), (0.0, 0.0), 0)
    assert step.reference == ((0.0, 0.0), (1.0, 1.0))


def test_ticks_mode_can_hold_the_first_position_until_a_trajectory_comes():
    step = ControllerStep(load_scenario(), 'nnftsmc', gains())
    step.use_trajectories(follower_for(step), hold_first=True)
    for k in range(100):
        step.step(NAMES, (0.2, -0.1), (0.0, 0.0), k)
        assert step.reference == ((0.2, -0.1), (0.0, 0.0))
    step.reset()
    step.step(NAMES, (0.3, 0.0), (0.0, 0.0), 0)
    assert step.reference == ((0.3, 0.0), (0.0, 0.0))


def test_a_driver_with_its_own_names_and_wall_clock_stamps_is_held_then_follows():
    step = driver_step()
    rng = np.random.default_rng(7)
    stamp, q0 = WALL, (0.3, -0.2)
    first = step.step(DRIVER[::-1] + ('gripper',), (q0[1], q0[0], 0.0), (0.0, 0.0, 0.0), 0,
                      stamp)  # any order, extra joints of a joint_state_broadcaster
    assert first.kind == COMMAND and first.k == 0
    assert step.reference == (q0, (0.0, 0.0))  # no trajectory: hold the start position
    k = 0
    for i in range(1, 200):
        stamp += int(1e6 + rng.uniform(-2e5, 2e5))  # 1 ms with +/- 0.2 ms jitter
        ans = step.step(DRIVER, q0, (0.0, 0.0), 0, stamp)
        assert ans.kind == COMMAND and ans.k == max(k + 1, round((stamp - WALL) / 1e6))
        k = ans.k
    assert step.reference == (q0, (0.0, 0.0))
    assert step.now == pytest.approx((stamp - WALL) * 1e-9)
    summary = step.stamps.summary()
    assert 0.0008 <= summary['period_p50'] <= 0.0012 and summary['period_max'] <= 0.0012
    step.follower.submit(DRIVER, [((1.0, 0.0), (), (), 0.1)], step.trajectory_time(0),
                         step.now)
    for _ in range(150):
        stamp += 1_000_000
        step.step(DRIVER, q0, (0.0, 0.0), 0, stamp)
    assert step.reference == ((1.0, 0.0), (0.0, 0.0))


def test_driver_repeated_reordered_early_late_and_malformed_states():
    step = driver_step()
    counters = step.counters
    assert step.step(DRIVER, (0.0, 0.0), (0.0, 0.0), 0, WALL).kind == COMMAND
    assert step.step(DRIVER, (0.0, 0.0), (0.0, 0.0), 0, WALL + 1_000_000).kind == COMMAND
    assert step.step(DRIVER, (0.0, 0.0), (0.0, 0.0), 0, WALL + 1_000_000).kind == REPEATED
    for stamp, counter in ((WALL + 500_000, 'rejected_stale'),
                           (WALL + 1_100_000, 'rejected_period'),
                           (WALL + 10_000_000, 'rejected_jump')):
        ans = step.step(DRIVER, (0.0, 0.0), (0.0, 0.0), 0, stamp)
        assert ans.kind == REJECTED and ans.reason.counter == counter
        assert counters[counter] == 1
    resumed = step.step(DRIVER, (0.0, 0.0), (0.0, 0.0), 0, WALL + 11_000_000)
    assert resumed.kind == COMMAND and resumed.k == 11 and counters['resynced'] == 1
    for names, q, counter in ((('joint1', 'joint2'), (0.0, 0.0), 'rejected_names'),
                              (DRIVER, (0.0,), 'rejected_size'),
                              (DRIVER, (float('nan'), 0.0), 'rejected_nonfinite')):
        ans = step.step(names, q, (0.0, 0.0)[:len(q)], 0, WALL + 12_000_000)
        assert ans.kind == REJECTED and ans.reason.counter == counter
    step.reset()  # the next state is tick 0 again, held where it is
    ans = step.step(DRIVER, (0.5, 0.5), (0.0, 0.0), 0, WALL + 99_000_000)
    assert ans.k == 0 and step.reference == ((0.5, 0.5), (0.0, 0.0))


def test_stamp_clock_decisions():
    clock = StampClock(0.5, 2.0, 1.0)
    assert clock.classify(10**9) == (EPISODE, 0, 0.0)
    clock.accept(10**9, 0)
    assert clock.classify(2 * 10**9) == (NEXT, 1, 1.0)
    clock.accept(2 * 10**9, 1)
    assert clock.classify(2 * 10**9)[0] == REPEAT
    assert clock.classify(2_600_000_000) == (NEXT, 2, 1.6)  # k advances, at least by 1
    assert clock.classify(3_900_000_000) == (NEXT, 3, 2.9)  # periods of dt: 2.9 s -> 3
    clock.accept(3_900_000_000, 3)
    assert clock.classify(5_500_000_000)[1] == 5  # 4.5 s: a period of dt was missed
    with pytest.raises(Rejected):
        clock.classify(9 * 10**9)
    assert clock.classify(10 * 10**9) == (RESYNC, 9, 9.0)


def test_path_tolerance_in_the_tick_holds_the_measured_position():
    step = driver_step(path_tolerance=(0.05, 0.05))
    step.step(DRIVER, (0.0, 0.0), (0.0, 0.0), 0, WALL)
    step.follower.submit(DRIVER, [((1.0, 1.0), (), (), 1.0)], None, step.now)
    step.step(DRIVER, (0.0, 0.0), (0.0, 0.0), 0, WALL + 1_000_000)
    stamp = WALL + 1_000_000
    while step.follower.status() == 'running':
        stamp += 1_000_000
        step.step(DRIVER, (0.0, 0.0), (0.0, 0.0), 0, stamp)  # the arm does not move
    assert step.follower.status() == 'aborted' and step.reference == ((0.0, 0.0), (0.0, 0.0))
    assert 0.045 < (stamp - WALL) * 1e-9 < 0.06  # a 1 rad/s ramp: 0.05 rad after 0.05 s


def test_joint_names_and_effort_for_any_number_of_joints():
    j3 = ('a', 'b', 'c')
    assert check_joint_state(('c', 'a', 'b'), (3.0, 1.0, 2.0), (0.0,) * 3, j3) == \
        ((1.0, 2.0, 3.0), (0.0,) * 3)
    with pytest.raises(Rejected, match='expected'):
        check_joint_state(('a', 'b', 'b'), (0.0,) * 3, (0.0,) * 3, j3)
    assert applied_torque(('c', 'a', 'b'), (3.0, 1.0, 2.0), j3) == (1.0, 2.0, 3.0)
    assert applied_torque(('c', 'a', 'b'), (3.0, 1.0), j3) is None


def test_scenario_trajectory_runs_headless_and_paper_default_is_unchanged():
    paper = load_scenario()
    assert paper.reference.sample(0.5) == ((np.sin(0.5),) * 2, (np.cos(0.5),) * 2,
                                           (-np.sin(0.5),) * 2)
    path = find_shipped_file('config', 'scenarios', 'jtc_quintic.yaml')
    scenario = load_scenario(path)
    a = run_episode(scenario, build_law(scenario, 'nnftsmc'), steps=2000)
    b = run_episode(scenario, build_law(scenario, 'nnftsmc'), steps=2000)
    assert np.array_equal(a.table(), b.table())
    assert a.qd[0].tolist() == [0.0, 0.0] and a.qd[1500] == pytest.approx((0.8, -0.6))
    qd, dqd, ddqd = scenario.reference.sample_array(np.array([1.5, 9.0]))
    assert qd.shape == (2, 2) and dqd[1].tolist() == [0.0, 0.0]


@pytest.mark.parametrize('change, text', [
    ({'reference': []}, 'not both'),
    ({'trajectory': {'points': []}}, 'no points'),
    ({'trajectory': {'points': [{'positions': [0.0, 0.0]}]}}, 'time_from_start: missing'),
    ({'trajectory': {'points': [{'positions': [0.0], 'time_from_start': 1.0}]}},
     'expected 2'),
    ({'trajectory': {'joint_names': ['joint1', 'x'], 'points': []}}, 'unknown joints'),
    ({'trajectory': {'points': [{'positions': [0.0, 0.0], 'time_from_start': 1.0,
                                 'speed': 1}]}}, 'unknown keys'),
])
def test_scenario_trajectory_refusals(change, text):
    data = yaml.safe_load(open(find_shipped_file('config', 'scenarios', 'jtc_quintic.yaml')))
    data.update(change)
    with pytest.raises(ScenarioError, match=text):
        scenario_from_dict(data)


def test_a_refused_trajectory_leaves_the_tick_unchanged():
    step = driver_step()
    step.step(DRIVER, (0.1, 0.1), (0.0, 0.0), 0, WALL)
    with pytest.raises(TrajectoryRefused):
        step.follower.submit(('joint1', 'joint2'), [((1.0, 1.0), (), (), 1.0)], None, step.now)
    step.step(DRIVER, (0.1, 0.1), (0.0, 0.0), 0, WALL + 1_000_000)
    assert step.reference == ((0.1, 0.1), (0.0, 0.0)) and step.follower.pending is None
    assert isinstance(step.follower.active, Hold)
