"""Shared pieces of the kernel tests: an n-joint nominal model, random actors, designs."""

from nnftsmc_ros.learning.compensator import ActorWeights, CompensatorDesign, prior_rows
import numpy as np


class Nominal:
    """A nominal model of n joints that is not the paper arm's closed form (no ``terms``)."""

    def __init__(self, n, seed):
        rng = np.random.default_rng(seed)
        a = rng.normal(size=(n, n))
        self.n, self.name = n, 'test_arm'
        self._mass = a @ a.T + n * np.eye(n)
        self._coupling = rng.normal(size=(n, n))

    def mass_and_bias(self, q, dq):
        mass = self._mass * (1.0 + 0.1 * np.cos(np.asarray(q, dtype=float)).sum())
        bias = self._coupling.dot(np.asarray(dq, dtype=float)) + np.sin(np.asarray(q, float))
        mass.flags.writeable = bias.flags.writeable = False
        return mass, bias


def random_weights(n, design, seed, prior=False):
    """Return n random actors of the paper's sizes with per-joint scales (and clip, prior)."""
    layers = ActorWeights.random(design, seed=seed, n_joints=n).layers
    scale = np.outer(np.linspace(0.5, 2.0, n), design.feature_scale)
    clip = None if design.feature_clip is None else np.tile(design.feature_clip, (n, 1))
    out = ActorWeights(layers, scale, np.linspace(5.0, 50.0, n), 1, clip,
                       design.feature_squash, prior_rows(design, n) if prior else None)
    out.validate()
    return out


ONE = {'a_max': (50.0,), 'kv': (40.0,)}  # one value for every joint
DESIGNS = {
    'plain': CompensatorDesign(**ONE),
    'clip': CompensatorDesign(feature_clip=(3.0, 3.0, 3.0, np.inf, 1.0), **ONE),
    'tanh': CompensatorDesign(feature_clip=(3.0, 3.0, 3.0, np.inf, 1.0), feature_squash='tanh',
                              **ONE),
}
