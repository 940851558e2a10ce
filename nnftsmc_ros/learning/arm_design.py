"""
The arm a learning process serves, and its compensator design (no rclpy, no torch).

The trainer, the closed-loop guard, the controller's live link and the fleet must agree on
two things about the arm: its joint count n (one actor, one replay buffer, one block of a
transition row per joint) and the design of the needed compensation a* (``kv``, ``a_max``
per joint: the hindsight u* of every transition row, ``doc/ddpg.md``).

- :class:`Arm` is the one description of that arm for learning (robot, joints in URDF
  order, source file; with :func:`arm_of` ``nominal=True`` also the law's nominal model,
  which bag training needs); :func:`scenario_arm` reads the arm of a scenario file: the
  paper's two-link arm when the file has no ``robot:`` (or no file is given), else the URDF
  arm it names.
- :func:`arm_design` is the design for n joints: the feature scales, a_max, input clip and
  squash of the actors when there are any (a checkpoint's), ``kv`` from the checkpoint's
  training metadata when it holds one per joint, else the arm's default: the paper arm's
  (400, 200) N m s/rad and a_max (400, 200) N m, and for a URDF arm the gains of its
  time-delay expert ``tde_nnftsmc`` (``controllers.default_gains``: kv, a_max per joint),
  the law the warm start copies.
"""

from dataclasses import dataclass, field, replace

import numpy as np

from .compensator import CompensatorDesign, N_JOINTS


@dataclass(frozen=True)
class Arm:
    """The arm of a scenario: its robot name (None: the paper's arm), joints, source file."""

    robot: str = None
    n: int = N_JOINTS
    joint_names: tuple = ('joint1', 'joint2')
    """In the model's (URDF) order: the order of every per-joint array and row block."""
    scenario: str = ''
    nominal: object = field(default=None, compare=False, repr=False)
    """The law's nominal model of eq. 2 (:func:`arm_of` with ``nominal=True``; else None)."""

    @property
    def label(self):
        """Return the robot's name for messages ('paper_arm' for the paper's arm)."""
        return self.robot or 'paper_arm'


def scenario_arm(path=''):
    """
    Return the :class:`Arm` of scenario file ``path`` (empty: the paper's arm, paper_default).

    Raises :class:`nnftsmc_ros.arm.scenario.ScenarioError` (one line) on a bad file.
    """
    if not path:
        from ..names import JOINT_NAMES
        return Arm(None, N_JOINTS, tuple(JOINT_NAMES), '')
    from ..arm.scenario import load_scenario
    return arm_of(load_scenario(path), str(path))


def arm_of(scenario, path='', nominal=False):
    """
    Return the :class:`Arm` of a loaded scenario; ``nominal``: with the law's nominal model.

    The nominal model (eq. 2) is rho^ = (1 + model_error) rho of the paper arm's closed form
    (:class:`..arm.dynamics.NominalModel`), or the URDF model with its links scaled by
    1 + model_error (:func:`..arm.robot_plant.plant_and_model`).
    """
    spec = getattr(scenario, 'robot', None)
    if spec is None:
        from ..names import JOINT_NAMES
        model = None
        if nominal:
            from ..arm.dynamics import NominalModel
            model = NominalModel.from_params(scenario.params, scenario.model_error)
        return Arm(None, N_JOINTS, tuple(JOINT_NAMES), path, model)
    model = None
    if nominal:
        from ..arm.robot_plant import plant_and_model
        model = plant_and_model(scenario)[1]
    return Arm(spec.name, int(spec.n), tuple(spec.joint_names), path, model)


def _joints(value, n, name):
    value = tuple(float(v) for v in np.asarray(value, dtype=np.float64).ravel())
    if len(value) == 1:
        return value * n
    if len(value) != n:
        raise ValueError(f'{name}: expected one value or {n} (one per joint), got {len(value)}')
    return value


def _metadata_kv(metadata, n):
    """Return the per-joint kv of a checkpoint's training metadata, or None."""
    try:
        kv = (metadata or {}).get('config', {}).get('design', {}).get('kv')
        kv = tuple(float(v) for v in kv)
    except (AttributeError, TypeError, ValueError):
        return None
    return kv if len(kv) == n and all(np.isfinite(kv)) and min(kv) >= 0.0 else None


def arm_design(n, robot=None, weights=None, metadata=None, base=CompensatorDesign()):
    """
    Return the :class:`CompensatorDesign` of an arm of ``n`` joints (see the module).

    ``robot``: the arm's name (None or 'paper_arm': the paper's arm); ``weights`` (actors of
    n joints) give the feature scales, a_max, clip and squash, ``metadata`` (a checkpoint's)
    the kv it was trained with; ``base`` the reaching-reference slopes and the paper arm's
    defaults.  The paper arm without a checkpoint gets ``base`` itself.
    """
    n = int(n)
    if weights is not None and weights.n_joints != n:
        raise ValueError(f'the actors are for {weights.n_joints} joints, the arm has {n}')
    paper = robot in (None, '', 'paper_arm')
    if paper:
        kv, a_max = base.kv, base.a_max
    else:
        from ..control.controllers import default_gains
        expert = default_gains('tde_nnftsmc', robot)
        kv, a_max = expert['kv'], expert['a_max']
    kv = _metadata_kv(metadata, n) or _joints(kv, n, 'kv')
    if weights is None:
        if paper and n == N_JOINTS and kv == tuple(base.kv):
            return base
        return replace(base, a_max=_joints(a_max, n, 'a_max'), kv=kv)
    reach = (base.lambda_small, base.lambda_large, base.e_corner)
    if weights.prior is not None:  # actors with the expert prior keep its kv and reference
        kv = tuple(weights.prior[:, 0].tolist())
        small = weights.prior[:, 1]  # one slope, or one per joint (CompensatorDesign)
        small = float(small[0]) if np.all(small == small[0]) else tuple(small.tolist())
        reach = (small,) + tuple(float(v) for v in weights.prior[0, 2:4])
    scale = weights.feature_scale  # one row per joint unless all joints share one
    scale = scale[0] if np.all(scale == scale[0]) else scale
    return CompensatorDesign(scale, tuple(weights.a_max), kv,
                             *reach, weights.design_clip(), weights.feature_squash,
                             weights.prior is not None)


def design_for(robot, n, design=None):
    """
    Return the design for rows and fresh actors of an arm of ``n`` joints named ``robot``.

    ``design`` with n bounds (``a_max``, ``kv``) is returned as it is; None (or the paper
    arm's default design on a URDF arm) gives :func:`arm_design` of the arm (a_max, kv of its
    ``tde_nnftsmc`` gains on a URDF arm, N m and N m s/rad); any other length is refused with
    one line.  Training from bags and headless bags of untrained actors take it.
    """
    n = int(n)
    if design is not None and len(design.a_max) == n and len(design.kv) == n:
        return design
    paper = robot in (None, '', 'paper_arm')
    if design is not None and (paper or (tuple(design.a_max), tuple(design.kv))
                               != (CompensatorDesign.a_max, CompensatorDesign.kv)):
        raise ValueError(f'compensator design: a_max {list(design.a_max)} and kv '
                         f'{list(design.kv)} need one value per joint ({n})')
    return arm_design(n, None if paper else robot, base=design or CompensatorDesign())


def scenario_design(scenario):
    """Return :func:`design_for` the arm of a loaded scenario (fresh actors' bounds, N m)."""
    arm = arm_of(scenario)
    return design_for(arm.robot, arm.n)
