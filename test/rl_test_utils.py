"""Helpers shared by the tests of the RL stage's options (a tiny stage, a short train run)."""

from dataclasses import replace

from nnftsmc_ros.learning.rl import quick_rl_config
from nnftsmc_ros.learning.training import TrainConfig
import numpy as np

#: A short ``train`` run: 100 warm-start ticks and 200 RL ticks of 4 arms, no evaluation.
SHORT_TRAIN = ['--warm-steps', '100', '--ddpg-steps', '0', '--n-envs', '4', '--rl-steps', '200',
               '--rl-critic-warmup', '20', '--rl-validate-every', '0', '--rl-validation-arms',
               '2', '--rl-validation-s', '0.1', '--no-eval', '--quiet']


def tiny_rl_config(**agent_changes):
    """Return a 120-tick RL stage of 4 arms, with ``agent_changes`` to its agent config."""
    cfg = quick_rl_config(steps=120, critic_warmup=10, validate_every=0, validation_arms=2,
                          validation_s=0.05, base=replace(TrainConfig(), n_envs=4))
    return replace(cfg, agent=cfg.agent._replace(**agent_changes))


def actor_vector(result, j):
    """Return joint j's trained actor of an RL result as one flat vector."""
    return np.concatenate([np.ravel(x) for layer in result.agents[j].actor_arrays()
                           for x in layer])
