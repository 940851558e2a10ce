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
    Reference for every joint of an arm (n >= 1 joints; the paper's arm has 2).

    ``sample(t)`` returns ((qd_1 .. qd_n), (dqd_1 .. dqd_n), (ddqd_1 .. ddqd_n)): each joint is
    sampled by its own :class:`JointReference`, so the paper's two joints give the same floats
    as before the generalisation.  Two joints take a spelled-out path: measured here (loaded
    machine) 7.4 us per call against 12.3 us for the generic ``zip``, on every tick of the
    paper arm's loop.  Other arms (URDF, n != 2) sample all joints in one compiled call
    (``control.kernels.multisine_into``, the same floats: doc/speed.md, "Third pass").
    """

    def __init__(self, joints, n=None):
        """Wrap one JointReference per joint; ``n``, if given, is the arm's joint count."""
        joints = tuple(joints)
        if not joints:
            raise ValueError('the reference needs at least one joint')
        if n is not None and len(joints) != n:
            raise ValueError(f'the arm has {n} joints, the reference has {len(joints)}')
        self.joints = joints
        self._pair = joints if len(joints) == 2 else None
        self._compiled = None

    @property
    def n(self):
        """Return the number of joints."""
        return len(self.joints)

    @classmethod
    def default(cls):
        """Return the project's default reference, q_d1 = q_d2 = sin(t) rad (Liu's scenario)."""
        j = JointReference(0.0, (Sine(1.0, 1.0, 0.0),))
        return cls((j, j))

    def sample(self, t):
        """Return (qd, dqd, ddqd), each a tuple of n floats, at time t (s)."""
        if self._pair is not None:
            a1, b1, c1 = self._pair[0].sample(t)
            a2, b2, c2 = self._pair[1].sample(t)
            return (a1, a2), (b1, b2), (c1, c2)
        compiled = self._compiled or self._compile()
        multisine_into, out, arrays = compiled
        multisine_into(out, float(t), *arrays)
        qd, dqd, ddqd = out.tolist()
        return tuple(qd), tuple(dqd), tuple(ddqd)

    def _compile(self):
        """Return the arrays of ``control.kernels.multisine_into`` (n != 2: a URDF arm)."""
        from ..control import kernels  # numba: not for the paper arm's two joints
        kernels.ensure_warm('reference')
        sines = [s for j in self.joints for s in j.sines]
        first = np.cumsum([0] + [len(j.sines) for j in self.joints]).astype(np.int64)
        arrays = (np.array([j.offset for j in self.joints], dtype=np.float64), first,
                  *(np.array([getattr(s, key) for s in sines], dtype=np.float64)
                    for key in ('amplitude', 'frequency', 'phase')))
        out = np.empty((3, len(self.joints)))
        # The machine code itself (the same types on every call: kernels.entry_point).
        self._compiled = (kernels.entry_point(kernels.multisine_into, out, 0.0, *arrays), out,
                          arrays)
        return self._compiled

    def sample_array(self, t):
        """Return qd, dqd, ddqd as arrays of shape (len(t), n)."""
        cols = [j.sample_array(t) for j in self.joints]
        return tuple(np.stack([c[k] for c in cols], axis=-1) for k in range(3))
