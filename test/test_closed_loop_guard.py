"""
The closed-loop publication guard (no rclpy): costs, accept / reject, non-finite, trainer use.

Rollouts are short (0.3-0.5 s windows on 2-3 drawn scenarios) to keep the module bounded.
"""

from concurrent.futures import ThreadPoolExecutor
import os
import threading

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.learning.agent import DDPGConfig
from nnftsmc_ros.learning.closed_loop_guard import (ClosedLoopConfig, ClosedLoopGuard,
                                                    draw_scenario_dicts, GuardCost, mix)
from nnftsmc_ros.learning.compensator import (ActorWeights, Compensator,
                                              default_checkpoint_path, load_checkpoint)
from nnftsmc_ros.learning.live import TransitionRecorder
from nnftsmc_ros.learning.online import ONLINE_DDPG, OnlineConfig, OnlineTrainer
from nnftsmc_ros.learning.training import LAW_GAINS
import numpy as np
import pytest
import torch
import yaml

pytestmark = pytest.mark.unit

CONFIG = os.path.join(os.path.dirname(__file__), '..', 'config')


@pytest.fixture(scope='module')
def shipped():
    """Return the shipped actors."""
    return load_checkpoint(default_checkpoint_path())[0]


@pytest.fixture(scope='module')
def guard():
    """Return a small guard: 3 drawn scenarios, 0.4 s windows."""
    return ClosedLoopGuard(ClosedLoopConfig(draws=3, seed=7, window_s=0.4))


def scaled(weights, joints, factor):
    """Return a copy of ``weights``, the output layer of ``joints`` multiplied by ``factor``."""
    layers = []
    for j, joint in enumerate(weights.layers):
        joint = [(w.copy(), b.copy()) for w, b in joint]
        if j in joints:
            joint[2] = (joint[2][0] * factor, joint[2][1] * factor)
        layers.append(joint)
    return ActorWeights(layers, weights.feature_scale, weights.a_max, weights.version)


def test_costs_are_the_weighted_rollout_metrics(guard, shipped):
    """c_j = E_s / 0.01 + E_v / 0.1 + TV / 1000, from the benchmark's own loop and metrics."""
    ev = guard.evaluate(shipped)
    assert ev.finite and ev.costs.shape == (3, 2) and len(ev.metrics) == 3
    for sc, row in zip(guard.scenarios, ev.costs):
        assert sc.duration == 0.4 and sc.steps == 400
        law = build_law(sc, 'ddpg_nnftsmc', dict(LAW_GAINS))
        law.set_compensator(Compensator(shipped, law.nominal, sc.dt))
        m = run_episode(sc, law).metrics()
        want = (np.asarray(m['rms_position']) / 0.01 + np.asarray(m['rms_velocity']) / 0.1
                + np.asarray(m['torque_tv_per_s']) / 1000.0)
        assert np.allclose(row, want, rtol=1e-12, atol=0)
    assert ev.cost == pytest.approx(float(np.mean(ev.costs)))
    no_tv = GuardCost(tv=0.0).joint_costs(ev.metrics[0])
    assert np.all(no_tv < ev.costs[0])


def test_draws_are_seeded_and_not_the_demo_scenario():
    """The same seed gives the same scenarios; none is the default q_d = sin t from rest."""
    a = draw_scenario_dicts(16, 3)
    assert a == draw_scenario_dicts(16, 3) and a != draw_scenario_dicts(16, 4)
    default = load_scenario()
    for d in a:
        assert 0.5 <= d['plant']['payload_scale'] <= 1.5
        assert -0.2 <= d['model_error'] <= 0.2
        assert d['reference'] != [{'offset': 0.0, 'sines': [
            {'amplitude': 1.0, 'frequency': 1.0, 'phase': 0.0}]}] * 2
    assert default.name not in {d['name'] for d in a}


def test_worse_candidate_rejected_better_accepted(guard, shipped):
    """Scaled output layers (a deliberately worse pair) are rejected; the way back is accepted."""
    worse = scaled(shipped, (0, 1), 0.3)
    d = guard.choose(worse, shipped)
    assert not d.accepted and d.joints == ()
    assert set(d.tried) == {'pair', 'j1', 'j2'}  # the single joints were tried too
    # Each variant failed: stopped at the per-scenario cap (None), or scored worse.
    assert all(v is None or v > d.published.cost for v in d.tried.values())
    assert None in d.tried.values() and 'above the cap' in guard.evaluate(
        worse, d.published.costs * 1.1).error
    back = guard.choose(shipped, worse)
    assert back.accepted and back.choice == 'pair' and back.joints == (0, 1)
    assert back.evaluation.cost < back.published.cost


