"""The closed-loop RL stage (nnftsmc_ros.learning.rl) and the TD3 options of the agent."""

from dataclasses import replace

from nnftsmc_ros.learning.agent import DDPGAgent, DDPGConfig
from nnftsmc_ros.learning.compensator import ActorWeights, CompensatorDesign
from nnftsmc_ros.learning.replay import Batch
from nnftsmc_ros.learning.rl import (closed_loop_reward, curriculum_ranges, NStep,
                                     quick_rl_config, RLReward, run_decision, train_rl)
from nnftsmc_ros.learning.training import quick_config, train, VecArms
import numpy as np
import pytest
import torch

pytestmark = pytest.mark.unit


def test_closed_loop_reward_by_hand():
    """Reward r = -c (w_e1 h(e1/s1) + w_e2 h(e2/s2) + w_du (du/s_du)^2 + w_eff relu(|u|-b)^2)."""
    w = RLReward(e1=1.0, e1_scale=0.01, e2=0.1, e2_scale=0.1, du=0.5, du_scale=0.01,
                 effort=10.0, u_bound=0.9, form='square', scale=0.1)
    # e1 = 0.02 rad -> 4; e2 = 0.3 rad/s -> 0.1 * 9; du = 0.02 -> 0.5 * 4; |u| = 0.95 -> 10 *
    # 0.0025.
    r = closed_loop_reward(0.02, 0.3, 0.95, 0.93, w)
    assert r == pytest.approx(-0.1 * (4.0 + 0.9 + 2.0 + 0.025))
    h = closed_loop_reward(0.02, 0.0, 0.0, 0.0, replace(w, form='huber'))
    assert h == pytest.approx(-0.1 * (np.sqrt(5.0) - 1.0))
    assert closed_loop_reward(0.0, 0.0, 0.5, 0.5, w) == 0.0
    with pytest.raises(ValueError):
        closed_loop_reward(0.0, 0.0, 0.0, 0.0, replace(w, form='cubic'))


def test_n_step_return_by_hand():
    """With n = 3, gamma = 0.9: R_0 = 1 + 0.9 * 2 + 0.81 * 3, bootstrapped with 0.729."""
    ns = NStep(3, 0.9)
    assert ns.push('o0', 'u0', np.array([1.0])) is None
    assert ns.push('o1', 'u1', np.array([2.0])) is None
    obs, u, ret, disc = ns.push('o2', 'u2', np.array([3.0]))
    assert (obs, u) == ('o0', 'u0')
    assert ret[0] == pytest.approx(1.0 + 1.8 + 2.43) and disc == pytest.approx(0.729)
    obs, _, ret, _ = ns.push('o3', 'u3', np.array([4.0]))
    assert obs == 'o1' and ret[0] == pytest.approx(2.0 + 2.7 + 3.24)
    ns.clear()
    assert ns.push('o4', 'u4', np.array([5.0])) is None
    with pytest.raises(ValueError):
        NStep(0, 0.9)


def _batch(n=8, seed=0):
    rng = np.random.default_rng(seed)
    f = np.float32
    return Batch(obs=rng.normal(size=(n, 5)).astype(f),
                 actions=rng.uniform(-1, 1, (n, 1)).astype(f),
                 rewards=rng.normal(size=(n, 1)).astype(f),
                 next_obs=rng.normal(size=(n, 5)).astype(f), dones=np.zeros((n, 1), f),
                 aux=None)


def test_per_sample_discount_in_the_bellman_target():
    """A per-sample discount replaces gamma: y = r + discount Q'(s', mu'(s'))."""
    agent = DDPGAgent(5, 1, DDPGConfig(gamma=0.9), seed=0)
    b = _batch()
    t = [torch.as_tensor(x) for x in (b.rewards, b.next_obs, b.dones)]
    disc = torch.full((8, 1), 0.5)
    with torch.no_grad():
        q = agent.critic_target(t[1], agent.actor_target(t[1]))
    assert torch.allclose(agent.bellman_target(*t, disc), t[0] + 0.5 * q)
    assert torch.allclose(agent.bellman_target(*t), t[0] + 0.9 * q)


