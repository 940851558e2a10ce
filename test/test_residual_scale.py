"""
The residual's per-joint output scale c_j and the per-arm validation cost (issue 22, accuracy).

z_j = z_prior_j + c_j MLP_j(Gamma_j) on the torch side; exported weights carry c_j folded into
the last layer, so the numpy actors and the weight format see a plain residual; weights ->
agent divides it out again.  The per-arm cost sees a change on one arm that an RMS over all
arms hides; the expert (tick 0) wins when nothing beats it by the selection margin.
"""

from dataclasses import replace

from nnftsmc_ros.learning import training
from nnftsmc_ros.learning.agent import DDPGAgent, ExpertPrior
from nnftsmc_ros.learning.compensator import ActorWeights, NumpyActors, OBS_DIM
from nnftsmc_ros.learning.training import (make_env, per_arm_cost, per_joint_cost,
                                           residual_scales, robot_config, TrainConfig,
                                           ValidationRun)
import numpy as np
import pytest
import torch
from torch import nn

pytestmark = pytest.mark.unit

#: A joint's prior (kv, lambda_small, lambda_large, e_corner, a_max, scales of e1, e2, d_hat).
PRIOR = ExpertPrior(40.0, 200.0, 5.0, 0.05, 87.0, 0.01, 0.1, 87.0 / 8.0)


def _agent(c, seed=0):
    """Return an agent with PRIOR and residual scale c whose last layer is not zero."""
    agent = DDPGAgent(OBS_DIM, 1, seed=seed, prior=PRIOR._replace(residual_scale=c))
    last = [m for m in agent.actor.net if isinstance(m, nn.Linear)][-1]
    with torch.no_grad():
        last.weight.mul_(3.0)
        last.bias.fill_(0.2)
    return agent


def _obs(n=256):
    rng = np.random.default_rng(4)
    return rng.normal(0.0, 1.0, (n, OBS_DIM)).astype(np.float32)


def test_the_scale_is_folded_into_the_exported_last_layer_and_divided_out_on_load():
    """The arrays hold c W3, c b3; a c = 1 agent and a c agent built from them act the same."""
    c = 0.0084
    agent = _agent(c)
    last = [m for m in agent.actor.net if isinstance(m, nn.Linear)][-1]
    arrays = agent.actor_arrays()
    assert np.array_equal(arrays[-1][0], c * last.weight.detach().double().numpy())
    assert np.array_equal(arrays[-1][1], c * last.bias.detach().double().numpy())
    for (w, b), m in zip(arrays[:-1], [m for m in agent.actor.net if isinstance(m, nn.Linear)]):
        assert np.array_equal(w, m.weight.detach().double().numpy())
    obs = _obs()
    want = agent.act(obs)
    plain = DDPGAgent(OBS_DIM, 1, seed=5, prior=PRIOR)  # c = 1: the live trainer's agents
    plain.load_actor_arrays(arrays)
    again = DDPGAgent(OBS_DIM, 1, seed=6, prior=PRIOR._replace(residual_scale=c))
    again.load_actor_arrays(arrays)
    residual = agent.actor.logits(torch.as_tensor(obs)) - PRIOR.logit(torch.as_tensor(obs))
    assert float(residual.detach().abs().max()) > 1e-3  # the residual acts on these states
    assert np.allclose(plain.act(obs), want, rtol=0.0, atol=1e-6)
    assert np.allclose(again.act(obs), want, rtol=0.0, atol=1e-6)
    for (w0, b0), (w1, b1) in zip(arrays, again.actor_arrays()):
        assert np.allclose(w1, w0, rtol=1e-6, atol=0.0)
        assert np.allclose(b1, b0, rtol=1e-6, atol=0.0)
    # The scale never reaches what is stored: weights rebuild a c = 1 prior.
    assert ExpertPrior.of_row((40.0, 200.0, 5.0, 0.05, 1.0), (0.01, 0.1, 0.01, 87.0 / 8.0, 1.0),
                              87.0).residual_scale == 1.0


