"""Helpers shared by the tests of the actor-input bounds (feature clip, saturating rescale)."""

import math

from nnftsmc_ros.arm.dynamics import NominalModel
from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.simulate import build_law
from nnftsmc_ros.learning.agent import DDPGAgent
from nnftsmc_ros.learning.compensator import (Compensator, CompensatorDesign,
                                              normalise_features, OBS_DIM)
from nnftsmc_ros.learning.live import RewardWeights
from nnftsmc_ros.learning.training import (_act, LAW_GAINS, make_weights, Randomisation,
                                           VecArms)
import numpy as np
import pytest

SCALE = np.asarray(CompensatorDesign().feature_scale)
CLIP = (40.0, math.inf, 40.0, math.inf, math.inf)


def agents(seed=0):
    """Return two untrained DDPG agents, one per joint, seeded from ``seed``."""
    return [DDPGAgent(OBS_DIM, seed=seed + j) for j in range(2)]


def tick_and_training_side(design, ticks=200):
    """
    Run the tick side beside the training side from 1 rad off on joint 1, tick by tick.

    The DDPG-NNFTSMC law with the compensator of untrained agents' weights (tick side,
    float64) and one :class:`VecArms` arm with the same design and torque limit (training
    side).  Asserts every tick that the law's compensator sees the arm's Gamma
    (:func:`normalise_features` of its raw features with the design's clip and squash),
    acts as the agents and commands the arm's torque.  Returns (the arm's first Gamma,
    [(raw features, Gamma) per tick], the arm after the last tick).
    """
    sc = load_scenario()
    env = VecArms(1, sc.dt, design, LAW_GAINS, Randomisation(p_default=1.0), RewardWeights(),
                  seed=3, torque_limit=sc.torque_limit)
    env.reset()
    env.plant.reset(np.array([[1.0, 0.0]]), np.zeros((1, 2)))  # joint 1 1 rad off
    env.nominal = NominalModel.from_params(sc.params)
    env.prev = None
    obs = env.observe()
    first = env.obs[0].copy()
    trained = agents(4)
    law = build_law(sc, 'ddpg_nnftsmc', dict(LAW_GAINS))
    comp = Compensator(make_weights(trained, design), law.nominal, sc.dt)
    law.set_compensator(comp)
    law.reset()
    seen = []
    for _ in range(ticks):
        x = env.plant.x
        qd, dqd, ddqd = env.reference(env.k * env.dt)
        tau = law.compute(env.k * env.dt, (x[0][0], x[1][0]), (x[2][0], x[3][0]),
                          qd[0], dqd[0], ddqd[0])
        raw = comp.last_raw.reshape(2, OBS_DIM)
        tick_gamma = normalise_features(raw, SCALE, design.feature_clip, design.feature_squash)
        assert np.allclose(tick_gamma, env.obs[0], rtol=1e-9, atol=1e-9)
        u = _act(trained, obs)
        assert np.allclose(comp.last_u, u[0], atol=2e-5)  # float32 torch vs float64 numpy
        assert tau == pytest.approx(tuple(env.tau_base[0] + env.a_max * comp.last_u), abs=1e-6)
        seen.append((raw, env.obs[0].copy()))
        obs, _, _ = env.step(comp.last_u[None, :])
    return first, seen, env
