"""
DDPG agents of the compensator (paper section 3.2, eq. 23-27), in PyTorch.

One lightweight agent per joint, as the paper sets it up: an actor mu(Gamma | theta_mu) with two
hidden layers of 32 and 64 units and a bounded output, and a critic Q(Gamma, a | theta_Q) with two
hidden layers of 32 and 32 units, each with a target copy updated softly (eq. 26).

Actions here are normalised: the actor outputs tanh(.) in [-1, 1] and the compensator scales it
by the joint's bound a_max (N m), so a = a_max tanh(.) is the torque that enters the law. The
exploration noise of eq. 27 is added to the normalised action during training only.

The core imports no rclpy; the numpy copy used on the control tick is in
:mod:`nnftsmc_ros.learning.compensator`.
"""

import copy
from types import SimpleNamespace
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from .compensator import FEATURE_NAMES, joint_scales, prior_logit, prior_rows, PriorConstants
# The hyper-parameters are torch-free (ddpg_config.py), so that a trainer reads its
# parameters before it pays for torch; re-exported here.
from .ddpg_config import ACTOR_HIDDEN, CRITIC_HIDDEN, DDPGConfig  # noqa: F401

#: Elementary functions of :func:`.compensator.prior_logit` on torch tensors.
TORCH_OPS = SimpleNamespace(tanh=torch.tanh)
_E1, _E2, _D_HAT = (FEATURE_NAMES.index(name) for name in ('e1', 'e2', 'd_hat'))


class ExpertPrior(NamedTuple):
    """
    One joint's expert prior on the torch side: z_prior = a* / a_max from normalised Gamma.

    The constants of :func:`.compensator.prior_logit` (kv N m s/rad, lambda_small and
    lambda_large 1/s, e_corner rad, a_max N m) and the feature scales of e1 (rad), e2 (rad/s)
    and d_hat (N m) that turn Gamma back into the raw features (the prior needs them
    unclipped).  The numpy actors compute the same from the raw features
    (``NumpyActors.prior_logit``).

    ``residual_scale`` c (training only, dimensionless, > 0): the actor's residual is c times
    its MLP, z = z_prior + c MLP(Gamma) (:class:`Actor`), so that the MLP's fit floor in its
    own units is c times smaller in the joint's normalised action.  Exported weights carry c
    folded into the last layer (:meth:`DDPGAgent.module_arrays`), so the weight format, the
    numpy actors and every consumer see a plain residual (c = 1, the value rebuilt from
    weights by :meth:`of_row`).
    """

    kv: float
    lambda_small: float
    lambda_large: float
    e_corner: float
    a_max: float
    scale_e1: float
    scale_e2: float
    scale_d_hat: float
    residual_scale: float = 1.0

    @classmethod
    def of_weights(cls, weights, j):
        """Return joint j's prior of :class:`.compensator.ActorWeights` (None: none or off)."""
        if weights.prior is None:
            return None
        return cls.of_row(weights.prior[j], weights.feature_scale[j], weights.a_max[j])

    @classmethod
    def of_row(cls, row, scale, a_max):
        """
        Return the prior of a ``j{j}/prior`` row, the joint's feature scales and a_max (N m).

        None if the row's ``on`` is 0.
        """
        kv, ls, ll, ec, on = (float(v) for v in row)
        if on != 1.0:
            return None
        return cls(kv, ls, ll, ec, float(a_max), float(scale[_E1]), float(scale[_E2]),
                   float(scale[_D_HAT]))

    def logit(self, obs):
        """Return z_prior (shape (..., 1)) of normalised observations (..., obs_dim)."""
        e1 = obs[..., _E1:_E1 + 1] * self.scale_e1
        e2 = obs[..., _E2:_E2 + 1] * self.scale_e2
        d = obs[..., _D_HAT:_D_HAT + 1] * self.scale_d_hat
        return prior_logit(e1, e2, d, self.kv, PriorConstants(*self[1:4]), self.a_max,
                           TORCH_OPS)


def expert_priors(design, feature_scale, n):
    """
    Return the n joints' :class:`ExpertPrior` of a design (None per joint if it has no prior).

    ``feature_scale``: one row of :data:`.compensator.FEATURE_NAMES` divisors for every joint
    or one per joint (n, 5); the design's kv and a_max: one value or one per joint.
    """
    if not design.prior:
        return [None] * n
    rows = prior_rows(design, n)
    scale = joint_scales(feature_scale, n)
    a_max = np.broadcast_to(np.asarray(design.a_max, dtype=np.float64).ravel(), (n,))
    return [ExpertPrior.of_row(rows[j], scale[j], a_max[j]) for j in range(n)]