def test_an_agent_with_scale_1_keeps_the_exported_weights_exactly():
    """Loading float32 arrays into a c = 1 prior agent and exporting them is the identity."""
    arrays = _agent(0.05).actor_arrays()
    arrays = [(w.astype(np.float32).astype(np.float64), b.astype(np.float32).astype(np.float64))
              for w, b in arrays]
    for prior in (PRIOR, None):
        agent = DDPGAgent(OBS_DIM, 1, seed=1, prior=prior)
        agent.load_actor_arrays(arrays)
        for (w0, b0), (w1, b1) in zip(arrays, agent.actor_arrays()):
            assert np.array_equal(w0, w1) and np.array_equal(b0, b1)


def test_numpy_actors_of_exported_scaled_agents_act_as_the_torch_agents():
    """UR5's six scaled residual agents -> ActorWeights -> NumpyActors: the same action."""
    env = make_env(robot_config(TrainConfig(), 'ur5', prior=True), 2, seed=0)
    n = env.joints
    scales = np.linspace(0.01, 0.09, n)
    agents = []
    for j, prior in enumerate(env.priors()):
        agent = DDPGAgent(OBS_DIM, 1, seed=j, prior=prior._replace(residual_scale=scales[j]))
        last = [m for m in agent.actor.net if isinstance(m, nn.Linear)][-1]
        with torch.no_grad():
            last.weight.mul_(20.0)  # a residual that matters after the scale
        agents.append(agent)
    weights = env.weights(agents)
    rng = np.random.default_rng(2)
    raw = rng.normal(0.0, 1.0, (64, n, OBS_DIM)) * np.array([0.01, 0.1, 0.01, 5.0, 0.5])
    u_numpy = NumpyActors(weights).forward(raw.reshape(64, -1))
    for j, agent in enumerate(agents):
        obs = (raw[:, j] / weights.feature_scale[j]).astype(np.float32)
        assert np.allclose(agent.act(obs)[:, 0], u_numpy[:, j], atol=2e-5), j
    plain = [DDPGAgent(OBS_DIM, 1, prior=prior) for prior in env.priors()]
    for agent, layers in zip(plain, weights.layers):
        agent.load_actor_arrays(layers)
    assert isinstance(weights, ActorWeights) and weights.prior is not None
    again = env.weights(plain)
    for a, b in zip(again.layers, weights.layers):
        for (w0, b0), (w1, b1) in zip(a, b):
            assert np.allclose(w0, w1, rtol=1e-6, atol=1e-12)


def _run(e1, e2, tv):
    """Return a ValidationRun of per-arm arrays (arms, n) (the per-joint RMS over all arms)."""
    e1, e2, tv = (np.asarray(x, dtype=float) for x in (e1, e2, tv))
    return ValidationRun(np.sqrt((e1 ** 2).mean(0)), np.sqrt((e2 ** 2).mean(0)), 0.0, e1, e2, tv)


def test_the_per_arm_cost_sees_one_arm_that_the_rms_over_arms_hides():
    """31 arms 0.4 rad off, one on the reference: that arm's e1 x 10 is seen per arm only."""
    arms, n = 32, 3
    e1 = np.full((arms, n), 0.1)
    e1[0] = 1e-5
    e2 = np.full((arms, n), 0.5)
    e2[0] = 1e-4
    tv = np.full((arms, n), 50.0)
    ref = _run(e1, e2, tv)
    assert per_arm_cost(ref, ref, 0.25) == 1.0
    worse = e1.copy()
    worse[0, 2] *= 10.0
    run = _run(worse, e2, tv)
    rms_cost = per_joint_cost((run.rms_e1, run.rms_e2), (ref.rms_e1, ref.rms_e2))
    assert rms_cost - 1.0 < 1e-6  # the RMS over all arms does not move
    w = 0.25
    assert per_arm_cost(run, ref, w) == pytest.approx(1.0 + (1.0 - w) * 0.5 * 9.0 / (arms * n))
    assert per_arm_cost(run, ref, 0.0) == pytest.approx(1.0 + 0.5 * 9.0 / (arms * n))
    chatter = tv.copy()
    chatter[0, 2] = 50.0 * 100.0
    run = _run(e1, e2, chatter)
    assert per_arm_cost(run, ref, 0.0) == 1.0  # tracking only: blind to the TV
    assert per_arm_cost(run, ref, w) == pytest.approx(1.0 + w * 99.0 / (arms * n))
    still = e1.copy()
    still[1, 0] = 0.0  # on its reference in both runs: a ratio of 1, not 0 / 0
    assert per_arm_cost(_run(still, e2, tv), _run(still, e2, tv), w) == 1.0
    nan = _run(np.where(e1 == e1[0, 0], np.nan, e1), e2, tv)
    assert per_arm_cost(nan, ref, w) > 1e3  # a diverged arm is never selected


