"""Training the DDPG compensator from bags of recorded runs only (no DDS)."""

import os
import time

from nnftsmc_ros.arm.scenario import load_scenario, scenario_from_dict
from nnftsmc_ros.bags import BagReader, BagWriter, default_qos
from nnftsmc_ros.bags import dataset as bag_dataset
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.learning.bag_training import OfflineConfig, train_offline
from nnftsmc_ros.learning.compensator import ActorWeights, Compensator, load_checkpoint
from nnftsmc_ros.learning.live import pack_transitions, TransitionRecorder
from nnftsmc_ros.learning.training import evaluate
from nnftsmc_ros.tools import train_from_bags
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

pytestmark = pytest.mark.ros

VARIED = {
    'name': 'bag_varied', 'duration': 2.0, 'dt': 0.001,
    'initial_state': {'position': [0.2, -0.2], 'velocity': [0.0, 0.0]},
    'reference': [
        {'offset': 0.2, 'sines': [{'amplitude': 0.6, 'frequency': 1.5, 'phase': 0.5},
                                  {'amplitude': 0.3, 'frequency': 0.7, 'phase': 0.0}]},
        {'offset': -0.3, 'sines': [{'amplitude': 0.8, 'frequency': 2.0, 'phase': 1.0}]}],
    'plant': {'payload_scale': 1.2, 'friction': 3.0, 'disturbance_amplitude': 15.0},
    'model_error': 0.1}


def run(scenario, law_name, seconds, recorder=None):
    """Run a law headless; ddpg_nnftsmc with untrained actors (seed 0)."""
    gains = dict(bag_dataset.LAW_GAINS) if law_name == 'ddpg_nnftsmc' else None
    law = build_law(scenario, law_name, gains)
    if law_name == 'ddpg_nnftsmc':
        law.set_compensator(recorder or Compensator(ActorWeights.random(seed=0)))
    return run_episode(scenario, law, steps=int(round(seconds / scenario.dt)))


def write_bag_rclpy(path, episode, skip=(), skip_commands=(), skip_refs=(), chunk_size=1 << 20):
    """Write an episode as the ROS run's bag, messages serialised by rclpy (no DDS)."""
    dt_ns = int(round(episode.dt * 1e9))
    qos = [default_qos()]
    clock = 10 ** 18
    with BagWriter(path, chunk_size=chunk_size, fsync=False) as bag:
        bag.add_topic('/joint_states', 'sensor_msgs/msg/JointState', qos)
        bag.add_topic('/effort_controller/commands', 'std_msgs/msg/Float64MultiArray', qos)
        bag.add_topic('/reference', 'sensor_msgs/msg/JointState', qos)
        for k in range(len(episode.t)):
            state = JointState()
            state.header.stamp.sec, state.header.stamp.nanosec = divmod(k * dt_ns, 10 ** 9)
            state.name = ['joint1', 'joint2']
            state.position = episode.q[k].tolist()
            state.velocity = episode.dq[k].tolist()
            state.effort = episode.tau[k - 1].tolist() if k else [0.0, 0.0]
            cmd = Float64MultiArray()
            cmd.data = episode.tau[k].tolist()
            ref = JointState()
            ref.header.stamp = state.header.stamp
            ref.name = ['joint1', 'joint2']
            ref.position = episode.qd[k].tolist()
            ref.velocity = episode.dqd[k].tolist()
            for topic, msg, drop in (('/joint_states', state, skip),
                                     ('/effort_controller/commands', cmd, skip_commands),
                                     ('/reference', ref, skip_refs)):
                clock += 1000
                if k not in drop:
                    bag.write(topic, serialize_message(msg), clock)