def test_one_joint_taken_when_the_other_got_worse(shipped):
    """
    Candidate = joint 1 restored, joint 2 broken: only joint 1 is taken (mean cost only).

    The per-scenario cap is lifted here: restoring joint 1 makes joint 2 worse on one short
    window (the joints are coupled), which the default cap of 10 % would refuse.
    """
    guard = ClosedLoopGuard(ClosedLoopConfig(draws=3, seed=7, window_s=0.4,
                                             scenario_tolerance=100.0))
    published = scaled(shipped, (0,), 0.3)
    candidate = mix(shipped, scaled(shipped, (1,), 0.3), (0,))
    d = guard.choose(candidate, published)
    assert d.choice == 'j1' and d.joints == (0,)
    assert d.tried['pair'] > d.tried['j1']


def test_nonfinite_candidate_is_rejected(guard, shipped):
    """A NaN weight never passes: the rollout is not run, the cost is inf."""
    bad = scaled(shipped, (), 1.0)
    bad.layers[1][0][0][0, 0] = np.nan  # behind validation's back
    ev = guard.evaluate(bad)
    assert not ev.finite and 'invalid weights' in ev.error and ev.cost == float('inf')
    d = guard.choose(bad, shipped, changed=(1,))
    assert not d.accepted and set(d.tried) == {'j2'}


def test_nonfinite_actions_are_rejected(shipped):
    """Finite weights whose actions are NaN (the law would zero them) fail, even vs a poor pair."""
    g = ClosedLoopGuard(ClosedLoopConfig(draws=2, seed=1, window_s=0.3))
    huge = scaled(shipped, (0, 1), 1.0)
    huge.layers = [[(w * 1e200, b * 1e200) for w, b in joint] for joint in huge.layers]
    ev = g.evaluate(huge)  # finite weights, but inf - inf in layer 2: NaN actions
    assert not ev.finite and all(m['nonfinite_actions'] == 300 for m in ev.metrics)
    assert not g.choose(huge, scaled(shipped, (0, 1), 0.3)).accepted


def test_per_scenario_cap(shipped):
    """A candidate better on average but much worse on one scenario and joint is rejected."""
    g = ClosedLoopGuard(ClosedLoopConfig(draws=2, seed=7, window_s=0.3,
                                         scenario_tolerance=0.1))
    pub = g.evaluate(shipped)
    cand = g.evaluate(shipped)
    cand.costs = pub.costs.copy()
    cand.costs[0, 0] *= 1.2
    cand.costs[1, :] *= 0.5
    assert cand.costs.mean(axis=0)[0] < pub.costs.mean(axis=0)[0]
    assert not g.passes(cand, pub)
    cand.costs[0, 0] = pub.costs[0, 0] * 1.09
    assert g.passes(cand, pub)


def test_slack_does_not_add_up_over_publications(shipped):
    """Two +15 % steps on one scenario pass one by one, but not against the start pair."""
    g = ClosedLoopGuard(ClosedLoopConfig(draws=2, seed=7, window_s=0.3))
    start = g.evaluate_published(shipped)
    assert g.start is start and start.finite

    def stepped(ref, factor_00, factor_rest):
        ev = g.evaluate(shipped)
        ev.costs = ref.costs * factor_rest
        ev.costs[0, 0] = ref.costs[0, 0] * factor_00
        return ev

    first = stepped(start, 1.15, 0.8)
    assert first.cost < start.cost and g.passes(first, start, start)
    second = stepped(first, 1.15, 0.9)
    assert second.cost < first.cost
    assert g.passes(second, first)  # against the last publication only: +15 %
    assert not g.passes(second, first, start)  # +32 % over the start pair
    assert second.costs[0, 0] > 1.2 * start.costs[0, 0]


def test_start_pair_is_the_first_finite_published_one(shipped):
    """The start pair is kept over publications; decisions report its cost."""
    g = ClosedLoopGuard(ClosedLoopConfig(draws=2, seed=7, window_s=0.3))
    poor = scaled(shipped, (0, 1), 0.0)  # no compensation: finite, worse
    d = g.choose(shipped, poor)
    assert d.accepted and d.start is g.start and g.start.cost == d.published.cost
    first = g.start
    d2 = g.choose(poor, shipped)  # the published pair is now shipped (cached)
    assert not d2.accepted and g.start is first
    assert d2.summary()['cost_start'] == first.cost
    fresh = ClosedLoopGuard(ClosedLoopConfig(draws=2, seed=7, window_s=0.3))
    huge = scaled(shipped, (0, 1), 1.0)
    huge.layers = [[(w * 1e200, b * 1e200) for w, b in joint] for joint in huge.layers]
    assert fresh.evaluate_published(huge).finite is False and fresh.start is None
    assert fresh.choose(shipped, huge).accepted and fresh.start is None  # not scored yet
    assert fresh.evaluate_published(shipped).finite and fresh.start is not None


