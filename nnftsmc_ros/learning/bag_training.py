"""
Offline training of the DDPG compensator from a fixed set of transitions (e.g. from bags).

The rows (layout of :mod:`.live`, 12 n values for n joints, rebuilt by :mod:`.bags.dataset`
or recorded live) fill the n joints' replay buffers once (:func:`.live.add_rows_to_buffers`:
reward of :func:`.live.rows_reward`, u* as the aux column); then, with no environment, the
phases of :class:`.schedule.PhaseSchedule` (by update count):

1. warm start: ``warm_updates`` supervised steps regressing the actor on u*
   (:meth:`.agent.DDPGAgent.bc_update`), as the vectorised training and the trainer node do;
2. DDPG: targets synced, ``ddpg_updates`` steps of eq. 23-26 from the fixed replay, the first
   ``critic_warmup`` with the actor frozen, the actor loss with the behaviour-cloning term
   (``bc_weight``) that keeps it near u* where the data do not cover the action space.

A random ``holdout`` share of the rows is kept out of the buffers; the actor's MSE to u* on it
is logged after each phase.  The final actor is returned, and the warm-started one too
(``extra['warm_weights']``, ``extra['warm_holdout_mse']``) so that a caller can keep the
better of the two on the held-out rows (no simulator is used for selection: the compensator
is trained from the bags only).
"""

from dataclasses import dataclass, field
import time

import numpy as np
import torch

from .agent import DDPGAgent, DDPGConfig, expert_priors
from .compensator import (ActorWeights, CompensatorDesign, joint_scales, normalise_features,
                          OBS_DIM)
from .live import add_rows_to_buffers, RewardWeights, row_width, split_rows
from .replay import ReplayBuffer
from .schedule import PhaseSchedule
from .training import make_weights


@dataclass(frozen=True)
class OfflineConfig:
    """Everything that defines an offline run (the CLI exposes the main fields)."""

    seed: int = 0
    warm_updates: int = 3000
    ddpg_updates: int = 2000
    critic_warmup: int = 500
    batch_size: int = 256
    holdout: float = 0.1
    threads: int = 1
    log_every: int = 500
    ddpg: DDPGConfig = DDPGConfig(actor_lr=3e-5, bc_weight=5.0)
    design: CompensatorDesign = CompensatorDesign()
    reward: RewardWeights = RewardWeights()


@dataclass
class OfflineResult:
    """Output of :func:`train_offline`."""

    agents: list
    weights: ActorWeights
    log: list
    wall_s: float
    updates: int
    train_rows: int
    holdout_rows: int
    config: OfflineConfig = None
    extra: dict = field(default_factory=dict)


def holdout_mse(agents, rows, scale, clip=None, squash=None):
    """Return the mean over joints of the actor's MSE to u* on raw rows (nan if none)."""
    if rows.shape[0] == 0:
        return float('nan')
    obs, _, _, u_star = split_rows(rows, len(agents))
    scale = joint_scales(scale, len(agents))
    out = []
    with torch.no_grad():
        for j, agent in enumerate(agents):
            x = normalise_features(obs[:, j], scale[j], clip, squash)
            x = torch.as_tensor(x.astype(np.float32))
            out.append(float(np.mean((agent.actor(x).numpy()[:, 0] - u_star[:, j]) ** 2)))
    return float(np.mean(out))


def train_offline(rows, config=OfflineConfig(), progress=None):
    """
    Train one agent per joint on fixed transition rows (m, 12 n); return an OfflineResult.

    n comes from the rows' width (2-D rows; flat data: 2 joints); ``config.design`` must
    have n bounds (:func:`.arm_design.design_for`).  Seeded (single-threaded torch): the same
    rows and config give the same weights.  ``progress(dict)`` is called every ``log_every``
    updates and at the phase ends.
    """
    rows = np.asarray(rows, dtype=np.float64)
    n_joints = rows.shape[1] // row_width(1) if rows.ndim == 2 else 2
    if n_joints < 1 or (rows.ndim == 2 and rows.shape[1] != row_width(n_joints)):
        raise ValueError(f'transition rows of {rows.shape[-1]} values: expected 12 per joint')
    rows = rows.reshape(-1, row_width(n_joints))
    if rows.shape[0] < 2:
        raise ValueError(f'need transitions to train on, got {rows.shape[0]}')
    design = config.design
    if len(design.a_max) != n_joints:
        raise ValueError(f'compensator design has {len(design.a_max)} a_max values, the rows '
                         f'{n_joints} joints (arm_design.design_for)')
    torch.set_num_threads(int(config.threads))
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed + 1)
    order = rng.permutation(rows.shape[0])
    n_hold = int(round(config.holdout * rows.shape[0]))
    hold, train_rows = rows[order[:n_hold]], rows[order[n_hold:]]
    scale = joint_scales(design.feature_scale, n_joints)
    clip, squash = design.feature_clip, design.feature_squash
    agents = [DDPGAgent(OBS_DIM, 1, config.ddpg, seed=config.seed + 10 + j)
              for j in range(n_joints)]
    for agent, prior in zip(agents, expert_priors(design, scale, n_joints)):
        agent.set_prior(prior)  # a design with the expert prior: residual actors ...
        if prior is not None:
            agent.zero_residual()  # ... that start as the expert
    buffers = [ReplayBuffer(train_rows.shape[0], OBS_DIM, 1, aux_dim=1,
                            seed=config.seed + 20 + j) for j in range(n_joints)]
    add_rows_to_buffers(buffers, train_rows, scale, config.reward, clip, squash)
    log = [{'phase': 'start', 'holdout_mse': holdout_mse(agents, hold, scale, clip, squash)}]
    start = time.perf_counter()
    schedule = PhaseSchedule(config.warm_updates, config.critic_warmup, config.ddpg_updates)
    total = schedule.total
    losses = []
    extra = {}
    for k in range(total):
        warm = schedule.is_warm(k)
        if schedule.starts_ddpg(k):
            for agent in agents:
                agent.sync_targets()
        for agent, buf in zip(agents, buffers):
            batch = buf.sample(config.batch_size)
            if warm:
                losses.append(agent.bc_update(batch.obs, batch.aux))
            else:
                losses.append(agent.update(batch, update_actor=schedule.trains_actor(k))
                              .critic_loss)
        end_of_phase = schedule.ends_warm(k) or schedule.is_last(k)
        if (k + 1) % config.log_every == 0 or end_of_phase:
            entry = {'update': k + 1, 'phase': 'warm' if warm else 'ddpg',
                     'loss': float(np.mean(losses)), 'wall_s': time.perf_counter() - start}
            if end_of_phase:
                entry['holdout_mse'] = holdout_mse(agents, hold, scale, clip, squash)
            if k + 1 == config.warm_updates:
                extra['warm_weights'] = make_weights(agents, design, k + 1)
                extra['warm_holdout_mse'] = entry['holdout_mse']
            losses = []
            log.append(entry)
            if progress is not None:
                progress(entry)
    wall = time.perf_counter() - start
    weights = make_weights(agents, design, total)
    return OfflineResult(agents, weights, log, wall, total, train_rows.shape[0], n_hold,
                         config, extra)
