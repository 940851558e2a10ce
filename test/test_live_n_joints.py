"""
The live learning path for n joints (issue 22): transitions, weights gate, trainer, guard.

The paper arm's messages are unchanged byte for byte (golden digests computed with main's
code, 7e83551, on the same inputs); the same code runs UR5 (6 joints) and Panda (7): rows of
12 n values, n actors in the signed weights, one agent per joint in the trainer, guard
rollouts on the URDF plant with scenarios drawn for that arm; a batch or a weight message of
another joint count is refused with one line and counted.
"""

from dataclasses import replace
import hashlib
import os

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.learning.arm_design import arm_design, scenario_arm
from nnftsmc_ros.learning.closed_loop_guard import (ClosedLoopConfig, ClosedLoopGuard,
                                                    guard_scenarios)
from nnftsmc_ros.learning.compensator import (ActorWeights, Compensator, load_checkpoint,
                                              save_checkpoint, WeightError)
from nnftsmc_ros.learning.live import (JointCountError, pack_transitions, row_width,
                                       rows_reward, split_rows, transition_fields,
                                       TransitionRecorder, unpack_all_transitions)
from nnftsmc_ros.learning.online import OnlineConfig, OnlineTrainer
from nnftsmc_ros.learning.weights_auth import load_key, sign_layout, WeightGate
import numpy as np
import pytest

pytestmark = pytest.mark.unit

ROOT = os.path.join(os.path.dirname(__file__), '..')
SHIPPED = os.path.join(ROOT, 'checkpoints', 'ddpg_compensator.npz')
SCENARIOS = {2: '', 6: os.path.join(ROOT, 'config', 'scenarios', 'ur5_default.yaml'),
             7: os.path.join(ROOT, 'config', 'scenarios', 'panda_default.yaml')}
ROBOTS = {2: None, 6: 'ur5', 7: 'panda'}
KEY = b'k' * 32


def recorded_rows(n, weights, seconds=0.2):
    """Return the transition rows of a short headless rollout of ``weights`` on arm n."""
    sc = load_scenario(SCENARIOS[n] or None)
    sc = replace(sc, duration=seconds)
    law = build_law(sc, 'ddpg_nnftsmc', {'e2_boundary': 0.05})
    rec = TransitionRecorder(Compensator(weights, law.nominal, sc.dt),
                             arm_design(n, ROBOTS[n], weights))
    law.set_compensator(rec)
    run_episode(sc, law)
    return rec.drain()


def test_paper_arm_messages_are_byte_for_byte_main_s():
    """Signed weights, a signed batch and recorded rows of the paper arm, as on main."""
    weights, _ = load_checkpoint(SHIPPED)
    data, dims = weights.to_flat()
    dims = sign_layout(KEY, data, dims, 'trainer', 7, 1234567890)
    assert data.size == 4758 and len(dims) == 18
    assert dims[-1][0].endswith(
        'mac=f6637cb69a8122d4d41b9c3aead9d35bae2796c3f4b5fdf2d486c9e691dc930f')
    rows = np.arange(3 * 24, dtype=float).reshape(3, 24) / 100.0
    d, dd = pack_transitions(rows, 'a', 5, 's1', key=KEY, stamp_ns=42)
    assert dd[:3] == [('transition', 3, 72), ('ddpg_transition_v1', 24, 24),
                      ('actor=a;session=s1;seq=5', 0, 0)]
    assert dd[3][0].endswith(
        'mac=90b161319bfcd155160ea683f3a8d4411a73ad0bad5306aa2999b09b63010782')
    assert hashlib.sha256(np.asarray(d).tobytes()).hexdigest() == (
        '950948cc3a769791ae4f90a45120a2c4a8499154ff7c8b2ee1d175185fdd23b4')
    # 0.5 s of paper_default with the shipped actors: main's rows and rewards, bit for bit.
    rows = recorded_rows(2, weights, 0.5)
    assert rows.shape == (499, 24)
    assert hashlib.sha256(rows.tobytes()).hexdigest() == (
        '65427461e1ac53cd6abeacb3d16d416fa96b83a6173da8368fac46759b1c3b57')
    assert hashlib.sha256(rows_reward(rows).tobytes()).hexdigest() == (
        'a9247d1652c856902bae014fbb5fcee37b37aacf336f64541f76a5b8b2af70cb')