def test_metric_cap_on_the_scenario_files(shipped):
    """On a file (the task), E_s of one joint 12 % higher is refused though the cost passes."""
    twin = os.path.join(CONFIG, 'scenarios', 'paper_default.yaml')
    g = ClosedLoopGuard(ClosedLoopConfig(draws=1, seed=7, window_s=0.3, scenarios=(twin,)))
    pub = g.evaluate(shipped)
    cand = g.evaluate(shipped)
    assert g.passes(cand, pub)
    cand.metrics = [dict(m) for m in pub.metrics]
    cand.metrics[1]['rms_position'] = [pub.metrics[1]['rms_position'][0],
                                       1.12 * pub.metrics[1]['rms_position'][1]]
    assert not g.passes(cand, pub)  # the costs are those of the published pair
    cand.metrics[0] = dict(pub.metrics[0], rms_position=[1.5 * v for v in
                                                         pub.metrics[0]['rms_position']])
    cand.metrics[1] = pub.metrics[1]
    assert g.passes(cand, pub)  # a draw's metrics alone are not capped (its cost is)


def test_config_is_validated():
    """Bad guard parameters give a clear ValueError."""
    for bad, text in (({'draws': 0}, 'needs guard scenarios'),
                      ({'window_s': 0.0}, 'guard_window'),
                      ({'window_s': float('nan')}, 'guard_window'),
                      ({'scenario_tolerance': -0.1}, 'guard_scenario_tolerance'),
                      ({'metric_tolerance': float('inf')}, 'guard_metric_tolerance'),
                      ({'draws': -1}, 'guard_draws')):
        with pytest.raises(ValueError, match=text):
            ClosedLoopConfig(**bad).validate()
    with pytest.raises(ValueError, match='guard_window'):
        OnlineConfig(guard='closed_loop', guard_window=-1.0).validate()
    with pytest.raises(ValueError, match='guard_scenarios'):
        ClosedLoopGuard(ClosedLoopConfig(draws=0, scenarios=('/nonexistent.yaml',)))
    OnlineConfig(guard='bc', guard_window=-1.0).validate()  # only checked for closed_loop


def test_scenario_files_are_cut_to_the_window():
    """A scenario file joins the draws, cut to the window."""
    g = ClosedLoopGuard(ClosedLoopConfig(draws=1, window_s=0.25,
                                         scenarios=(os.path.join(CONFIG, 'scenarios',
                                                                 'paper_default.yaml'),)))
    assert [s.duration for s in g.scenarios] == [0.25, 0.25]
    assert g.scenarios[1].name == 'paper_default'


def _rows(weights, steps, seed):
    sc = load_scenario()
    comp = Compensator(weights)
    comp.set_exploration(0.02, seed)
    rec = TransitionRecorder(comp)
    run_episode(sc, build_law(sc, 'ddpg_nnftsmc', compensator=rec), steps=steps)
    return rec.drain()


def _trainer(**changes):
    torch.set_num_threads(1)
    config = OnlineConfig(seed=0, min_buffer=300, warm_updates=40, critic_warmup=20,
                          publish_every=20, guard='closed_loop', guard_draws=2, guard_seed=3,
                          guard_window=0.3, **changes)
    return OnlineTrainer(config, checkpoint_in=default_checkpoint_path())


def test_trainer_publishes_only_what_the_rollouts_accept(shipped):
    """In the trainer, every published pair passed the closed-loop check against the last."""
    trainer = _trainer(ddpg=ONLINE_DDPG._replace(actor_lr=1e-3, bc_weight=0.0))
    published = [trainer.weights()]
    trainer.on_publish = published.append
    trainer.add_rows(_rows(shipped, 600, 0))
    assert trainer.train_steps(120) == 120
    checks = [e for e in trainer.guard_log if 'closed_loop' in e]
    assert len(checks) == 5  # updates 20, 40 (end of warm start), 80, 100, 120
    assert trainer.guard_timing()['checks'] == len(checks)
    g = trainer.closed_loop
    for before, after in zip(published, published[1:]):
        assert g.passes(g.evaluate(after), g.evaluate(before))
    for e in checks:
        cl = e['closed_loop']
        if cl['choice']:
            assert np.isfinite(cl['cost'])
        assert e['j1']['accepted'] == (cl['choice'] in ('pair', 'j1'))
        assert e['j2']['accepted'] == (cl['choice'] in ('pair', 'j2'))
    assert sum(trainer.guard_rejected) + sum(trainer.guard_accepted) == 2 * len(checks)
    status = trainer.status_dict()
    assert status['guard'] == 'closed_loop' and status['guard_check_s']['checks'] == 5
    meta = trainer.metadata()
    assert meta['guard_closed_loop']['draws'] == 2
    assert meta['guard_closed_loop']['cost'] == {'pos': 0.01, 'vel': 0.1, 'tv': 1000.0}


