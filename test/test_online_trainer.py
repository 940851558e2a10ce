"""
The online trainer (no rclpy): held-out split, publication guard, accepted versions only.

Seeded: transitions are handed to :class:`OnlineTrainer` directly.
"""

import copy

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.learning.compensator import (ActorWeights, Compensator, CompensatorDesign,
                                              load_checkpoint)
from nnftsmc_ros.learning.live import TransitionRecorder
from nnftsmc_ros.learning.online import ONLINE_DDPG, OnlineConfig, OnlineTrainer
import numpy as np
import pytest
import torch

_DDPG_FIELDS = set(ONLINE_DDPG._fields)

pytestmark = pytest.mark.unit


def make_trainer(checkpoint_out='', **params):
    """Create an OnlineTrainer with the trainer node's parameter names (1 torch thread)."""
    torch.set_num_threads(1)  # as the node does (threads: 1): the numbers of main, bit for bit
    ddpg = ONLINE_DDPG._replace(**{k: v for k, v in params.items() if k in _DDPG_FIELDS})
    config = OnlineConfig(ddpg=ddpg, **{k: v for k, v in params.items()
                                        if k not in _DDPG_FIELDS})
    return OnlineTrainer(config, checkpoint_out=checkpoint_out)


def episode(weights, steps, sigma=0.0, seed=0):
    """Run the default scenario with ``weights``; return (transition rows, metrics)."""
    sc = load_scenario()
    comp = Compensator(weights)
    comp.set_exploration(sigma, seed)
    rec = TransitionRecorder(comp)
    ep = run_episode(sc, build_law(sc, 'ddpg_nnftsmc', compensator=rec), steps=steps)
    return rec.drain(), ep.metrics()


def test_holdout_split_and_status():
    """Every tenth row goes to the held-out set, never to the replay."""
    trainer = make_trainer(min_buffer=10000)
    rows = np.zeros((95, 24))
    rows[:, 0] = np.arange(95) * 0.01  # e1, rad (within the row bounds)
    trainer.add_rows(rows[:40])
    trainer.add_rows(rows[40:])
    assert len(trainer.holdout[0]) == 10 and len(trainer.buffers[0]) == 85
    held = trainer.holdout[0].obs[:10, 0] * trainer.scale[0, 0]  # joint 1, e1 (rad)
    assert np.allclose(held, np.arange(0, 95, 10) * 0.01)
    status = trainer.status_dict()
    assert status['held_out'] == 10 and status['guard'] == 'bc'


def _aggressive_run(guard, checkpoint_out=''):
    """Warm start 600 updates on two 2 s episodes, then 800 aggressive DDPG updates."""
    trainer = make_trainer(seed=0, min_buffer=500, warm_updates=600, critic_warmup=100,
                           publish_every=100, actor_lr=1e-3, bc_weight=0.0, q_normalise=False,
                           guard=guard, checkpoint_out=checkpoint_out)
    untrained = ActorWeights.random(CompensatorDesign(), seed=0)
    rows, _ = episode(untrained, 2000, sigma=0.05, seed=0)
    trainer.add_rows(rows)
    trainer.train_steps(300)
    rows, _ = episode(trainer.weights(), 2000, sigma=0.05, seed=1)
    trainer.add_rows(rows)
    trainer.train_steps(300)
    assert trainer.phase == 'ddpg'
    warm = trainer.weights()
    warm_actors = [copy.deepcopy(a) for a in trainer.published]
    rows, _ = episode(warm, 2000, sigma=0.05, seed=2)
    trainer.add_rows(rows)
    trainer.train_steps(800)
    return trainer, warm, warm_actors


def test_published_actor_after_ddpg_is_not_worse_than_the_warm_start(tmp_path):
    """
    An aggressive DDPG phase (no BC term, high actor lr) cannot make the published actor worse.

    Unguarded, the same run drifts away from u* on the held-out set; with the guard only
    actors whose held-out MSE to u* is not above the published one's are published, so the
    published (and saved) actor stays at least as good as the warm start, on the held-out set
    and in closed loop.
    """
    off, warm_off, warm_actors_off = _aggressive_run('off')
    drift = [off.holdout_scores(j, off.published[j])[0]
             / off.holdout_scores(j, warm_actors_off[j])[0] for j in range(2)]
    _, m_off = episode(off.weights(), 2000)
    out = tmp_path / 'online.npz'
    trainer, warm, warm_actors = _aggressive_run('bc', str(out))
    assert np.array_equal(warm.to_flat()[0], warm_off.to_flat()[0])  # seeded: same warm start
    final = trainer.weights()
    _, m_warm = episode(warm, 2000)
    _, m_final = episode(final, 2000)
    for j in range(2):
        mse_final = trainer.holdout_scores(j, trainer.published[j])[0]
        mse_warm = trainer.holdout_scores(j, warm_actors[j])[0]
        assert mse_final <= mse_warm
    print('guard: warm-start v', warm.version, m_warm['rms_position'], '-> published v',
          final.version, m_final['rms_position'], 'accepted', trainer.guard_accepted,
          'rejected', trainer.guard_rejected, '; unguarded: held-out MSE x', drift,
          'E_s', m_off['rms_position'])
    assert max(drift) > 1.5  # there was something to protect against
    assert final.version >= warm.version
    assert sum(trainer.guard_rejected) > 0
    assert max(m_final['rms_position']) <= max(m_warm['rms_position']) * 1.05 + 1e-4
    assert max(m_final['rms_position']) < 0.05
    trainer.save()
    saved, meta = load_checkpoint(str(out))
    assert saved.version == final.version
    assert np.array_equal(saved.to_flat()[0], final.to_flat()[0])
    assert meta['guard'] == 'bc' and meta['guard_rejected'] == trainer.guard_rejected


def test_guard_off_publishes_every_actor():
    """guard: off publishes what is trained (the behaviour before the guard)."""
    trainer = make_trainer(seed=0, min_buffer=500, warm_updates=100, critic_warmup=50,
                           publish_every=50, guard='off')
    rows, _ = episode(ActorWeights.random(CompensatorDesign(), seed=0), 1500, sigma=0.05)
    trainer.add_rows(rows)
    trainer.train_steps(300)
    assert trainer.version == trainer.train_version == 300
    assert np.array_equal(trainer.weights().to_flat()[0],
                          trainer.training_weights().to_flat()[0])
    assert sum(trainer.guard_rejected) == 0
