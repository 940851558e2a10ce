"""
The actor's expert prior (residual policy learning): a = a_max tanh(a* / a_max + MLP(Gamma)).

At MLP = 0 the actor is the time-delay expert, i.e. DDPG-NNFTSMC with a zero-residual prior
actor is the law tde_nnftsmc with the same kv, lambdas and a_max (2, 6 and 7 joints); numpy
and torch compute the same actor; format 4 carries the prior and formats 1-3 are unchanged;
the weight gate never swaps a prior actor for a plain one or back.
"""

from pathlib import Path

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.learning.agent import DDPGAgent, ExpertPrior
from nnftsmc_ros.learning.compensator import (ActorWeights, Compensator, CompensatorDesign,
                                              FORMAT_VERSION_PRIOR, NumpyActors, OBS_DIM,
                                              WeightError)
from nnftsmc_ros.learning.training import LAW_GAINS, make_env, robot_config, train, TrainConfig
from nnftsmc_ros.learning.weights_auth import WeightGate
import numpy as np
import pytest
import torch

pytestmark = pytest.mark.unit

SCENARIOS = Path(__file__).resolve().parents[1] / 'config' / 'scenarios'
ARMS = [(None, 'paper_default'), ('ur5', 'ur5_default'), ('panda', 'panda_default')]


def _design(robot, n):
    """Return (design with the prior, feature scale (n, 5)) of an arm (the training recipe)."""
    if robot is None:
        design = CompensatorDesign(prior=True)
        return design, np.tile(design.feature_scale, (n, 1))
    env = make_env(robot_config(TrainConfig(), robot, prior=True), 2, seed=0)
    return env.design, env.scale


def _weights(design, scale, n, residual=0.0, seed=0):
    """Return prior actors of n joints whose last layer is ``residual`` times a random one."""
    layers = ActorWeights.random(design, seed=seed, n_joints=n).layers
    layers = [[*joint[:2], (residual * joint[2][0], residual * joint[2][1])]
              for joint in layers]
    template = ActorWeights.for_design(layers, design)
    return ActorWeights(layers, scale, template.a_max, prior=template.prior)


@pytest.mark.parametrize('robot, name', ARMS)
def test_a_zero_residual_prior_actor_is_the_tde_nnftsmc_law(robot, name):
    """
    DDPG-NNFTSMC with MLP = 0 and the prior: TDE-NNFTSMC's E_s, E_v and TV to rounding.

    Both laws send through the same output stage (:mod:`nnftsmc_ros.control.saturation`).
    """
    scenario = load_scenario(str(SCENARIOS / f'{name}.yaml'))
    ddpg = build_law(scenario, 'ddpg_nnftsmc', dict(LAW_GAINS))
    n = ddpg.n
    design, scale = _design(robot, n)
    ddpg.set_compensator(Compensator(_weights(design, scale, n), ddpg.nominal, scenario.dt))
    gains = dict(ddpg.gains, kv=list(design.kv), a_max=list(design.a_max),
                 lambda_small=design.lambda_small, lambda_large=design.lambda_large,
                 e_corner=design.e_corner)
    # The same output stage at the effort limits as well (Panda's ddpg_nnftsmc: 'allocate').
    tde = build_law(scenario, 'tde_nnftsmc', gains, saturation=ddpg.saturation)
    assert tde.saturation == ddpg.saturation
    a = run_episode(scenario, ddpg, steps=400).metrics()
    b = run_episode(scenario, tde, steps=400).metrics()
    for key in ('rms_position', 'rms_velocity', 'torque_tv_per_s'):
        assert len(a[key]) == n
        assert np.allclose(a[key], b[key], rtol=1e-9, atol=0.0), key
    assert np.any(np.abs(ddpg.compensation) > 0.0)
    # A plain actor with the same zero MLP gives a = 0 instead: the prior is what acts.
    w = _weights(design, scale, n)
    plain = ActorWeights(w.layers, w.feature_scale, w.a_max)
    assert plain.prior is None
    assert np.allclose(NumpyActors(plain).forward(np.ones(OBS_DIM * n)), 0.0)