@pytest.mark.parametrize('n', [2, 6, 7])
def test_rows_of_n_joints_round_trip_and_other_arms_are_refused(n):
    weights = ActorWeights.random(arm_design(n, ROBOTS[n]), seed=n)
    rows = recorded_rows(n, weights)
    assert rows.shape == (199, row_width(n)) == (199, 12 * n)
    assert len(transition_fields(n)) == 12 * n and transition_fields(n)[-1] == f'u_star{n}'
    assert np.all(np.isfinite(rows))
    obs, u, nxt, u_star = split_rows(rows)
    assert obs.shape == (199, n, 5) and u.shape == u_star.shape == (199, n)
    # Gamma_t+1 of a row is Gamma_t of the next; u_t its a_prev feature (FEATURE_NAMES[4]).
    assert np.array_equal(nxt[:-1], obs[1:]) and np.array_equal(u[:-1], obs[1:, :, 4])
    assert rows_reward(rows).shape == (199, n)
    data, dims = pack_transitions(rows, 'arm', 0, 's')
    assert dims[1] == ('ddpg_transition_v1', 12 * n, 12 * n)
    assert np.array_equal(unpack_all_transitions(data, dims, n), rows)
    other = 7 if n != 7 else 2
    with pytest.raises(JointCountError) as info:
        unpack_all_transitions(data, dims, other)
    text = str(info.value)
    assert '\n' not in text and f'of {n} joints' in text and f'has {other}' in text


@pytest.mark.parametrize('n', [2, 6, 7])
def test_weight_gate_takes_its_arm_s_signed_weights_and_refuses_other_arms(n):
    design = arm_design(n, ROBOTS[n])
    running = ActorWeights.random(design, seed=1)
    gate = WeightGate(running, KEY)
    candidate = ActorWeights.random(design, seed=2, version=5)
    data, dims = candidate.to_flat()
    verdict = gate.check(data, sign_layout(KEY, data, dims, 'trainer', 1))
    assert verdict.kind == 'accepted' and verdict.weights.n_joints == n, verdict
    recent = recorded_rows(n, running, 0.05)
    u_star = recent[:, -n:]
    candidate = ActorWeights.random(design, seed=2, version=6)
    data, dims = candidate.to_flat()
    verdict = gate.check(data, sign_layout(KEY, data, dims, 'trainer', 1),
                         recent[:, :5 * n], running, u_star)
    assert verdict.kind == 'accepted', verdict  # the same actor: the action check passes
    other = 7 if n != 7 else 6
    foreign = ActorWeights.random(arm_design(other, ROBOTS[other]), seed=3, version=9)
    data, dims = foreign.to_flat()
    verdict = gate.check(data, sign_layout(KEY, data, dims, 'trainer', 1))
    assert verdict.kind == 'joints' and verdict.weights is None
    assert verdict.reason == f'weights for {other} joints, this arm has {n}'
    assert gate.counts['joints'] == 1 and gate.last[1] == 6


def test_arm_design_per_joint_from_the_checkpoint_or_the_arm_s_expert():
    paper = arm_design(2)
    assert paper.kv == (400.0, 200.0) and paper.a_max == (400.0, 200.0)
    panda = arm_design(7, 'panda')
    assert panda.kv == (10.0,) * 7 and panda.a_max == (50.0,) * 7  # tde_nnftsmc's 'urdf'
    ur5 = arm_design(6, 'ur5')
    assert ur5.kv == (20.0,) * 6 and ur5.a_max == (50.0,) * 6
    weights = ActorWeights.random(panda, seed=0)
    meta = {'config': {'design': {'kv': [float(k) for k in range(1, 8)]}}}
    assert arm_design(7, 'panda', weights, meta).kv == tuple(float(k) for k in range(1, 8))
    assert arm_design(7, 'panda', weights, {'config': {'design': {'kv': [1.0]}}}).kv == \
        (10.0,) * 7  # not one per joint: the arm's default
    with pytest.raises(ValueError, match='7 joints, the arm has 2'):
        arm_design(2, None, weights)
    assert scenario_arm(SCENARIOS[7]).n == 7 and scenario_arm('').robot is None


def make_trainer(n, tmp_path, checkpoint=None, **config):
    """Return an OnlineTrainer of arm n (small buffers), from ``checkpoint`` if given."""
    cfg = OnlineConfig(scenario_file=SCENARIOS[n], min_buffer=64, batch_size=32,
                       publish_every=20, warm_updates=40, critic_warmup=10,
                       holdout_every=5, **config)
    return OnlineTrainer(cfg, checkpoint or '', str(tmp_path / 'out.npz'), key=KEY)


@pytest.mark.parametrize('n', [2, 6, 7])
def test_trainer_learns_n_actors_from_signed_batches(n, tmp_path):
    start = ActorWeights.random(arm_design(n, ROBOTS[n]), seed=4, version=100)
    checkpoint = str(tmp_path / 'start.npz')
    save_checkpoint(checkpoint, start, {})
    published = []
    trainer = make_trainer(n, tmp_path, checkpoint, guard='bc', guard_own_rows=False)
    trainer.on_publish = published.append
    assert len(trainer.agents) == len(trainer.buffers) == len(trainer.holdout) == n
    rows = recorded_rows(n, start, 0.3)
    data, dims = pack_transitions(rows, 'arm0', 0, 's', key=KEY)
    ok, reason = trainer.add_message(data, dims)
    assert ok and len(trainer.buffers[n - 1]) + len(trainer.holdout[n - 1]) == rows.shape[0], \
        reason
    other = 2 if n != 2 else 7
    foreign = np.zeros((3, row_width(other)))
    ok, reason = trainer.add_message(*pack_transitions(foreign, 'arm1', 0, 's', key=KEY))
    assert not ok and reason.startswith('refused (joints)') and '\n' not in reason
    assert trainer.status_dict()['refused']['joints'] == 1
    assert trainer.step(60) == 60
    assert published, trainer.guard_log[-1]
    weights = published[-1]
    assert weights.n_joints == n and weights.version > 100
    assert np.allclose(weights.a_max, arm_design(n, ROBOTS[n]).a_max)
    saved, meta = load_checkpoint(str(tmp_path / 'out.npz'))
    assert saved.n_joints == n and meta['n_joints'] == n
    assert len(meta['config']['design']['kv']) == n
    assert set(trainer.guard_log[-1]) >= {f'j{j + 1}' for j in range(n)}