def test_twin_critics_take_the_smaller_target_and_round_trip():
    """TD3 clipped double Q; off by default (the paper's single critic, same seeded init)."""
    plain = DDPGAgent(5, 1, DDPGConfig(), seed=3)
    twin = DDPGAgent(5, 1, DDPGConfig(twin_critics=True), seed=3)
    assert plain.critic2 is None and twin.critic2 is not None
    for a, b in zip(plain.actor.parameters(), twin.actor.parameters()):
        assert torch.equal(a, b)
    b = _batch()
    t = [torch.as_tensor(x) for x in (b.rewards, b.next_obs, b.dones)]
    with torch.no_grad():
        a2 = twin.actor_target(t[1])
        q1 = twin.critic_target(t[1], a2)
        q2 = twin.critic2_target(t[1], a2)
    want = t[0] + 0.9 * torch.minimum(q1, q2)
    assert torch.allclose(twin.bellman_target(*t), want)
    assert not torch.allclose(q1, q2)
    info = twin.update(b, discount=np.full(8, 0.5), bc_target=np.zeros((8, 1)))
    assert np.isfinite(info.critic_loss) and np.isfinite(info.actor_loss)
    again = DDPGAgent.from_state_dict(twin.state_dict())
    for p, q in zip(again.critic2.parameters(), twin.critic2.parameters()):
        assert torch.equal(p, q)


def test_bc_target_pulls_the_actor_toward_it():
    """bc_target replaces batch.aux: a large BC weight moves mu toward the target."""
    agent = DDPGAgent(5, 1, DDPGConfig(bc_weight=100.0, actor_lr=1e-2), seed=1)
    b = _batch(64)
    target = np.full((64, 1), 0.5, dtype=np.float32)
    before = agent.actor_mse(b.obs, target)
    for _ in range(50):
        agent.update(b, bc_target=target)
    assert agent.actor_mse(b.obs, target) < 0.2 * before


def test_action_repeat_holds_the_action_and_sums_the_reward():
    """Action repeat: k ticks with the same u; r = the sum of the per-tick closed-loop rewards."""
    design = CompensatorDesign()
    cfg = quick_config()
    mk = (lambda: VecArms(4, 0.001, design, cfg.law_gains, cfg.randomisation, cfg.reward,
                          seed=5))
    env, ref = mk(), mk()
    env.reset()
    ref.reset()
    u = np.full((4, 2), 0.1)
    w = RLReward()
    obs, r = run_decision(env, u, 5, w)
    total, u_prev = np.zeros((4, 2)), ref.u_prev
    for _ in range(5):
        o, _, _ = ref.step(u)
        total += closed_loop_reward(ref.e1, ref.e2, u, u_prev, w)
        u_prev = u
    assert env.k == 5 and np.allclose(r, total) and np.allclose(obs, o)
    assert np.all(env.u_prev == 0.1)


def test_curriculum_moves_from_start_to_end_ranges():
    cfg = quick_rl_config(initial_error=(0.2, 1.0), payload=((0.9, 1.1), (0.5, 1.5)),
                          curriculum=0.5)
    assert curriculum_ranges(cfg, 0.0).initial_error == pytest.approx(0.2)
    mid = curriculum_ranges(cfg, 0.25)
    assert mid.initial_error == pytest.approx(0.6) and mid.payload == pytest.approx((0.7, 1.3))
    assert curriculum_ranges(cfg, 0.9).payload == pytest.approx((0.5, 1.5))


def test_tiny_rl_run_keeps_the_best_validated_actor_and_is_seeded():
    """TD3 + n-step + action repeat + decaying BC on a tiny run: no worse than the start."""
    start = train(quick_config(n_envs=8, warm_steps=300, ddpg_steps=0)).weights
    cfg = quick_rl_config(decision_period=2, n_step=3, steps=400)
    result = train_rl(cfg, start=start)
    vals = [e['validation']['cost'] for e in result.log if 'validation' in e]
    last = result.log[-1]
    assert len(vals) >= 2
    if last.get('per_joint'):
        # Each joint's best actor, validated together, beat every single validation.
        assert last['validation_cost'] < min(vals)
        assert last['combined_validation']['cost'] == last['validation_cost']
    else:
        assert last['validation_cost'] == pytest.approx(min(vals))
    plain = train_rl(replace(cfg, per_joint_select=False), start=start)
    assert plain.log[-1]['validation_cost'] == pytest.approx(min(vals))
    assert result.env_ticks == 400 and result.updates > cfg.critic_warmup
    bc = [e['bc_weight'] for e in result.log if 'bc_weight' in e]
    assert bc[0] == cfg.bc_start and bc[-1] < bc[0]
    again = train_rl(cfg, start=start)
    assert np.array_equal(again.weights.to_flat()[0], result.weights.to_flat()[0])
    # From untrained actors (pure RL) the stage runs as well.
    pure = train_rl(replace(cfg, bc_start=0.0), start=ActorWeights.random(seed=0))
    assert np.all(np.isfinite(pure.weights.to_flat()[0]))


