"""
Multi-sine reference trajectories with analytic derivatives (q_d, dq_d, ddq_d of eq. 4-6).

Per joint: q_d(t) = offset + sum_k A_k sin(w_k t + phi_k), in rad, with w_k in rad/s.
"""

from dataclasses import dataclass

import numpy as np

from .dynamics import ARRAY_OPS, SCALAR_OPS


@dataclass(frozen=True)
class Sine:
    """One term A sin(w t + phi): amplitude (rad), frequency w (rad/s), phase (rad)."""

    amplitude: float
    frequency: float
    phase: float = 0.0


@dataclass(frozen=True)
class JointReference:
    """The reference of one joint: an offset (rad) plus a sum of sines."""

    offset: float
    sines: tuple

    def sample(self, t, ops=SCALAR_OPS):
        """Return (q_d, dq_d, ddq_d) at time t (s): rad, rad/s, rad/s^2."""
        q, dq, ddq = self.offset, 0.0, 0.0
        for s in self.sines:
            arg = s.frequency * t + s.phase
            sn, cs = ops.sin(arg), ops.cos(arg)
            q = q + s.amplitude * sn
            dq = dq + s.amplitude * s.frequency * cs
            ddq = ddq - s.amplitude * s.frequency * s.frequency * sn
        return q, dq, ddq

    def sample_array(self, t):
        """Vectorised :meth:`sample` over an array of times t (s)."""
        t = np.asarray(t, dtype=float)
        return tuple(np.broadcast_to(np.asarray(x, dtype=float), t.shape).copy()
                     for x in self.sample(t, ARRAY_OPS))


class MultiSineReference:
    """
    Reference for both joints.

    ``sample(t)`` returns ((qd1, qd2), (dqd1, dqd2), (ddqd1, ddqd2)).
    """

    def __init__(self, joints):
        """Wrap two JointReference objects."""
        joints = tuple(joints)
        if len(joints) != 2:
            raise ValueError(f'the arm has 2 joints, the reference has {len(joints)}')
        self.joints = joints

    @classmethod
    def default(cls):
        """Return the project's default reference, q_d1 = q_d2 = sin(t) rad (Liu's scenario)."""
        j = JointReference(0.0, (Sine(1.0, 1.0, 0.0),))
        return cls((j, j))

    def sample(self, t):
        """Return (qd, dqd, ddqd), each a pair of floats, at time t (s)."""
        a1, b1, c1 = self.joints[0].sample(t)
        a2, b2, c2 = self.joints[1].sample(t)
        return (a1, a2), (b1, b2), (c1, c2)

    def sample_array(self, t):
        """Return qd, dqd, ddqd as arrays of shape (len(t), 2)."""
        cols = [j.sample_array(t) for j in self.joints]
        return tuple(np.stack([cols[0][k], cols[1][k]], axis=-1) for k in range(3))
