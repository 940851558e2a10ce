"""A short seeded training run: the trained compensator beats the untrained one."""

from nnftsmc_ros.arm.dynamics import ArmParameters, ARRAY_OPS, NominalModel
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


def test_vec_arms_with_a_torque_limit_clamp_and_estimate_from_the_applied_torque():
    """
    With a torque limit the training arms are clamped and d_hat comes from what was applied.

    A low (60 N m) limit: the arms never get more than the limit, and their time-delay
    estimate stays within a few N m of the D implied by the applied torque, while an
    estimate from the command would be off by the clipped excess (> 100 N m here).
    """
    cfg = quick_config()
    env = VecArms(8, cfg.dt, cfg.design, cfg.law_gains, cfg.randomisation, cfg.reward, 5,
                  torque_limit=(60.0, 60.0))
    env.reset()
    clipped = 0
    worst = excess = 0.0
    for _ in range(300):
        x = env.plant.x
        u = env.expert()
        command = env.tau_base + env.a_max * u
        env.step(u)
        assert np.all(np.abs(env.tau_prev) <= 60.0)
        clipped += int(np.sum(np.abs(command) > 60.0))
        excess = max(excess, float(np.abs(command - env.tau_prev).max()))
        # True D over the tick just applied (rho^ = (1 + err) rho: compare in the plant's
        # own model, where D_tde - D = the nominal-model error times the acceleration).
        acc = env.plant.model.acceleration(*x, env.tau_prev[:, 0], env.tau_prev[:, 1],
                                           ops=ARRAY_OPS)
        m11, m12, m22, cd1, cd2 = env.nominal.terms(x[1], x[2], x[3], ARRAY_OPS)
        implied = np.stack([env.tau_prev[:, 0] - m11 * acc[0] - m12 * acc[1] - cd1,
                            env.tau_prev[:, 1] - m12 * acc[0] - m22 * acc[1] - cd2], axis=1)
        worst = max(worst, float(np.abs(env.d_hat - implied).max()))
    assert clipped > 100 and excess > 100.0
    assert worst < 10.0


def test_train_cli_torque_limit(tmp_path):
    """--torque-limit: one number or two (N m), recorded in the checkpoint; others refused."""
    out = tmp_path / 'ck.npz'
    assert train_main(['--warm-steps', '200', '--ddpg-steps', '0', '--n-envs', '4',
                       '--torque-limit', '400', '200', '--output', str(out), '--no-eval',
                       '--quiet']) == 0
    _, meta = load_checkpoint(str(out))
    assert meta['config']['torque_limit'] == [400.0, 200.0]
    for bad in (['1', '2', '3'], ['0'], ['nan']):
        with pytest.raises(ValueError, match='--torque-limit'):
            train_main(['--warm-steps', '10', '--torque-limit', *bad, '--output',
                        str(out), '--quiet'])


def test_train_cli_lambda_large(tmp_path):
    """--lambda-large sets the design's far slope (1/s) of the expert and the checkpoint."""
    out = tmp_path / 'ck.npz'
    assert CompensatorDesign().lambda_large == 1.5
    assert train_main(['--warm-steps', '200', '--ddpg-steps', '0', '--n-envs', '4',
                       '--lambda-large', '6', '--output', str(out), '--no-eval',
                       '--quiet']) == 0
    _, meta = load_checkpoint(str(out))
    assert meta['config']['design']['lambda_large'] == 6.0
    assert CompensatorDesign.from_dict(meta['config']['design']) == CompensatorDesign(
        lambda_large=6.0)
    for bad in ('nan', 'inf', '-1'):
        with pytest.raises(ValueError, match='--lambda-large'):
            train_main(['--warm-steps', '10', '--lambda-large', bad, '--output', str(out),
                        '--quiet'])