def test_train_cli_runs_the_rl_stage_and_logs_curves(tmp_path):
    """``train --rl-steps`` writes a checkpoint with the RL log (validation E_s per entry)."""
    from nnftsmc_ros.learning.compensator import load_checkpoint
    from nnftsmc_ros.tools.rl_curves import curve
    from nnftsmc_ros.tools.train import main as train_main
    out = tmp_path / 'rl.npz'
    rc = train_main(['--warm-steps', '200', '--ddpg-steps', '0', '--n-envs', '8',
                     '--rl-steps', '120', '--rl-validate-every', '60', '--rl-critic-warmup',
                     '10', '--rl-n-step', '2', '--rl-decision-period', '2', '--rl-validation-arms',
                     '4', '--rl-validation-s', '0.2', '--output',
                     str(out), '--no-eval', '--quiet'])
    assert rc == 0
    weights, meta = load_checkpoint(str(out))
    assert meta['rl']['config']['decision_period'] == 2 and meta['rl']['env_ticks'] == 120
    steps, wall, es, _ = curve(meta)
    assert steps.size >= 2 and steps[0] == 0 and wall[0] == 0 and np.all(np.diff(wall) >= 0)
    assert np.all(np.isfinite(es))


def test_rl_eval_settling_time_and_goal_checks():
    """The evaluation's settling time and goal arithmetic on hand-made numbers."""
    from nnftsmc_ros.arm.scenario import load_scenario
    from nnftsmc_ros.tools.rl_eval import goal_checks, settling_time
    t = np.arange(6) * 0.1
    assert settling_time(t, [0.5, 0.2, 0.005, 0.02, 0.001, 0.0]) == pytest.approx(0.4)
    assert settling_time(t, [0.5, 0.2, 0.005, 0.02, 0.001, 0.3]) is None
    assert settling_time(t, np.zeros(6)) == 0.0

    def m(es, ev=(0.1, 0.1), tv=(100.0, 100.0)):
        return {'rms_position': list(es), 'rms_velocity': list(ev),
                'torque_tv_per_s': list(tv), 'settle_s': [0.1, 0.1],
                'max_abs_tau': [10.0, 10.0]}
    rows = {'a': {'ddpg_nnftsmc': m((0.006, 0.006)), 'tde_nnftsmc': m((0.010, 0.010)),
                  'tsmc': m((0.05, 0.05))},
            'b': {'ddpg_nnftsmc': m((0.012, 0.004)), 'tde_nnftsmc': m((0.010, 0.010)),
                  'tsmc': m((0.05, 0.05), ev=(0.05, 0.05))}}
    sc = load_scenario()
    got = {g: (ok, d) for g, ok, d in goal_checks(rows, {'a': sc, 'b': sc})}
    mean_es = got['mean E_s >= 25 % below tde_nnftsmc']
    assert mean_es[0] and '0.0070 vs 0.0100' in mean_es[1]
    worse = got['no scenario/joint E_s > 5 % worse than tde_nnftsmc']
    assert not worse[0] and 'b j1 +20.0 %' in worse[1]
    below = got['E_s below every other law, every scenario and joint']
    assert not below[0] and '1 of 4 lost' in below[1]
    assert got['mean E_v <= 10 % worse than tde_nnftsmc'][0]


def test_pure_rl_logit_penalty_revives_a_saturated_actor():
    """Without a BC term, rl_logit_weight pulls saturated logits back into +-logit_bound."""
    cfg = DDPGConfig(actor_lr=1e-2, logit_bound=3.0, rl_logit_weight=1.0)
    agent = DDPGAgent(5, 1, cfg, seed=2)
    b = _batch(64)
    obs = torch.as_tensor(b.obs * 200.0)  # huge features saturate the tanh
    b = b._replace(obs=b.obs * 200.0)
    with torch.no_grad():
        before = float(agent.actor.logits(obs).abs().max())
    for _ in range(100):
        agent.update(b)
    with torch.no_grad():
        after = float(agent.actor.logits(obs).abs().max())
    assert before > 10.0 and after < 0.5 * before


