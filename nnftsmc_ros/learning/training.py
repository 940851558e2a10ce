"""
Vectorised headless training of the DDPG compensator (section 3.2) on many simulated arms.

N arms run at once on the batch plant (:class:`~.dynamics.BatchPlant`, RK4 at dt, same kernel
as the single-arm simulator), each with its own randomised payload, friction, disturbance,
model error, multi-sine reference and initial error, under the DDPG-NNFTSMC law (the batch
NNFTSMC kernel of :mod:`.controllers` plus a = a_max tanh(mu(Gamma))).  Every tick gives one
transition per arm and joint; each joint's agent has its own replay buffer.

Training has two phases (see ``doc/ddpg.md``):

1. warm start (a documented deviation): the actor is regressed on the needed compensation
   a* (:func:`.compensator.needed_compensation`) measured in hindsight, while the arms are
   driven by a mix of the actor and the time-delay expert (DAgger-style, the expert's share
   decaying to 0);
2. DDPG: critic (eq. 23-24) and actor (eq. 25) updates with soft targets (eq. 26), the actor
   acting with exploration noise (eq. 27); the reward is built from measured signals.

Reward of joint j for the transition t -> t+1 (all terms dimensionless)::

    r = -( w_res (u - u*)^2 + w_e1 (e1'/0.1 rad)^2 + w_e2 (e2'/1 rad/s)^2 + w_du (u - u_prev)^2 )

with u = a / a_max the normalised action, u* = tanh(a* / a_max) the normalised needed
compensation, e1', e2' the errors after the tick.
"""

from dataclasses import dataclass, field, replace
import time

import numpy as np
import torch

from .agent import DDPGAgent, DDPGConfig
from .compensator import (ActorWeights, Compensator, CompensatorDesign, features,
                          needed_compensation, OBS_DIM, tde_estimate)
from .live import reward as transition_reward, RewardWeights
from .replay import ReplayBuffer
from .schedule import PhaseSchedule, updates_in_ticks
from ..arm.dynamics import ArmParameters, ARRAY_OPS, BatchPlant, NominalModel
from ..arm.scenario import load_scenario
from ..control.controllers import nnftsmc_batch, validate_gains
from ..control.simulate import build_law, run_episode

#: Law gains the compensator is trained and deployed with (the rest: DEFAULT_GAINS).
LAW_GAINS = {'e2_boundary': 0.05}


@dataclass(frozen=True)
class Randomisation:
    """Ranges of the per-arm randomisation (uniform unless stated)."""

    payload: tuple = (0.5, 1.5)
    """payload_scale range (multiplies me, Ie)."""
    friction: tuple = (0.0, 4.0)
    """Coulomb friction coefficient, N m (default scenario: 2)."""
    disturbance: tuple = (0.0, 20.0)
    """Disturbance amplitude d of d sin(dq), N m (default scenario: 10)."""
    model_error: tuple = (-0.2, 0.2)
    """rho^ = (1 + model_error) rho."""
    amplitude: tuple = (0.2, 1.2)
    """Total amplitude of a joint's multi-sine, rad (split over 1-3 sines)."""
    frequency: tuple = (0.3, 2.5)
    """Frequency of each sine, rad/s."""
    offset: tuple = (-0.5, 0.5)
    """Offset of the reference, rad."""
    initial_error: float = 0.4
    """Half-width of the uniform initial position error, rad (applied to half the arms)."""
    p_default: float = 0.25
    """Share of arms whose reference is q_d = sin t on both joints, from rest at q = 0."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything that defines a training run (the CLI exposes the main fields)."""

    seed: int = 0
    n_envs: int = 64
    episode_s: float = 3.0
    dt: float = 0.001
    warm_steps: int = 6000
    """Env ticks of the warm-start phase (each tick: n_envs transitions per joint)."""
    ddpg_steps: int = 6000
    """Env ticks of the DDPG phase."""
    updates_every: int = 2
    """One gradient update per agent every this many env ticks."""
    critic_warmup: int = 1000
    """DDPG updates with the actor frozen at the start of the DDPG phase."""
    batch_size: int = 256
    buffer_size: int = 200000
    noise_sigma: float = 0.02
    """Std of the Gaussian exploration noise N_t of eq. 27 (normalised action units)."""
    threads: int = 1
    validate_every: int = 2000
    """Env ticks between validations in the DDPG phase (0: never); the best actor is kept."""
    validation_arms: int = 32
    validation_s: float = 2.0
    ddpg: DDPGConfig = DDPGConfig(actor_lr=3e-5, bc_weight=5.0)
    design: CompensatorDesign = CompensatorDesign()
    reward: RewardWeights = RewardWeights()
    randomisation: Randomisation = Randomisation()
    law_gains: dict = field(default_factory=lambda: dict(LAW_GAINS))
    torque_limit: tuple = None
    """Per-joint torque limit of the training plant, N m (None: unlimited, the shipped run;
    the scenarios' plant default is (400, 200)).  The time-delay feature d_hat is always
    computed from the torque the plant applied (clamped)."""