def test_rows_from_a_ddpg_bag_equal_the_live_recorder(tmp_path):
    scenario = load_scenario()
    rec = TransitionRecorder(Compensator(ActorWeights.random(seed=3)))
    rec.compensator.set_exploration(0.05, seed=1)
    episode = run(scenario, 'ddpg_nnftsmc', 1.0, rec)
    live = rec.drain()
    write_bag_rclpy(tmp_path / 'ddpg', episode)
    rows, report = bag_dataset.bag_rows(tmp_path / 'ddpg', scenario)
    assert report.source == 'streams' and report.ddqd_source == 'scenario'
    assert rows.shape == live.shape == (999, 24)
    np.testing.assert_allclose(rows, live, rtol=0, atol=1e-9)
    # ddq_d by differencing the reference velocity instead: close, not exact.
    rows_diff, report = bag_dataset.bag_rows(tmp_path / 'ddpg', scenario, ddqd='diff')
    assert report.ddqd_source == 'diff'
    assert np.max(np.abs(rows_diff[:, 10:12] - live[:, 10:12])) < 1e-3


def test_missing_messages_truncation_and_wrong_topics(tmp_path):
    scenario = load_scenario()
    episode = run(scenario, 'tsmc', 0.5)
    # A state, a reference and a command lost: the transitions that need them are dropped.
    write_bag_rclpy(tmp_path / 'gaps', episode, skip={100}, skip_refs={200},
                    skip_commands={300})
    rows, rep = bag_dataset.bag_rows(tmp_path / 'gaps', scenario)
    assert rep.unpaired_states == 1 and rep.torque_from_effort == 1
    assert rep.torque_mismatch == 0 and rep.ticks == 499
    # Of the 499 ticks with a state: 99 (no state 100), 101 (d_hat of 101 needs state 100),
    # 199, 200 (no reference), 201 (u_prev of 201 needs tau_base of 200) and the last tick
    # have no transition; the missing command of tick 300 comes from the effort of state 301.
    assert rows.shape[0] == 499 - 6, rep.summary()
    assert rep.unpaired_references == 1 and rep.repeated_commands == 1
    assert rep.dropped_transitions == rep.ticks - rows.shape[0]
    full, _ = bag_dataset.bag_rows(_copy_full(tmp_path, episode), scenario)
    # Rows that survive equal those of the complete bag (same ticks).
    assert np.isin(rows[:, 0], full[:, 0]).all()
    # Truncated file (no summary, cut in the middle): the readable chunks are used.
    trunc = tmp_path / 'trunc'
    write_bag_rclpy(trunc, episode, chunk_size=8192)
    mcap = trunc / 'trunc_0.mcap'
    data = mcap.read_bytes()
    mcap.write_bytes(data[:len(data) // 2])
    os.remove(trunc / 'metadata.yaml')
    rows_t, rep_t = bag_dataset.bag_rows(trunc, scenario)
    assert not rep_t.read_ok and 'truncated' in rep_t.summary()
    assert 0 < rows_t.shape[0] < 499
    # A bag without the run's topics: a clear error naming what is needed.
    other = tmp_path / 'other'
    with BagWriter(other, fsync=False) as bag:
        bag.add_topic('/chatter', 'std_msgs/msg/Float64MultiArray', [default_qos()])
        bag.write('/chatter', serialize_message(Float64MultiArray()), 1)
    with pytest.raises(bag_dataset.BagDatasetError, match='/joint_states'):
        bag_dataset.bag_rows(other, scenario)
    wrong = tmp_path / 'wrong'
    with BagWriter(wrong, fsync=False) as bag:
        bag.add_topic('/joint_states', 'std_msgs/msg/Float64MultiArray', [default_qos()])
        bag.add_topic('/reference', 'sensor_msgs/msg/JointState', [default_qos()])
    with pytest.raises(bag_dataset.BagDatasetError, match='expected sensor_msgs/msg/JointState'):
        bag_dataset.bag_rows(wrong, scenario)


def _copy_full(tmp_path, episode):
    path = tmp_path / 'full'
    write_bag_rclpy(path, episode)
    return path


def test_transition_topic_rows_are_used_as_they_are(tmp_path):
    rows = np.random.default_rng(0).normal(size=(30, 24))
    rows[5, 3] = np.nan
    data, dims = pack_transitions(rows)
    msg = Float64MultiArray()
    msg.data = data.tolist()
    msg.layout.dim = [MultiArrayDimension(label=a, size=b, stride=c) for a, b, c in dims]
    with BagWriter(tmp_path / 'tr', fsync=False) as bag:
        bag.add_topic('/ddpg/transitions', 'std_msgs/msg/Float64MultiArray', [default_qos()])
        bag.write('/ddpg/transitions', serialize_message(msg), 1)
    got, rep = bag_dataset.bag_rows(tmp_path / 'tr')
    assert rep.source == 'transitions' and rep.dropped_rows == 1
    np.testing.assert_array_equal(got, np.delete(rows, 5, axis=0))
    assert [m.topic for m in BagReader(tmp_path / 'tr').messages()] == ['/ddpg/transitions']


@pytest.fixture(scope='module')
def default_bags(tmp_path_factory):
    """Write the 2 s bags of tsmc and ddpg_nnftsmc on the default scenario, once per module."""
    scenario = load_scenario()
    folder = tmp_path_factory.mktemp('default_bags')
    paths = {}
    for law in ('tsmc', 'ddpg_nnftsmc'):
        paths[law] = folder / f'{law}_{scenario.name}'
        write_bag_rclpy(paths[law], run(scenario, law, 2.0))
    return paths


@pytest.fixture(scope='module')
def untrained_rms():
    """Return the untrained actor's (seed 0) E_s per joint: 2,000 ticks, default scenario."""
    return evaluate(ActorWeights.random(seed=0), load_scenario(), steps=2000)['rms_position']


def test_compensator_trained_only_from_bags_beats_the_untrained_one(tmp_path, default_bags,
                                                                    untrained_rms):
    default = load_scenario()
    varied = scenario_from_dict(VARIED)
    bags, scenarios = [], []
    for law in ('tsmc', 'nnftsmc', 'ddpg_nnftsmc'):
        for scenario in (default, varied):
            path = default_bags.get(law) if scenario is default else None
            if path is None:
                path = tmp_path / f'{law}_{scenario.name}'
                write_bag_rclpy(path, run(scenario, law, 2.0))
            bags.append(path)
            scenarios.append(scenario)
    rows, reports = bag_dataset.load_bags(bags, scenarios)
    assert rows.shape == (6 * 1999, 24)
    assert all(r.ddqd_source == 'scenario' and r.dropped_transitions == 1 for r in reports)
    config = OfflineConfig(warm_updates=1500, ddpg_updates=300, critic_warmup=100)
    a = train_offline(rows, config)
    tiny = OfflineConfig(warm_updates=50, ddpg_updates=30, critic_warmup=10)
    w1, w2 = (train_offline(rows[::5], tiny).weights.to_flat()[0] for _ in range(2))
    assert np.array_equal(w1, w2)  # seeded
    trained = evaluate(a.weights, default, steps=2000)
    es_t, es_u = np.array(trained['rms_position']), np.array(untrained_rms)
    assert np.all(es_t < 0.02), es_t
    assert np.all(es_t < 0.5 * es_u[0]) and es_t.max() < 0.05 * es_u.max(), (es_t, es_u)


def test_cli_writes_a_checkpoint_and_refuses_a_bad_bag(tmp_path, capsys):
    scenario = load_scenario()
    write_bag_rclpy(tmp_path / 'b', run(scenario, 'tsmc', 1.0))
    out = tmp_path / 'ck.npz'
    assert train_from_bags.main([str(tmp_path / 'b'), '--output', str(out),
                                 '--warm-updates', '200', '--ddpg-updates', '20',
                                 '--critic-warmup', '10', '--quiet']) == 0
    weights, meta = load_checkpoint(out)
    assert meta['source'] == 'bags' and meta['transitions'] == 999
    assert meta['bags'][0]['transitions'] == 999 and meta['updates'] == 220
    # the better actor on the held-out rows is saved: after DDPG (220) or the warm start (200)
    final_mse = meta['log'][-1]['holdout_mse']
    if final_mse > meta['warm_holdout_mse']:
        assert meta['kept'] == 'warm_start' and weights.version == 200
        assert 'keeping the warm-started actor' in capsys.readouterr().err
    else:
        assert meta['kept'] == 'final' and weights.version == 220
    assert train_from_bags.main([str(tmp_path / 'missing'), '--output', str(out)]) == 1
    assert 'does not exist' in capsys.readouterr().err


def test_keep_the_warm_started_actor_when_ddpg_made_the_held_out_error_worse():
    from nnftsmc_ros.learning.bag_training import OfflineResult
    warm = ActorWeights.random(seed=1, version=200)
    final = ActorWeights.random(seed=2, version=220)

    def result(warm_mse, final_mse, updates=220):
        log = [{'phase': 'start', 'holdout_mse': 1.0},
               {'update': 200, 'phase': 'warm', 'holdout_mse': warm_mse},
               {'update': updates, 'phase': 'ddpg', 'holdout_mse': final_mse}]
        return OfflineResult([], final, log, 0.0, updates, 10, 2, None,
                             {'warm_weights': warm, 'warm_holdout_mse': warm_mse})

    weights, kept, note = train_from_bags.choose_actor(result(1e-4, 6e-2))
    assert weights is warm and kept == 'warm_start'
    assert '600.00x' in note and 'version 200' in note
    assert train_from_bags.choose_actor(result(1e-4, 5e-5))[:2] == (final, 'final')
    assert train_from_bags.choose_actor(result(1e-4, 1e-4))[:2] == (final, 'final')  # a tie
    nan = float('nan')
    assert train_from_bags.choose_actor(result(nan, nan))[:2] == (final, 'final')  # no holdout
    assert train_from_bags.choose_actor(result(1e-4, 6e-2, updates=200))[1] == 'final'


def test_trainer_node_preloads_its_replay_from_bags(default_bags, untrained_rms):
    from nnftsmc_ros.nodes.trainer import Trainer
    from rclpy.parameter import Parameter
    from ros_graph_test_utils import Ros
    scenario = load_scenario()
    paths = [str(default_bags[law]) for law in ('tsmc', 'ddpg_nnftsmc')]
    ros = Ros()
    try:
        params = {'bags': paths, 'warm_updates': 1500, 'min_buffer': 256}
        trainer = ros.add(Trainer(context=ros.context, parameter_overrides=[
            Parameter(k, value=v) for k, v in params.items()]))
        # All rows in the replay (a held-out share, if the trainer keeps one, aside).
        assert len(trainer.core.buffers[0]) == 2 * 1999  # bag rows all go to the replay
        assert [r.transitions for r in trainer.core.bag_reports] == [1999, 1999]
        ran, end = 0, time.monotonic() + 300.0  # the guard's own rows come from its worker
        while ran < 1500 and time.monotonic() < end:  # process: training waits for them
            step = trainer.core.train_steps(1500 - ran)
            ran += step
            time.sleep(0.0 if step else 0.05)
        assert ran == trainer.core.updates == 1500
        trained = evaluate(trainer.core.weights(), scenario, steps=2000)['rms_position']
    finally:
        ros.close()
    untrained = untrained_rms
    assert max(trained) < 0.02 and max(trained) < 0.05 * max(untrained), (trained, untrained)


def test_episodes_restart_at_tick_zero_and_republished_states_are_duplicates(tmp_path):
    scenario = load_scenario()
    episode = run(scenario, 'nnftsmc', 0.2)
    states, references, commands = [], [], []
    clock = 0
    for run_index in range(2):
        for k in [0, 0] + list(range(1, 200)):  # state 0 republished once, as arm_sim does
            clock += 10
            stamp = k * 1_000_000
            states.append((clock, stamp, episode.q[k], episode.dq[k], None))
            references.append((clock + 1, clock + 1, stamp, episode.qd[k], episode.dqd[k]))
            commands.append((clock, clock, episode.tau[k]))
    streams = bag_dataset.Streams.from_messages(2, states, references, commands)
    report = bag_dataset.BagReport('mem')
    episodes = bag_dataset.episodes_from_streams(streams, scenario.dt, report)
    assert report.episodes == 2 and report.duplicate_states == 2
    assert report.duplicate_references == 2 and report.unpaired_states == 0
    rows = bag_dataset.episode_rows(episodes, scenario, report=report)
    assert rows.shape[0] == 2 * 199
    np.testing.assert_array_equal(rows[:199], rows[199:])