def test_final_init_starts_near_zero_and_leaves_the_default_init_alone():
    """final_init draws only the last layers from U[-b, b]; 0 keeps PyTorch's default init."""
    from nnftsmc_ros.learning.agent import Actor, Critic
    obs = torch.as_tensor(np.random.default_rng(3).normal(0.0, 3.0, (256, 5)),
                          dtype=torch.float32)
    default = DDPGAgent(5, 1, DDPGConfig(twin_critics=True), seed=10)
    torch.manual_seed(10)
    plain = [Actor(5, 1), Critic(5, 1)]
    small = DDPGAgent(5, 1, DDPGConfig(twin_critics=True, final_init=3e-3), seed=10)
    for net, ref in zip((default.actor, default.critic), plain):
        for p, q in zip(net.parameters(), ref.parameters()):
            assert torch.equal(p, q)  # the option off: the seeded init of before
    # PyTorch's default bound of the last actor layer is 1/sqrt(64) = 0.125.
    with torch.no_grad():
        assert float(default.actor.net[4].weight.abs().max()) > 0.03
        assert float(default.actor(obs).abs().max()) > 0.3
        mu = small.actor(obs)
        q = torch.cat([c(obs, mu) for c in (small.critic, small.critic2)])
        hidden = small.actor.net[:4](obs)
    # |z| <= b (||h||_1 + 1) for the last layer z = W h + c drawn from U[-b, b].
    assert torch.all(mu.abs() <= 3e-3 * (hidden.abs().sum(-1, keepdim=True) + 1.0))
    assert float(mu.abs().max()) < 0.05 and float(q.abs().max()) < 0.05
    for net in (small.actor, small.critic, small.critic2):
        last = [m for m in net.net if isinstance(m, torch.nn.Linear)][-1]
        w, c = last.weight.detach(), last.bias.detach()
        assert float(w.abs().max()) <= 3e-3 and float(c.abs().max()) <= 3e-3
    # The hidden layers are drawn as without the option; the targets copy the networks.
    for a, b in ((small.actor, default.actor), (small.critic, default.critic)):
        assert torch.equal(a.net[0].weight, b.net[0].weight)
        assert torch.equal(a.net[2].weight, b.net[2].weight)
    for net, target in ((small.actor, small.actor_target), (small.critic, small.critic_target),
                        (small.critic2, small.critic2_target)):
        for p, q in zip(net.parameters(), target.parameters()):
            assert torch.equal(p, q)
    with pytest.raises(ValueError):
        DDPGAgent(5, 1, DDPGConfig(final_init=float('nan')), seed=0)


def test_train_cli_pure_rl_with_final_init_starts_from_the_base_law(tmp_path):
    """``--warm-steps 0 --ddpg-steps 0 --rl-final-init``: untrained actors near a = 0."""
    from nnftsmc_ros.learning.compensator import load_checkpoint
    from nnftsmc_ros.tools.train import main as train_main
    common = ['--warm-steps', '0', '--ddpg-steps', '0', '--n-envs', '8', '--rl-steps', '80',
              '--rl-validate-every', '0', '--rl-critic-warmup', '10', '--rl-n-step', '2',
              '--rl-validation-arms', '4', '--rl-validation-s', '1', '--rl-bc-start', '0',
              '--rl-initial-error', '0', '0', '--no-eval', '--quiet']
    first = {}
    for bound in ('0', '3e-3'):
        out = tmp_path / f'pure_{bound}.npz'
        assert train_main(common + ['--rl-final-init', bound, '--output', str(out)]) == 0
        _, meta = load_checkpoint(str(out))
        assert meta['rl']['start'] == 'untrained'
        assert meta['rl']['config']['agent']['final_init'] == float(bound)
        first[bound] = meta['rl']['log'][0]['validation']['E_s']
    # PyTorch's init saturates joint 1 (a ~ +-400 N m drives it away); U[-3e-3, 3e-3] does
    # not: the untrained actor tracks about as the base law does.
    assert first['0'][0] > 0.05 and first['3e-3'][0] < 0.2 * first['0'][0]
    with pytest.raises(ValueError, match='rl-final-init'):
        train_main(common + ['--rl-final-init', '-1', '--output', str(tmp_path / 'x.npz')])