class VecArms:
    """
    N randomised arms under the DDPG-NNFTSMC law, stepped together (numpy arrays (N,)).

    ``observe()`` returns Gamma (N, 2, obs_dim) at the current tick; ``step(u)`` applies the
    normalised actions u (N, 2), advances one tick and returns the reward (N, 2), the
    normalised needed compensation u* (N, 2) of the tick just applied (known in hindsight)
    and the expert's normalised action for the new tick (N, 2).  ``torque_limit`` (N m per
    joint, None: unlimited) clamps the plant's torque; the time-delay estimate d_hat uses the
    applied (clamped) torque, as the deployed law does (``controllers.AppliedTorque``).
    """

    def __init__(self, n, dt, design, gains, ranges, reward, seed=0, torque_limit=None):
        self.n, self.dt = int(n), float(dt)
        self.torque_limit = torque_limit
        self.design, self.ranges, self.reward = design, ranges, reward
        self.gains = validate_gains('ddpg_nnftsmc', gains)
        self.rng = np.random.default_rng(seed)
        self.scale = np.asarray(design.feature_scale)
        self.clip = None if design.feature_clip is None else np.asarray(design.feature_clip)
        self.squash = design.feature_squash
        self.a_max = np.asarray(design.a_max)
        self.kv = np.asarray(design.kv)

    def reset(self):
        """Draw new arms, references and initial states; return the first Gamma."""
        n, rng, r = self.n, self.rng, self.ranges
        default = rng.random(n) < r.p_default
        payload = np.where(default, 1.0, rng.uniform(*r.payload, n))
        friction = np.where(default & (rng.random(n) < 0.5), 2.0, rng.uniform(*r.friction, n))
        dist = np.where(default & (rng.random(n) < 0.5), 10.0, rng.uniform(*r.disturbance, n))
        err = np.where(default & (rng.random(n) < 0.5), 0.0, rng.uniform(*r.model_error, n))
        params = [ArmParameters(payload_scale=p, friction=f, disturbance_amplitude=d)
                  for p, f, d in zip(payload, friction, dist)]
        self.plant = BatchPlant(params, self.dt, self.torque_limit)
        rho = np.array([p.rho() for p in params]).T
        self.nominal = NominalModel(tuple((1.0 + err) * rho))
        # References: q_d = offset + sum_k A_k sin(w_k t + phi_k), K = 3 terms per joint.
        k = 3
        n_terms = rng.integers(1, k + 1, (n, 2))
        w = rng.uniform(*r.frequency, (n, 2, k))
        split = rng.dirichlet(np.ones(k), (n, 2)) * (np.arange(k) < n_terms[..., None])
        split /= split.sum(axis=-1, keepdims=True)
        amp = rng.uniform(*r.amplitude, (n, 2, 1)) * split
        phase = rng.uniform(0.0, 2.0 * np.pi, (n, 2, k))
        offset = rng.uniform(*r.offset, (n, 2))
        amp[default] = (1.0, 0.0, 0.0)
        w[default] = (1.0, 1.0, 1.0)
        phase[default] = 0.0
        offset[default] = 0.0
        self.ref = (amp, w, phase, offset)
        qd, _, _ = self.reference(0.0)
        e0 = rng.uniform(-r.initial_error, r.initial_error, (n, 2))
        e0 *= (rng.random((n, 1)) < 0.5) & ~default[:, None]
        self.plant.reset(np.where(default[:, None], 0.0, qd + e0), np.zeros((n, 2)))
        self.k = 0
        self.prev = None
        self.tau_prev = np.zeros((n, 2))
        self.u_prev = np.zeros((n, 2))
        self.d_hat = np.zeros((n, 2))
        return self.observe()

    def reference(self, t):
        """Return qd, dqd, ddqd (N, 2) at time t (s)."""
        amp, w, phase, offset = self.ref
        arg = w * t + phase
        sn, cs = np.sin(arg), np.cos(arg)
        return (offset + (amp * sn).sum(-1), (amp * w * cs).sum(-1),
                -(amp * w * w * sn).sum(-1))

    def observe(self):
        """Evaluate the law at the current tick and return Gamma (N, 2, obs_dim)."""
        x = self.plant.x
        qd, dqd, ddqd = self.reference(self.k * self.dt)
        q = np.stack(x[:2], axis=1)
        dq = np.stack(x[2:], axis=1)
        self.e1, self.e2 = q - qd, dq - dqd
        t1, t2, s1, s2 = nnftsmc_batch(self.gains, self.nominal, x[1], x[2], x[3],
                                       self.e1[:, 0], self.e1[:, 1], self.e2[:, 0],
                                       self.e2[:, 1], ddqd[:, 0], ddqd[:, 1])
        self.tau_base = np.stack([t1, t2], axis=1)
        self.s = np.stack([s1, s2], axis=1)
        if self.prev is not None:
            d1, d2 = tde_estimate(self.nominal, self.prev[0], self.prev[1], self.prev[2],
                                  x[2], x[3], self.tau_prev[:, 0], self.tau_prev[:, 1],
                                  self.dt, ARRAY_OPS)
            self.d_hat = np.stack([d1, d2], axis=1)
        self.obs = features(self.e1, self.e2, self.s, self.d_hat, self.u_prev, self.scale,
                            self.clip, self.squash)
        return self.obs.astype(np.float32)

    def expert(self):
        """Return the time-delay expert's normalised action tanh(a*(d_hat_t-1) / a_max)."""
        a = needed_compensation(self.d_hat, self.e1, self.e2, self.kv, self.design, ARRAY_OPS)
        return np.tanh(a / self.a_max)

    def step(self, u):
        """Apply normalised actions u (N, 2); return (next Gamma, reward, u*)."""
        u = np.asarray(u, dtype=np.float64)
        e1, e2, u_prev = self.e1, self.e2, self.u_prev
        x = self.plant.x
        tau = self.tau_base + self.a_max * u
        self.prev = (x[1].copy(), x[2].copy(), x[3].copy())
        self.tau_prev = self.plant.step(tau)
        self.u_prev = u
        self.k += 1
        obs = self.observe()
        # Hindsight: d_hat now measures D over the tick just applied.
        a_star = needed_compensation(self.d_hat, e1, e2, self.kv, self.design, ARRAY_OPS)
        u_star = np.tanh(a_star / self.a_max)
        reward = transition_reward(u, u_star, self.e1, self.e2, u_prev, self.reward)
        return obs, reward, u_star