class Actor(nn.Module):
    """
    Deterministic policy mu(Gamma | theta_mu): Gamma -> a in [-1, 1]^act_dim (eq. 25, 27).

    With an :class:`ExpertPrior` (residual policy learning, Silver et al. 2018, Johannink et
    al. 2019) the output is tanh(z_prior(Gamma) + MLP(Gamma)): at MLP = 0 the actor is the
    time-delay expert (the law tde_nnftsmc's compensation, normalised).
    """

    def __init__(self, obs_dim, act_dim=1, hidden=ACTOR_HIDDEN, prior=None):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(obs_dim, hidden[0]), nn.ReLU(),
            nn.Linear(hidden[0], hidden[1]), nn.ReLU(),
            nn.Linear(hidden[1], act_dim), nn.Tanh())
        self.prior = prior

    def forward(self, obs):
        """Return tanh(W3 relu(W2 relu(W1 Gamma + b1) + b2) + b3 [+ z_prior]), normalised."""
        if self.prior is None:
            return self.net(obs)
        return torch.tanh(self.logits(obs))

    def logits(self, obs):
        """Return the pre-activation z of the output, mu = tanh(z) (with the prior's part)."""
        z = self.net[:-1](obs)
        if self.prior is not None:
            if self.prior.residual_scale != 1.0:
                z = self.prior.residual_scale * z
            z = z + self.prior.logit(obs)
        return z

    @property
    def residual_scale(self):
        """Return the residual's output scale c (1.0: none, or a plain actor)."""
        return 1.0 if self.prior is None else float(self.prior.residual_scale)


def init_final_layer(module, bound):
    """
    Draw the last Linear layer of an :class:`Actor` or :class:`Critic` from U[-bound, bound].

    Lillicrap et al. 2016 (DDPG), section 7: the final layers of actor and critic are drawn
    from U[-3e-3, 3e-3] "to ensure the initial outputs for the policy and value estimates were
    near zero".  Here an untrained actor then outputs a = a_max tanh(~0) ~ 0 N m, i.e. it starts
    as the base NNFTSMC law.  Weights and bias, in place; returns the layer.
    """
    bound = float(bound)
    if not (np.isfinite(bound) and bound > 0.0):
        raise ValueError(f'final_init bound must be finite and > 0, got {bound!r}')
    last = [m for m in module.net if isinstance(m, nn.Linear)][-1]
    with torch.no_grad():
        last.weight.uniform_(-bound, bound)
        last.bias.uniform_(-bound, bound)
    return last


def _logit_penalty(actor, obs, bound):
    """Return mean(relu(|z| - bound)^2) of the actor's pre-activations (0 if bound <= 0)."""
    z = actor.logits(obs)
    return torch.mean(torch.relu(z.abs() - bound) ** 2)


class Critic(nn.Module):
    """Action-value Q(Gamma, a | theta_Q) of eq. 23-25 (two hidden layers, 32 and 32)."""

    def __init__(self, obs_dim, act_dim=1, hidden=CRITIC_HIDDEN):
        super().__init__()
        self.net = nn.Sequential(
            nn.Linear(obs_dim + act_dim, hidden[0]), nn.ReLU(),
            nn.Linear(hidden[0], hidden[1]), nn.ReLU(),
            nn.Linear(hidden[1], 1))

    def forward(self, obs, action):
        """Return Q(Gamma, a), shape (n, 1)."""
        return self.net(torch.cat([obs, action], dim=-1))


def soft_update(target, source, tau):
    """
    Soft (Polyak) target update of eq. 26: theta' <- tau theta + (1 - tau) theta'.

    Parameters and buffers of ``target`` are updated in place from ``source``.
    """
    with torch.no_grad():
        for tp, sp in zip(target.parameters(), source.parameters()):
            tp.mul_(1.0 - tau).add_(sp, alpha=tau)
        for tb, sb in zip(target.buffers(), source.buffers()):
            tb.copy_(sb)


class GaussianNoise:
    """Exploration noise N_t of eq. 27: independent Gaussian, std ``sigma`` (normalised units)."""

    def __init__(self, shape, sigma, seed=None):
        self.shape = tuple(np.atleast_1d(shape))
        self.sigma = float(sigma)
        self.rng = np.random.default_rng(seed)

    def reset(self):
        """Start a new episode (memoryless noise: nothing to reset)."""

    def __call__(self):
        """Return one noise sample of the configured shape."""
        return self.sigma * self.rng.standard_normal(self.shape)


