"""
Bag training data for n joints (issue 22): the arm is the scenario's, rows are 12 n wide.

No DDS, no rclpy: bags are written headless (``write_episode_bag``, mcap_ros2's encoder)
or read from ``test/data``.
"""

import os

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.bags import dataset as bag_dataset
from nnftsmc_ros.control.simulate import build_law, build_plant, run_episode
from nnftsmc_ros.learning.arm_design import arm_of, design_for
from nnftsmc_ros.learning.bag_training import OfflineConfig, train_offline
from nnftsmc_ros.learning.compensator import Compensator
import numpy as np
import pytest

pytestmark = pytest.mark.unit

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DATA = os.path.join(REPO, 'test', 'data', 'bag_training')
PANDA = os.path.join(REPO, 'config', 'scenarios', 'panda_default.yaml')
UR5 = os.path.join(REPO, 'config', 'scenarios', 'ur5_default.yaml')


def test_paper_arm_rows_equal_todays_on_a_recorded_bag():
    """
    The n-joint builder gives the rows of the two-joint one (7e83551) to 1e-12.

    ``paper_rows_bag``: 0.4 s of untrained ddpg_nnftsmc on bag_varied, serialised by rclpy,
    with lost states, commands and references, joint names in both orders and states
    without effort; ``paper_rows_bag_rows.npz``: the rows 7e83551's ``bag_rows`` gave for
    it (``auto`` and ``diff``), saved once.
    """
    scenario = load_scenario(os.path.join(DATA, 'bag_varied.yaml'))
    today = np.load(os.path.join(DATA, 'paper_rows_bag_rows.npz'))
    for mode in ('auto', 'diff'):
        rows, report = bag_dataset.bag_rows(os.path.join(DATA, 'paper_rows_bag'), scenario,
                                            ddqd=mode)
        assert rows.shape == today[mode].shape == (389, 24)
        np.testing.assert_allclose(rows, today[mode], rtol=0, atol=1e-12)
        assert report.ddqd_source == ('scenario' if mode == 'auto' else 'diff')
        assert (report.unpaired_states, report.unpaired_references, report.repeated_commands,
                report.torque_from_effort) == (1, 3, 1, 1), report.summary()


def _urdf_bag(tmp_path, path, seconds=0.3):
    scenario = load_scenario(path)
    law = build_law(scenario, 'ddpg_nnftsmc')
    episode = run_episode(scenario, law, steps=int(round(seconds / scenario.dt)))
    bag = str(tmp_path / scenario.name)
    bag_dataset.write_episode_bag(bag, episode, joint_names=scenario.robot.joint_names,
                                  start_ns=10**18)
    return scenario, episode, bag


@pytest.mark.parametrize('path', [PANDA, UR5])
def test_urdf_arm_rows_rebuild_the_law_of_the_run(tmp_path, path):
    """
    A ddpg_nnftsmc run with a = 0 on Panda / UR5: the rebuilt tau_base is the run's torque.

    So the action of every row whose torque is not at the effort clamp is 0 to 1e-9 (it is
    (tau - tau_base) / a_max, and the headless command is the clamped torque), and the
    features e1, e2, s are the run's; the time-delay estimate d_hat is that of eq. 2 from
    pinocchio's M~ and bias~ of the nominal model, checked at one tick.
    """
    scenario, episode, bag = _urdf_bag(tmp_path, path)
    n = scenario.n
    rows, report = bag_dataset.bag_rows(bag, scenario)
    ticks = episode.q.shape[0]
    assert rows.shape == (ticks - 1, 12 * n), report.summary()
    assert report.ddqd_source == 'scenario' and report.torque_mismatch == 0
    gamma = rows[:, :5 * n].reshape(-1, n, 5)
    u = rows[:, 5 * n:6 * n]
    limit = np.asarray(build_plant(scenario).torque_limit)
    free = np.all(np.abs(episode.tau[:-1]) < limit - 1e-9, axis=1)
    assert np.count_nonzero(free) > 0.9 * free.size
    assert np.max(np.abs(u[free])) < 1e-9
    assert np.min(np.max(np.abs(u[~free]), axis=1), initial=1.0) > 1e-6
    np.testing.assert_allclose(gamma[:, :, 0], (episode.q - episode.qd)[:-1], atol=1e-12)
    np.testing.assert_allclose(gamma[:, :, 1], (episode.dq - episode.dqd)[:-1], atol=1e-12)
    np.testing.assert_allclose(gamma[:, :, 2], episode.s[:-1], atol=1e-9)
    arm = arm_of(scenario, nominal=True)
    k = 100
    acc = (episode.dq[k] - episode.dq[k - 1]) / scenario.dt
    d = (episode.tau[k - 1] - arm.nominal.mass_matrix(episode.q[k - 1]) @ acc
         - arm.nominal.bias(episode.q[k - 1], episode.dq[k - 1]))
    np.testing.assert_allclose(gamma[k, :, 3], d, rtol=1e-9, atol=1e-9)
    # One actor per joint trains on them (a few updates), with the arm's bounds.
    design = design_for(scenario.robot.name, n)
    assert len(design.a_max) == n
    result = train_offline(rows, OfflineConfig(warm_updates=3, ddpg_updates=2,
                                               critic_warmup=1, batch_size=16,
                                               log_every=1, design=design))
    assert result.weights.n_joints == n
    assert Compensator(result.weights).n_joints == n


def test_another_arms_bag_is_refused_with_both_joint_lists(tmp_path):
    _, _, bag = _urdf_bag(tmp_path, PANDA, seconds=0.02)
    with pytest.raises(bag_dataset.BagDatasetError) as err:
        bag_dataset.bag_rows(bag, load_scenario())
    text = str(err.value)
    assert '\n' not in text
    assert 'panda_joint1' in text and '[joint1, joint2]' in text and 'paper_arm' in text, text
    scenario = load_scenario(UR5)
    with pytest.raises(bag_dataset.BagDatasetError, match='ur5'):
        bag_dataset.bag_rows(bag, scenario)


def test_a_design_of_another_length_is_refused():
    with pytest.raises(ValueError, match='one value per joint'):
        design_for(None, 7, design_for('panda', 6))
    with pytest.raises(ValueError, match='12 per joint'):
        train_offline(np.zeros((10, 25)))
    with pytest.raises(ValueError, match='a_max'):
        train_offline(np.zeros((10, 84)))


@pytest.mark.parametrize('block', [1, 2, 7, 64])
def test_rows_do_not_depend_on_the_block_size(monkeypatch, block):
    """The rebuild in blocks of indices (two of context each side) gives the same rows."""
    scenario = load_scenario(os.path.join(DATA, 'bag_varied.yaml'))
    bag = os.path.join(DATA, 'paper_rows_bag')
    whole, report = bag_dataset.bag_rows(bag, scenario)
    monkeypatch.setattr(bag_dataset, 'BLOCK', block)
    rows, small = bag_dataset.bag_rows(bag, scenario)
    np.testing.assert_array_equal(rows, whole)
    assert small.to_dict() == report.to_dict()