@dataclass
class TrainResult:
    """Output of :func:`train`: the agents, the deployable weights and a log."""

    agents: list
    weights: ActorWeights
    log: list
    wall_s: float
    env_ticks: int
    transitions: int
    updates: int
    config: TrainConfig = None
    timings: dict = field(default_factory=dict)


def make_weights(agents, design, version=0):
    """Return :class:`ActorWeights` of the two agents with the design's scales, clip, bounds."""
    return ActorWeights.for_design([agent.actor_arrays() for agent in agents], design, version)


def evaluate(weights, scenario=None, gains=None, steps=None):
    """Run DDPG-NNFTSMC with ``weights`` on a scenario (default: paper_default); return metrics."""
    scenario = scenario or load_scenario()
    law = build_law(scenario, 'ddpg_nnftsmc', dict(LAW_GAINS if gains is None else gains))
    law.set_compensator(Compensator(weights, law.nominal, scenario.dt))
    return run_episode(scenario, law, steps=steps).metrics()


def validation_cost(agents, config):
    """
    Return the validation cost of the deterministic actors (lower is better).

    A fixed, seeded set of ``validation_arms`` randomised arms (training distribution, not
    the benchmark scenarios) runs ``validation_s`` seconds without noise; the cost is the
    mean over arms and joints of RMS e1 / 0.01 rad + RMS e2 / 0.1 rad/s.
    """
    env = VecArms(config.validation_arms, config.dt, config.design, config.law_gains,
                  config.randomisation, config.reward, seed=config.seed + 1000,
                  torque_limit=config.torque_limit)
    obs = env.reset()
    n = int(round(config.validation_s / config.dt))
    se1 = np.zeros((env.n, 2))
    se2 = np.zeros((env.n, 2))
    for _ in range(n):
        obs, _, _ = env.step(_act(agents, obs))
        se1 += env.e1 ** 2
        se2 += env.e2 ** 2
    cost = np.sqrt(se1 / n) / 0.01 + np.sqrt(se2 / n) / 0.1
    return float(np.mean(np.nan_to_num(cost, nan=1e6)))


def _act(agents, obs):
    with torch.no_grad():
        t = torch.as_tensor(obs)
        return np.concatenate([agents[j].actor(t[:, j]).numpy() for j in range(2)], axis=1)


