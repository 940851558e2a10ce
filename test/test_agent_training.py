"""A short seeded training run: the trained compensator beats the untrained one."""

from nnftsmc_ros.arm.dynamics import ArmParameters, NominalModel
from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.controllers import nnftsmc_batch
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.learning.compensator import (ActorWeights, Compensator, CompensatorDesign,
                                              load_checkpoint)
from nnftsmc_ros.learning.training import (evaluate, LAW_GAINS, quick_config, train, VecArms)
from nnftsmc_ros.tools.train import main as train_main
import numpy as np
import pytest

pytestmark = pytest.mark.unit


def test_batch_law_matches_scalar_law():
    """The batch NNFTSMC kernel used in training equals the per-tick law."""
    sc = load_scenario()
    law = build_law(sc, 'ddpg_nnftsmc', dict(LAW_GAINS))
    rng = np.random.default_rng(0)
    q, dq = rng.normal(size=(8, 2)), rng.normal(size=(8, 2))
    qd, dqd, ddqd = rng.normal(size=(8, 2)), rng.normal(size=(8, 2)), rng.normal(size=(8, 2))
    nominal = NominalModel.from_params(ArmParameters())
    t1, t2, _, _ = nnftsmc_batch(LAW_GAINS, nominal, q[:, 1], dq[:, 0], dq[:, 1],
                                 q[:, 0] - qd[:, 0], q[:, 1] - qd[:, 1], dq[:, 0] - dqd[:, 0],
                                 dq[:, 1] - dqd[:, 1], ddqd[:, 0], ddqd[:, 1])
    for k in range(8):
        law.reset()
        tau = law.compute(0.0, q[k], dq[k], qd[k], dqd[k], ddqd[k])
        assert np.allclose(tau, (t1[k], t2[k]), rtol=1e-12, atol=1e-9)


def test_vec_arms_are_seeded_and_finite():
    """Two environments with one seed draw the same arms; the expert keeps them bounded."""
    cfg = quick_config()
    envs = [VecArms(8, cfg.dt, cfg.design, cfg.law_gains, cfg.randomisation, cfg.reward, 5)
            for _ in range(2)]
    obs = [env.reset() for env in envs]
    assert np.array_equal(obs[0], obs[1])
    env = envs[0]
    for _ in range(500):
        obs, reward, u_star = env.step(env.expert())
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(reward))
    assert np.all(np.abs(u_star) <= 1.0)
    assert np.abs(env.e1).max() < 0.5


def test_short_training_improves_over_untrained(tmp_path):
    """A seeded ~10 s run lowers the default-scenario RMS error of the untrained actor."""
    cfg = quick_config(seed=0)
    result = train(cfg)
    assert result.updates > 0 and result.weights.version == result.updates
    untrained = ActorWeights.random(CompensatorDesign(), seed=0)
    before = evaluate(untrained, steps=3000)
    after = evaluate(result.weights, steps=3000)
    assert max(after['rms_position']) < 0.5 * min(before['rms_position'])
    assert np.mean(after['rms_velocity']) < 0.5 * np.mean(before['rms_velocity'])
    # Same seed, same weights (deterministic single-threaded training).
    again = train(cfg)
    assert np.array_equal(again.weights.to_flat()[0], result.weights.to_flat()[0])


def test_train_cli_writes_loadable_checkpoint(tmp_path):
    """The train entry point writes a checkpoint the controller side can load and run."""
    out = tmp_path / 'ck.npz'
    rc = train_main(['--warm-steps', '300', '--ddpg-steps', '100', '--n-envs', '8',
                     '--output', str(out), '--no-eval', '--quiet'])
    assert rc == 0
    weights, meta = load_checkpoint(str(out))
    assert meta['law_gains'] == LAW_GAINS and meta['updates'] > 0
    assert 'train --warm-steps 300' in meta['command']
    sc = load_scenario()
    law = build_law(sc, 'ddpg_nnftsmc', meta['law_gains'])
    law.set_compensator(Compensator(weights, law.nominal, sc.dt))
    ep = run_episode(sc, law, steps=200)
    assert ep.diverged_at is None and np.all(np.isfinite(ep.tau))