def test_rejected_ddpg_actor_is_rolled_back(shipped):
    """A DDPG candidate made worse on purpose is rejected and reset to the published actor."""
    trainer = _trainer()
    trainer.add_rows(_rows(shipped, 600, 0))
    trainer.train_steps(80)  # warm start, critic warm-up and 20 DDPG updates done
    assert trainer.phase == 'ddpg'
    before = trainer.weights().to_flat()[0][8:].copy()
    rejected = list(trainer.guard_rejected)
    with torch.no_grad():
        for agent in trainer.agents:
            agent.actor.net[-2].weight.mul_(0.0)  # the output layer: a = 0, no compensation
            agent.actor.net[-2].bias.mul_(0.0)
    assert trainer.guard_check() is False
    assert [r - r0 for r, r0 in zip(trainer.guard_rejected, rejected)] == [1, 1]
    assert trainer.guard_log[-1]['closed_loop']['choice'] == ''
    assert np.array_equal(trainer.weights().to_flat()[0][8:], before)
    assert np.array_equal(trainer.training_weights().to_flat()[0][8:], before)


def test_nonfinite_actor_in_the_trainer(shipped):
    """A NaN actor is counted, reset and never rolled out or published."""
    trainer = _trainer()
    trainer.add_rows(_rows(shipped, 600, 0))
    trainer.train_steps(80)
    with torch.no_grad():
        trainer.agents[0].actor.net[0].weight[0, 0] = float('nan')
    trainer.guard_check()
    assert trainer.guard_nonfinite == [1, 0]
    assert 'j1' not in trainer.guard_log[-1]['closed_loop']['tried']
    assert np.all(np.isfinite(trainer.weights().to_flat()[0]))
    assert np.all(np.isfinite(trainer.training_weights().to_flat()[0]))


def test_async_check_never_blocks_ingestion_or_training(shipped, monkeypatch):
    """
    With guard_async the rollouts run in a worker; rows are stored and training goes on.

    The verdict publishes the actors that were judged (kept at submission, with their
    version), not the ones trained meanwhile.
    """
    trainer = _trainer(guard_async=True)
    trainer.worker.factory = lambda: ThreadPoolExecutor(1)  # choose is patched in this process
    gate = threading.Event()
    real = trainer.closed_loop.choose
    judged = []

    def slow_choose(candidate, published, changed):
        judged.append(candidate)
        gate.wait(20.0)
        return real(candidate, published, changed)

    monkeypatch.setattr(trainer.closed_loop, 'choose', slow_choose)
    rows = _rows(shipped, 800, 0)
    trainer.add_rows(rows[:500])
    assert trainer.train_steps(50) == 50  # training goes on past the check at update 20
    assert trainer.guard_pending and trainer.counters['guard_skipped'] == 1  # update 40
    stored = len(trainer.buffers[0])
    trainer.add_rows(rows[500:])  # ingestion goes on while the rollouts run
    assert len(trainer.buffers[0]) > stored
    gate.set()
    trainer.close()
    assert not trainer.guard_pending and 'closed_loop' in trainer.guard_log[-1]
    entry = trainer.guard_log[-1]
    assert entry['updates'] == 20
    if entry['closed_loop']['choice']:
        assert trainer.version == trainer.base_version + 20
        taken = {'pair': (0, 1), 'j1': (0,), 'j2': (1,)}[entry['closed_loop']['choice']]
        flat = trainer.weights()
        for j in taken:  # the judged actor was published, not the one trained since
            for (w, b), (w2, b2) in zip(flat.layers[j], judged[0].layers[j]):
                assert np.allclose(w, w2) and np.allclose(b, b2)
    else:
        assert trainer.version == trainer.base_version
    assert trainer.train_steps(10) == 10


def test_trainer_yaml_mirrors_the_core_defaults():
    """config/trainer.yaml holds the core's defaults (OnlineConfig, the online DDPG config)."""
    with open(os.path.join(CONFIG, 'trainer.yaml'), 'r', encoding='utf-8') as f:
        params = yaml.safe_load(f)['trainer']['ros__parameters']
    core, ddpg = OnlineConfig(), ONLINE_DDPG
    checked = 0
    for key, value in params.items():
        if key == 'guard_async':
            assert value is True  # the node's default (the core's is synchronous)
        elif key == 'guard_scenarios':
            assert value == [''] and core.guard_scenarios == ()
        elif hasattr(core, key):
            assert value == getattr(core, key) and type(value) is type(getattr(core, key)), key
            checked += 1
        elif key in DDPGConfig._fields:
            assert value == getattr(ddpg, key), key
            checked += 1
    assert checked >= 25 and params['guard'] in ('off', 'bc', 'q', 'both', 'closed_loop')