def training_schedule(config):
    """
    Return the :class:`.schedule.PhaseSchedule` of a headless run, by update count.

    The warm start lasts ``warm_steps`` env ticks and the DDPG phase ``ddpg_steps``; an update
    runs every ``updates_every`` ticks once the replay holds a batch
    (:func:`.schedule.updates_in_ticks`).
    """
    count = [updates_in_ticks(ticks, config.n_envs, config.batch_size, config.buffer_size,
                              config.updates_every)
             for ticks in (config.warm_steps, config.warm_steps + config.ddpg_steps)]
    return PhaseSchedule(count[0], config.critic_warmup, count[1] - count[0])


def train(config=TrainConfig(), progress=None):
    """
    Train the two joints' agents; return a :class:`TrainResult`.

    ``progress(dict)`` is called about every 1000 env ticks with the phase, tick, losses and
    mean reward.  Seeded: the same config gives the same weights (single-threaded torch).
    """
    torch.set_num_threads(int(config.threads))
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed + 1)
    design = config.design
    env = VecArms(config.n_envs, config.dt, design, config.law_gains, config.randomisation,
                  config.reward, seed=config.seed + 2, torque_limit=config.torque_limit)
    agents = [DDPGAgent(OBS_DIM, 1, config.ddpg, seed=config.seed + 10 + j) for j in range(2)]
    buffers = [ReplayBuffer(config.buffer_size, OBS_DIM, 1, aux_dim=1,
                            seed=config.seed + 20 + j) for j in range(2)]
    episode_ticks = int(round(config.episode_s / config.dt))
    total = config.warm_steps + config.ddpg_steps
    obs = env.reset()
    schedule = training_schedule(config)
    log, updates = [], 0
    t_env = t_upd = 0.0
    stats = {'loss': [], 'reward': []}
    best = None
    start = time.perf_counter()
    for tick in range(total):
        warm = tick < config.warm_steps
        c0 = time.perf_counter()
        u = _act(agents, obs)
        if warm:
            beta = max(0.0, 1.0 - tick / (0.7 * config.warm_steps))
            expert_arms = rng.random(config.n_envs) < beta
            u[expert_arms] = env.expert()[expert_arms]
        u = np.clip(u + config.noise_sigma * rng.standard_normal(u.shape), -1.0, 1.0)
        next_obs, reward, u_star = env.step(u)
        for j in range(2):
            buffers[j].add(obs[:, j], u[:, j:j + 1], reward[:, j], next_obs[:, j],
                           aux=u_star[:, j:j + 1])
        stats['reward'].append(float(reward.mean()))
        obs = next_obs
        if env.k >= episode_ticks:
            obs = env.reset()
        c1 = time.perf_counter()
        t_env += c1 - c0
        if len(buffers[0]) >= config.batch_size and tick % config.updates_every == 0:
            if schedule.starts_ddpg(updates):
                for agent in agents:
                    agent.sync_targets()
            for j in range(2):
                batch = buffers[j].sample(config.batch_size)
                if schedule.is_warm(updates):
                    loss = agents[j].bc_update(batch.obs, batch.aux)
                else:
                    info = agents[j].update(batch,
                                            update_actor=schedule.trains_actor(updates))
                    loss = info.critic_loss
                stats['loss'].append(loss)
            updates += 1
        t_upd += time.perf_counter() - c1
        boundary = tick + 1 == config.warm_steps or tick + 1 == total or (
            not warm and config.validate_every
            and (tick + 1 - config.warm_steps) % config.validate_every == 0)
        if (tick + 1) % 1000 == 0 or boundary:
            entry = {'tick': tick + 1, 'phase': 'warm' if warm else 'ddpg',
                     'loss': float(np.mean(stats['loss'])) if stats['loss'] else None,
                     'reward': float(np.mean(stats['reward'])), 'updates': updates,
                     'wall_s': time.perf_counter() - start}
            stats = {'loss': [], 'reward': []}
            if boundary and config.validate_every:
                entry['validation_cost'] = validation_cost(agents, config)
                if best is None or entry['validation_cost'] < best[0]:
                    best = (entry['validation_cost'], tick + 1,
                            make_weights(agents, design, version=updates))
            log.append(entry)
            if progress is not None:
                progress(entry)
    wall = time.perf_counter() - start
    if best is not None:
        weights = best[2]
        log.append({'selected_tick': best[1], 'validation_cost': best[0]})
    else:
        weights = make_weights(agents, design, version=updates)
    return TrainResult(agents, weights, log, wall, total, total * config.n_envs * 2, updates,
                       config, {'env_s': t_env, 'update_s': t_upd})


def quick_config(**changes):
    """Return a small, fast configuration (tests, smoke runs) with ``changes`` applied."""
    base = TrainConfig(n_envs=16, warm_steps=1500, ddpg_steps=200, critic_warmup=50,
                       buffer_size=20000, batch_size=128)
    return replace(base, **changes)