@pytest.mark.parametrize('robot, name', ARMS)
def test_numpy_and_torch_prior_actors_agree(robot, name):
    """The numpy actors (raw features) and the torch Actor (normalised Gamma) act the same."""
    n = 2 if robot is None else {'ur5': 6, 'panda': 7}[robot]
    design, scale = _design(robot, n)
    weights = _weights(design, scale, n, residual=1.0, seed=3)
    rng = np.random.default_rng(1)
    raw = rng.normal(0.0, 1.0, (64, n, OBS_DIM)) * np.array([0.01, 0.1, 0.01, 5.0, 0.5])
    u_numpy = NumpyActors(weights).forward(raw.reshape(64, -1))
    for j in range(n):
        agent = DDPGAgent(OBS_DIM, 1, prior=ExpertPrior.of_weights(weights, j))
        agent.load_actor_arrays(weights.layers[j])
        obs = (raw[:, j] / weights.feature_scale[j]).astype(np.float32)
        u_torch = agent.act(obs)[:, 0]
        assert np.allclose(u_torch, u_numpy[:, j], atol=2e-5), j
        z = agent.actor.prior.logit(torch.as_tensor(obs)).numpy()[:, 0]
        assert np.max(np.abs(z)) > 0.05  # the prior matters on these states
        # Round trip: agent -> weights keeps the prior.
        back = ActorWeights.from_agents([agent], weights.feature_scale[j:j + 1],
                                        weights.a_max[j:j + 1], prior=weights.prior[j:j + 1])
        assert ExpertPrior.of_weights(back, 0) == agent.prior


def test_format_4_round_trip_and_formats_1_to_3_unchanged():
    """The prior rides in j{j}/prior blocks after the others; a plain actor stays format 1."""
    design, scale = _design(None, 2)
    weights = _weights(design, scale, 2, residual=1.0)
    data, dims = weights.to_flat()
    assert data[1] == FORMAT_VERSION_PRIOR
    assert [d[0] for d in dims[-2:]] == ['j0/prior:5', 'j1/prior:5']
    back = ActorWeights.from_flat(data, dims)
    assert np.array_equal(back.prior, weights.prior)
    assert np.array_equal(back.to_flat()[0], data)
    plain = ActorWeights(weights.layers, weights.feature_scale, weights.a_max)
    p_data, p_dims = plain.to_flat()
    assert p_data[1] == 1.0 and len(p_dims) == len(dims) - 2
    assert np.array_equal(p_data[8:], data[8:len(p_data)])  # format 1's blocks, the same
    assert ActorWeights.from_flat(p_data, p_dims).prior is None
    bad = data.copy()
    bad[-1] = 0.5  # on must be 0 or 1
    with pytest.raises(WeightError, match='on must be 0 or 1'):
        ActorWeights.from_flat(bad, dims)


def test_a_prior_refuses_a_feature_clip_in_one_line():
    """The prior reads raw e1, e2, d_hat: a design or weights with a clip are refused."""
    with pytest.raises(ValueError) as info:
        CompensatorDesign(prior=True, feature_clip=(100.0,) * 5)
    assert '\n' not in str(info.value) and 'feature clip' in str(info.value)
    design, scale = _design(None, 2)
    w = _weights(design, scale, 2)
    with pytest.raises(WeightError, match='feature clip'):
        ActorWeights(w.layers, w.feature_scale, w.a_max, feature_clip=np.full((2, 5), 9.0),
                     prior=w.prior)


def test_the_gate_never_swaps_a_prior_actor_for_a_plain_one_or_back():
    """A controller running prior actors refuses plain ones (and back), accepts its own kind."""
    design, scale = _design(None, 2)
    prior = _weights(design, scale, 2, residual=1.0)
    plain = ActorWeights(prior.layers, prior.feature_scale, prior.a_max, version=1)
    for reference, other in ((prior, plain), (plain, prior)):
        gate = WeightGate(reference, allow_unsigned=True)
        data, dims = other.with_layers(other.layers, version=5).to_flat()
        verdict = gate.check(data, dims)
        assert verdict.weights is None and verdict.kind == 'shape', verdict.reason
        assert 'prior' in verdict.reason and '\n' not in verdict.reason
        data, dims = reference.with_layers(reference.layers, version=5).to_flat()
        assert gate.check(data, dims).weights is not None
    # Prior constants other than the running ones are refused too.
    changed = prior.prior.copy()
    changed[0, 0] *= 2.0
    other = ActorWeights(prior.layers, prior.feature_scale, prior.a_max, 7, prior=changed)
    gate = WeightGate(prior, allow_unsigned=True)
    verdict = gate.check(*other.to_flat())
    assert verdict.weights is None and 'prior' in verdict.reason


