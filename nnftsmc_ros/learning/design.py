"""
The compensator design of an arm: a_max and kv per joint (no torch, no rclpy).

Training from bags (:mod:`..bags.dataset`, :mod:`.bag_training`) needs the action bound
a_max and the gain kv of the needed compensation for every joint of the scenario's arm.
"""

from dataclasses import replace

from .compensator import CompensatorDesign


def arm_design(robot=None, n=2, design=None):
    """
    Return the compensator design for an arm of ``n`` joints named ``robot`` (None: paper).

    ``design`` with n bounds (``a_max``, ``kv``) is returned as it is.  Otherwise (None, or
    the paper arm's two-joint design on another arm) the bounds come from the arm's
    time-delay-estimate gains (:func:`.controllers.default_gains` of ``tde_nnftsmc``: the
    same needed compensation a* = D - kv (e2 - e2_ref), a_max and kv per joint, N m and
    N m s/rad: 400 / 200 on the paper arm, 50 and 10-20 on URDF arms) and the rest from
    ``design`` (or the default).  Any other length is refused with one line.
    """
    base = CompensatorDesign() if design is None else design
    if len(base.a_max) == n and len(base.kv) == n:
        return base
    paper = robot in (None, 'paper_arm')
    if design is not None and (paper or (tuple(base.a_max), tuple(base.kv))
                               != (CompensatorDesign.a_max, CompensatorDesign.kv)):
        raise ValueError(f'compensator design: a_max {list(base.a_max)} and kv '
                         f'{list(base.kv)} need one value per joint ({n})')
    from ..control.controllers import default_gains
    tde = default_gains('tde_nnftsmc', None if paper else robot)

    def per_joint(value):
        values = list(value) if isinstance(value, (list, tuple)) else [value] * n
        if len(values) != n:
            raise ValueError(f'tde_nnftsmc gains: {len(values)} values for {n} joints')
        return tuple(float(v) for v in values)
    return replace(base, a_max=per_joint(tde['a_max']), kv=per_joint(tde['kv']))