def test_own_rows_guard_per_joint_on_panda(tmp_path):
    """guard_own_rows on 7 joints: the start actors' rollouts on Panda draws judge each joint."""
    start = ActorWeights.random(arm_design(7, 'panda'), seed=6)
    checkpoint = str(tmp_path / 'start.npz')
    save_checkpoint(checkpoint, start, {})
    trainer = make_trainer(7, tmp_path, checkpoint, guard='bc', guard_own_rows=True,
                           guard_draws=1, guard_window=0.2)
    rows = recorded_rows(7, start, 0.3)
    assert trainer.add_message(*pack_transitions(rows, 'arm0', 0, 's', key=KEY))[0]
    assert trainer.step(20) == 20
    assert len(trainer.own_rows) == 7 and trainer.own_rows[6][0].shape[1] == 5
    entry = trainer.guard_log[-1]
    for j in range(1, 8):
        assert np.isfinite(entry[f'j{j}']['own_rms']) and 'own_ok' in entry[f'j{j}'], entry


def test_trainer_refuses_a_checkpoint_of_another_arm(tmp_path):
    checkpoint = str(tmp_path / 'paper.npz')
    save_checkpoint(checkpoint, ActorWeights.random(arm_design(2), seed=0), {})
    with pytest.raises(WeightError) as info:
        make_trainer(7, tmp_path, checkpoint)
    assert str(info.value) == 'the checkpoint has 2 actors, the arm panda 7 joints'


def test_closed_loop_guard_draws_and_rolls_out_on_the_urdf_arm(tmp_path):
    cfg = ClosedLoopConfig(draws=2, window_s=0.2, scenario_file=SCENARIOS[7])
    scenarios = guard_scenarios(cfg)
    assert [sc.robot.name for sc in scenarios] == ['panda', 'panda']
    for sc in scenarios:
        assert sc.n == 7 and sc.duration == pytest.approx(0.2)
    assert scenarios[0].reference != scenarios[1].reference  # drawn, seeded
    again = guard_scenarios(cfg)
    assert [s.position for s in again] == [s.position for s in scenarios]
    guard = ClosedLoopGuard(cfg)
    design = arm_design(7, 'panda')
    published = ActorWeights.random(design, seed=5)
    ev = guard.evaluate(published)
    assert ev.costs.shape == (2, 7) and ev.finite, ev.error
    # A candidate changed on joint 3 only: tried alone, the others stay published.
    layers = [list(joint) for joint in published.layers]
    w3, b3 = layers[2][2]
    layers[2][2] = (w3 * 0.0, b3 * 0.0 + 3.0)  # saturated: a = a_max on joint 3
    candidate = published.with_layers(layers)
    decision = guard.choose(candidate, published, changed=(2,))
    assert set(decision.tried) == {'j3'} and decision.joints in ((), (2,))
    with pytest.raises(ValueError, match='scenario of paper_arm'):
        ClosedLoopGuard(replace(cfg, scenarios=(os.path.join(ROOT, 'config', 'scenarios',
                                                             'paper_default.yaml'),)))


def test_key_file_must_be_a_regular_file(tmp_path):
    fifo = str(tmp_path / 'weights.key')
    os.mkfifo(fifo)
    with pytest.raises(Exception) as info:
        load_key(fifo)  # refused at once, never opened for reading (it would block)
    assert 'FIFO' in str(info.value) and '\n' not in str(info.value)


def test_poisoning_probe_rows_of_n_joints(tmp_path):
    """The probe's attack on a 7-joint arm: u* = clip(u + offset), nothing else changed."""
    from nnftsmc_ros.harness.poison_probe import compensation_change, poison, start_actors
    path, weights = start_actors(str(tmp_path), SCENARIOS[7])
    assert weights.n_joints == 7 and os.path.isfile(path)
    rows = recorded_rows(7, weights, 0.05)
    bad = poison(rows, 0.6)
    _, u, _, u_star = split_rows(bad)
    assert np.array_equal(u_star, np.clip(u + 0.6, -1.0, 1.0))
    assert np.array_equal(bad[:, :-7], rows[:, :-7])
    assert compensation_change(weights, weights, rows) == [0.0] * 7