class OUNoise:
    """
    Ornstein-Uhlenbeck exploration noise N_t of eq. 27 (temporally correlated).

    dx = theta (0 - x) dt + sigma sqrt(dt) dW, sampled at the control period ``dt`` (s), so
    ``sigma / sqrt(2 theta)`` is the stationary std (normalised action units).
    """

    def __init__(self, shape, sigma, theta=50.0, dt=1e-3, seed=None):
        self.shape = tuple(np.atleast_1d(shape))
        self.sigma = float(sigma)
        self.theta = float(theta)
        self.dt = float(dt)
        self.rng = np.random.default_rng(seed)
        self.x = np.zeros(self.shape)

    def reset(self):
        """Set the noise state back to zero."""
        self.x = np.zeros(self.shape)

    def __call__(self):
        """Advance one step and return the noise state."""
        self.x = (self.x - self.theta * self.x * self.dt
                  + self.sigma * np.sqrt(self.dt) * self.rng.standard_normal(self.shape))
        return self.x.copy()


class UpdateInfo(NamedTuple):
    """Diagnostics of one gradient update."""

    critic_loss: float
    """Critic MSE of eq. 24."""
    actor_loss: float
    """-mean Q(Gamma, mu(Gamma)) (the ascent direction of eq. 25), nan if the actor was frozen."""