def test_the_live_trainer_keeps_the_prior_weights_to_agents_to_weights(tmp_path):
    """A prior checkpoint through OnlineTrainer: its published weights have the same prior."""
    from nnftsmc_ros.learning.compensator import save_checkpoint
    from nnftsmc_ros.learning.online import OnlineConfig, OnlineTrainer
    design, scale = _design('ur5', 6)
    weights = _weights(design, scale, 6, residual=1.0, seed=5)
    path = tmp_path / 'ddpg_compensator_ur5.npz'
    save_checkpoint(str(path), weights, {'robot': 'ur5'})
    config = OnlineConfig(scenario_file=str(SCENARIOS / 'ur5_default.yaml'))
    trainer = OnlineTrainer(config, checkpoint_in=str(path))
    assert all(agent.prior is not None for agent in trainer.agents)
    back = trainer.weights()
    assert np.array_equal(back.prior, weights.prior)
    for a, b in zip(back.layers, weights.layers):
        for (wa, ba), (wb, bb) in zip(a, b):
            assert np.allclose(wa, wb, atol=1e-6) and np.allclose(ba, bb, atol=1e-6)
    assert trainer.training_weights().prior is not None
    # The agents' actions are the numpy actors' on the same (normalised) state.
    raw = np.full((1, 6 * OBS_DIM), 0.002)
    u = NumpyActors(back).forward(raw)[0]
    gamma = raw.reshape(6, OBS_DIM) / back.feature_scale
    u_agents = [trainer.agents[j].act(gamma[j:j + 1])[0, 0] for j in range(6)]
    assert np.allclose(u_agents, u, atol=2e-5)


def test_the_folded_tick_prior_is_prior_logit():
    """The numpy actors' one-product prior is prior_logit's formula; an off joint gives 0."""
    from nnftsmc_ros.arm.dynamics import ARRAY_OPS
    from nnftsmc_ros.learning.compensator import prior_logit, PriorConstants
    design, scale = _design('panda', 7)
    w = _weights(design, scale, 7)
    rows = w.prior.copy()
    rows[6, 4] = 0.0  # joint 7's prior off
    w = ActorWeights(w.layers, w.feature_scale, w.a_max, prior=rows)
    raw = np.random.default_rng(2).normal(0.0, 0.02, (50, 7, OBS_DIM)) * [1, 5, 1, 500, 1]
    z = NumpyActors(w).prior_logit(raw.reshape(50, -1))
    want = prior_logit(raw[..., 0], raw[..., 1], raw[..., 3], rows[:, 0],
                       PriorConstants(rows[:, 1], rows[:, 2], rows[:, 3]), w.a_max, ARRAY_OPS)
    assert np.allclose(z[:, :6], want[:, :6], rtol=1e-12, atol=1e-12)
    assert np.all(z[:, 6] == 0.0) and np.max(np.abs(want[:, :6])) > 0.1
    one = NumpyActors(w).prior_logit(raw[0].ravel())
    assert np.allclose(one, z[0], rtol=1e-13, atol=1e-15)


def test_urdf_training_starts_as_the_expert_and_validates_it_at_tick_0():
    """The recipe's residual actors act as env.expert() at first; tick 0 is a candidate."""
    from dataclasses import replace
    from nnftsmc_ros.learning import training
    config = robot_config(training.quick_config(
        n_envs=4, warm_steps=40, ddpg_steps=10, critic_warmup=2, batch_size=32,
        buffer_size=2000, validate_every=10, validation_arms=2, validation_s=0.02), 'ur5',
        prior=True)
    config = replace(config, robot_ranges=replace(config.robot_ranges, payload_groups=2))
    assert config.design.prior and config.validation == 'per_arm'
    env = make_env(config, 4, seed=0)
    obs = env.reset()
    agents = [DDPGAgent(OBS_DIM, 1, seed=j) for j in range(env.joints)]
    for agent, prior in zip(agents, env.priors()):
        agent.set_prior(prior)
        agent.zero_residual()
    for _ in range(5):
        u = training._act(agents, obs)
        assert np.allclose(u, env.expert(), atol=2e-5)
        obs, _, _ = env.step(u)
    assert np.max(np.abs(env.expert())) > 1e-3  # the expert acts on these states
    result = train(config)
    assert result.log[0]['tick'] == 0 and result.log[0]['validation_cost'] == 1.0
    assert result.weights.prior is not None
    assert 'selected_tick' in result.log[-1]