def test_residual_scales_are_the_experts_median_action_and_ones_without():
    """'expert_median': deterministic, in (0, 1], one per joint; 'none': ones; else refused."""
    config = robot_config(TrainConfig(), 'ur5', prior=True)
    assert config.residual_scale == 'expert_median' and config.validation == 'per_arm'
    config = replace(config, robot_ranges=replace(config.robot_ranges, payload_groups=2))
    c = residual_scales(config, arms=4, seconds=0.03)
    assert c.shape == (6,) and np.all(c > 0.0) and np.all(c <= 1.0)
    assert np.array_equal(c, residual_scales(config, arms=4, seconds=0.03))
    assert not np.allclose(c, c[0])  # per joint
    none = replace(config, residual_scale='none')
    assert np.array_equal(residual_scales(none, arms=4, seconds=0.03), np.ones(6))
    with pytest.raises(ValueError, match="residual_scale must be 'none' or 'expert_median'"):
        residual_scales(replace(config, residual_scale='rms'), arms=4, seconds=0.03)
    plain = robot_config(TrainConfig(), 'ur5')
    assert (plain.residual_scale, plain.validation) == ('none', 'absolute')


def test_the_expert_at_tick_0_is_kept_unless_beaten_by_the_margin():
    """A huge selection margin keeps tick 0: the weights are the zero residual (the expert)."""
    config = robot_config(training.quick_config(
        n_envs=4, warm_steps=40, ddpg_steps=10, critic_warmup=2, batch_size=32,
        buffer_size=2000, validate_every=10, validation_arms=2, validation_s=0.02), 'ur5',
        prior=True)
    config = replace(config, robot_ranges=replace(config.robot_ranges, payload_groups=2),
                     selection_margin=1e9)
    result = train_quiet(config)
    assert result.log[0]['tick'] == 0 and result.log[0]['validation_cost'] == 1.0
    assert len(result.log[0]['residual_scale']) == 6
    validated = [e for e in result.log[1:] if 'validation_cost' in e and 'tick' in e]
    assert validated and all('validation_tracking' in e for e in validated)
    assert result.log[-1]['selected_tick'] == 0
    for joint in result.weights.layers:
        assert not np.any(joint[-1][0]) and not np.any(joint[-1][1])
    # The trained residuals are not zero: the margin is what kept the expert.
    assert any(np.any(a.actor_arrays()[-1][0]) for a in result.agents)


def train_quiet(config):
    """Run :func:`training.train` without progress output."""
    return training.train(config)


def test_joint_picks_keep_each_joints_best_actor_and_rebuild_it():
    """Joint 0 improves at tick 10, joint 1 never by the margin: the mix acts so."""
    agents = [_agent(0.05, seed=1), _agent(0.02, seed=2)]
    picks = training.JointPicks(agents, margin=0.01)
    start = [a.actor_arrays() for a in agents]
    for agent in agents:  # training moves both joints' actors
        last = [m for m in agent.actor.net if isinstance(m, nn.Linear)][-1]
        with torch.no_grad():
            last.bias.add_(1.0)
    picks.offer([0.9, 0.995], 10, agents)
    picks.offer([0.95, 1.2], 20, agents)
    assert picks.ticks == [10, 0]
    mixed = picks.agents(agents)
    obs = _obs(32)
    assert np.allclose(mixed[0].act(obs), agents[0].act(obs), atol=1e-6)
    back = mixed[1].actor_arrays()
    assert all(np.allclose(w0, w1, rtol=1e-6) for (w0, _), (w1, _) in zip(start[1], back))
    assert not np.allclose(mixed[1].act(obs), agents[1].act(obs), atol=1e-3)
    assert mixed[0] is not agents[0]  # copies: the trained agents are unchanged