class DDPGAgent:
    """
    One joint's DDPG agent: actor, critic, their targets and optimisers (eq. 23-27).

    ``obs_dim`` is the actor's input size (the 5 features Gamma_j of the joint).  With
    ``config.central_critic`` (off by default: the paper's agent, bit for bit) the critic is
    centralised as in MADDPG (Lowe et al. 2017, "Multi-agent actor-critic for mixed
    cooperative-competitive environments"), a departure from eq. 23-26, whose critic sees the
    joint's own Gamma_j only: the observations given to :meth:`update`, :meth:`critic_loss`,
    :meth:`bellman_target` and :meth:`critic_value` are then o = [Gamma_j, Gamma_k]
    (2 obs_dim wide, k the other joint, own features first) and::

        Q_j(o, a_j) = Q_j([Gamma_j, Gamma_k, a_j])                      (critic input 11)
        y_i = r_i + gamma (1 - done_i) Q'_j(o_i+1, mu'_j(Gamma_j,i+1))  (eq. 23)
        grad J = mean grad_a Q_j(o_i, a)|a=mu_j(Gamma_j,i) grad mu_j    (eq. 25)

    The actor (and its target, the BC terms, :meth:`act`) still read Gamma_j = o[:, :obs_dim]
    only, so the tick side and the shipped weight format are unchanged; the critics are
    training-only.  The other joint's action a_k does not enter (see ``doc/ddpg.md``).
    """

    def __init__(self, obs_dim, act_dim=1, config=DDPGConfig(), seed=None, prior=None):
        if seed is not None:
            torch.manual_seed(seed)
        self.obs_dim = int(obs_dim)
        self.act_dim = int(act_dim)
        self.config = config
        self.critic_obs_dim = self.obs_dim * (2 if config.central_critic else 1)
        """Width of the critic's observation: obs_dim, or 2 obs_dim when centralised."""
        self.actor = Actor(self.obs_dim, self.act_dim, tuple(config.actor_hidden), prior)
        self.critic = Critic(self.critic_obs_dim, self.act_dim, tuple(config.critic_hidden))
        if config.final_init != 0.0:
            # Drawn after both networks: with the option off, seeded runs are unchanged.
            init_final_layer(self.actor, config.final_init)
            init_final_layer(self.critic, config.final_init)
        self.actor_target = copy.deepcopy(self.actor)
        self.critic_target = copy.deepcopy(self.critic)
        for p in list(self.actor_target.parameters()) + list(self.critic_target.parameters()):
            p.requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=config.actor_lr)
        critic_params = list(self.critic.parameters())
        self.critic2 = self.critic2_target = None
        if config.twin_critics:
            # Created after the paper's networks: with the option off, seeded runs are unchanged.
            self.critic2 = Critic(self.critic_obs_dim, self.act_dim,
                                  tuple(config.critic_hidden))
            if config.final_init != 0.0:
                init_final_layer(self.critic2, config.final_init)
            self.critic2_target = copy.deepcopy(self.critic2)
            for p in self.critic2_target.parameters():
                p.requires_grad_(False)
            critic_params += list(self.critic2.parameters())
        self.critic_opt = torch.optim.Adam(critic_params, lr=config.critic_lr)
        self.bc_opt = torch.optim.Adam(self.actor.parameters(), lr=config.bc_lr)
        self.updates = 0

    @property
    def prior(self):
        """Return the actor's :class:`ExpertPrior` (None: a plain actor)."""
        return self.actor.prior

    def set_prior(self, prior):
        """Give the actor and its target the :class:`ExpertPrior` ``prior`` (None: none)."""
        self.actor.prior = prior
        self.actor_target.prior = prior

    def zero_residual(self):
        """Set the actor's last layer (and its target's) to 0: with a prior, the expert."""
        last = [m for m in self.actor.net if isinstance(m, nn.Linear)][-1]
        with torch.no_grad():
            last.weight.zero_()
            last.bias.zero_()
        soft_update(self.actor_target, self.actor, 1.0)

    def own(self, obs):
        """Return the actor's part Gamma_j of an observation (all of it, critic not central)."""
        if self.critic_obs_dim == self.obs_dim:
            return obs
        return obs[..., :self.obs_dim]

    def act(self, obs, noise=None):
        """
        Return a_t = mu(Gamma_t) + N_t (eq. 27), clipped to [-1, 1]; numpy in and out.

        ``noise`` is an array (or None at deployment, which removes N_t).
        """
        with torch.no_grad():
            obs = self.own(torch.as_tensor(np.asarray(obs, dtype=np.float32)))
            a = self.actor(obs).numpy()
        if noise is not None:
            a = np.clip(a + noise, -1.0, 1.0)
        return a

    def bellman_target(self, rewards, next_obs, dones, discount=None):
        """
        Return y_i = r_i + gamma (1 - done_i) Q'(Gamma_i+1, mu'(Gamma_i+1)) (eq. 23).

        ``discount`` (tensor (n, 1), optional) replaces gamma per sample, e.g. gamma^n of an
        n-step return (:mod:`.rl`).  With ``twin_critics`` Q' is the smaller of the two target
        critics (TD3's clipped double Q).  With ``central_critic`` Gamma_i+1 is both joints'
        features and the target action is mu'_j of the own joint's part (class docstring).
        """
        with torch.no_grad():
            next_actions = self.actor_target(self.own(next_obs))
            c = self.config
            if c.target_noise > 0.0:
                noise = torch.clamp(c.target_noise * torch.randn_like(next_actions),
                                    -c.target_noise_clip, c.target_noise_clip)
                next_actions = torch.clamp(next_actions + noise, -1.0, 1.0)
            next_q = self.critic_target(next_obs, next_actions)
            if self.critic2 is not None:
                next_q = torch.minimum(next_q, self.critic2_target(next_obs, next_actions))
            g = self.config.gamma if discount is None else discount
            return rewards + (1.0 - dones) * g * next_q

    def critic_loss(self, obs, actions, rewards, next_obs, dones, discount=None):
        """Return L = (1/N) sum_i (y_i - Q(Gamma_i, a_i))^2 (eq. 24) as a tensor (both critics)."""
        y = self.bellman_target(rewards, next_obs, dones, discount)
        loss = torch.mean((y - self.critic(obs, actions)) ** 2)
        if self.critic2 is not None:
            loss = loss + torch.mean((y - self.critic2(obs, actions)) ** 2)
        return loss

    def update(self, batch, update_actor=True, discount=None, bc_target=None):
        """
        Run one DDPG step on a :class:`~nnftsmc_ros.learning.replay.Batch`.

        The critic descends the MSE of eq. 24; the actor ascends Q(Gamma, mu(Gamma)), whose
        gradient is the deterministic policy gradient of eq. 25 (plus ``bc_weight`` times the
        squared distance to the batch's aux targets, when set); then both targets move by
        eq. 26. ``update_actor=False`` trains the critic only (critic warm-up).  Optional,
        off by default: gradient-norm clipping (``grad_clip``), delayed actor and target updates
        (``policy_delay``) and target policy smoothing (``target_noise``), as in TD3, and twin
        critics (``twin_critics``).  ``discount`` (array (n,) or (n, 1)) replaces gamma per
        sample (n-step returns); ``bc_target`` (array (n, act_dim)) replaces ``batch.aux`` as
        the behaviour-cloning target (e.g. the starting actor's action, :mod:`.rl`).
        """
        obs, actions, rewards, next_obs, dones = (
            torch.as_tensor(x) for x in (batch.obs, batch.actions, batch.rewards,
                                         batch.next_obs, batch.dones))
        if discount is not None:
            discount = torch.as_tensor(np.asarray(discount, dtype=np.float32).reshape(-1, 1))
        loss_q = self.critic_loss(obs, actions, rewards, next_obs, dones, discount)
        self.critic_opt.zero_grad(set_to_none=True)
        loss_q.backward()
        clip = self.config.grad_clip
        if clip > 0.0:
            params = list(self.critic.parameters())
            if self.critic2 is not None:
                params += list(self.critic2.parameters())
            nn.utils.clip_grad_norm_(params, clip)
        self.critic_opt.step()
        loss_pi = float('nan')
        delay = max(1, int(self.config.policy_delay))
        actor_step = update_actor and self.updates % delay == 0
        if actor_step:
            frozen = list(self.critic.parameters())
            if self.critic2 is not None:
                frozen += list(self.critic2.parameters())
            for p in frozen:
                p.requires_grad_(False)
            pi = self.actor(self.own(obs))
            q = self.critic(obs, pi)
            loss = -q.mean()
            if self.config.q_normalise:
                loss = loss / q.abs().mean().detach().clamp_min(1e-6)
            target = batch.aux if bc_target is None else bc_target
            if self.config.bc_weight > 0.0 and target is not None:
                aux = torch.as_tensor(np.asarray(target, dtype=np.float32)[:, :self.act_dim])
                loss = loss + self.config.bc_weight * torch.mean((pi - aux) ** 2)
                if self.config.logit_bound > 0.0:
                    loss = loss + self.config.bc_weight * _logit_penalty(
                        self.actor, self.own(obs), self.config.logit_bound)
            elif self.config.rl_logit_weight > 0.0 and self.config.logit_bound > 0.0:
                # Pure RL: keep the tanh out of saturation, where the policy gradient vanishes.
                loss = loss + self.config.rl_logit_weight * _logit_penalty(
                    self.actor, self.own(obs), self.config.logit_bound)
            self.actor_opt.zero_grad(set_to_none=True)
            loss.backward()
            if clip > 0.0:
                nn.utils.clip_grad_norm_(self.actor.parameters(), clip)
            self.actor_opt.step()
            for p in frozen:
                p.requires_grad_(True)
            loss_pi = float(loss.detach())
            soft_update(self.actor_target, self.actor, self.config.tau)
        if actor_step or delay == 1 or not update_actor:
            soft_update(self.critic_target, self.critic, self.config.tau)
            if self.critic2 is not None:
                soft_update(self.critic2_target, self.critic2, self.config.tau)
        self.updates += 1
        return UpdateInfo(float(loss_q.detach()), loss_pi)

    def bc_update(self, obs, target_actions):
        """
        Fit the actor to target actions by MSE (the supervised warm start, a deviation).

        Returns the loss; the actor target is copied from the actor afterwards by
        :meth:`sync_targets`.  With ``logit_bound`` > 0 the loss also has
        mean(relu(|z| - logit_bound)^2) of the pre-activations z: a tanh saturated on the wrong
        side (z of tens, e.g. an untrained actor seeing errors of 2 rad / 0.01 rad scale) has
        no MSE gradient left, this term brings it back where it has one.
        """
        obs = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        target = torch.as_tensor(np.asarray(target_actions, dtype=np.float32))
        loss = torch.mean((self.actor(obs) - target) ** 2)
        if self.config.logit_bound > 0.0:
            loss = loss + _logit_penalty(self.actor, obs, self.config.logit_bound)
        self.bc_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.bc_opt.step()
        return float(loss.detach())

    def actor_mse(self, obs, target_actions, actor=None):
        """Return mean (mu(Gamma) - target)^2 of ``actor`` (default: this agent's), no gradient."""
        actor = self.actor if actor is None else actor
        with torch.no_grad():
            obs = torch.as_tensor(np.asarray(obs, dtype=np.float32))
            target = torch.as_tensor(np.asarray(target_actions, dtype=np.float32))
            return float(torch.mean((actor(obs) - target) ** 2))

    def critic_value(self, obs, actor=None):
        """Return the critic's mean Q(Gamma, mu(Gamma)) of ``actor`` (default: own), no grad."""
        actor = self.actor if actor is None else actor
        with torch.no_grad():
            obs = torch.as_tensor(np.asarray(obs, dtype=np.float32))
            return float(self.critic(obs, actor(self.own(obs))).mean())

    def sync_targets(self):
        """Copy the current networks into the target networks (eq. 26 with tau = 1)."""
        soft_update(self.actor_target, self.actor, 1.0)
        soft_update(self.critic_target, self.critic, 1.0)
        if self.critic2 is not None:
            soft_update(self.critic2_target, self.critic2, 1.0)

    def state_dict(self):
        """Return everything needed to resume training (networks, targets, optimisers)."""
        extra = {}
        if self.critic2 is not None:
            extra = {'critic2': self.critic2.state_dict(),
                     'critic2_target': self.critic2_target.state_dict()}
        if self.prior is not None:
            extra['prior'] = self.prior._asdict()
        return extra | {
            'obs_dim': self.obs_dim, 'act_dim': self.act_dim,
            'config': self.config._asdict(), 'updates': self.updates,
            'actor': self.actor.state_dict(), 'critic': self.critic.state_dict(),
            'actor_target': self.actor_target.state_dict(),
            'critic_target': self.critic_target.state_dict(),
            'actor_opt': self.actor_opt.state_dict(), 'critic_opt': self.critic_opt.state_dict(),
        }

    @classmethod
    def from_state_dict(cls, state):
        """Rebuild an agent saved by :meth:`state_dict`."""
        prior = state.get('prior')
        agent = cls(state['obs_dim'], state['act_dim'], DDPGConfig(**state['config']),
                    prior=None if prior is None else ExpertPrior(**prior))
        agent.actor.load_state_dict(state['actor'])
        agent.critic.load_state_dict(state['critic'])
        agent.actor_target.load_state_dict(state['actor_target'])
        agent.critic_target.load_state_dict(state['critic_target'])
        agent.actor_opt.load_state_dict(state['actor_opt'])
        if agent.critic2 is not None:
            agent.critic2.load_state_dict(state['critic2'])
            agent.critic2_target.load_state_dict(state['critic2_target'])
        agent.critic_opt.load_state_dict(state['critic_opt'])
        agent.updates = int(state['updates'])
        return agent

    def actor_arrays(self):
        """Return the actor's layers as (weight (out, in), bias (out,)) float64 arrays."""
        return self.module_arrays(self.actor)

    @staticmethod
    def module_arrays(actor):
        """
        Return an :class:`Actor`'s layers as (weight, bias) float64 arrays.

        A residual scale c != 1 (:class:`ExpertPrior`) is folded into the last layer
        (c W3, c b3), so the arrays compute z = z_prior + MLP with c = 1.
        """
        layers = [m for m in actor.net if isinstance(m, nn.Linear)]
        out = [(m.weight.detach().double().numpy().copy(),
                m.bias.detach().double().numpy().copy()) for m in layers]
        c = actor.residual_scale
        if c != 1.0:
            out[-1] = (c * out[-1][0], c * out[-1][1])
        return out

    def load_actor_arrays(self, layers):
        """
        Set the actor (and its target) from (weight (out, in), bias (out,)) arrays.

        The inverse of :meth:`module_arrays`: with a residual scale c != 1 the last layer is
        set to (W3 / c, b3 / c) (c = 1: the arrays as given, bit for bit in float32).
        """
        linear = [m for m in self.actor.net if isinstance(m, nn.Linear)]
        if len(linear) != len(layers):
            raise ValueError(f'expected {len(linear)} layers, got {len(layers)}')
        c = self.actor.residual_scale
        with torch.no_grad():
            for k, (m, (w, b)) in enumerate(zip(linear, layers)):
                if (tuple(w.shape) != tuple(m.weight.shape)
                        or tuple(b.shape) != tuple(m.bias.shape)):
                    raise ValueError(f'layer shape {w.shape}, {b.shape} != '
                                     f'{tuple(m.weight.shape)}, {tuple(m.bias.shape)}')
                if c != 1.0 and k == len(linear) - 1:
                    w, b = np.asarray(w) / c, np.asarray(b) / c
                m.weight.copy_(torch.as_tensor(w, dtype=torch.float32))
                m.bias.copy_(torch.as_tensor(b, dtype=torch.float32))
        soft_update(self.actor_target, self.actor, 1.0)
