"""
Vectorised headless training of the DDPG compensator (section 3.2) on many simulated arms.

N arms run at once, each with its own randomised payload, friction, disturbance, model error,
multi-sine reference and initial error, under the DDPG-NNFTSMC law (the NNFTSMC kernels of
:mod:`.controllers` plus a = a_max tanh(mu(Gamma))).  Every tick gives one transition per arm
and joint; each joint's agent has its own replay buffer (one agent per joint, the paper's
sizes).  Two kinds of arms (``TrainConfig.robot``):

- the paper's two-link arm (None, the shipped ``checkpoints/ddpg_compensator.npz``):
  :class:`VecArms` on the closed-form batch plant (:class:`~.dynamics.BatchPlant`) and
  ``controllers.nnftsmc_batch``, kept as it was (the specialised fast path: ``train --seed 0``
  gives the same weights bit for bit as before issue 22);
- a URDF arm (``'ur5'``, ``'panda'`` or a URDF path): :class:`VecRobotArms` on
  :class:`~.robot_plant.BatchRobotPlant` (pinocchio's batched ABA) with the nominal model of
  :class:`~.batch_nominal.BatchNominal` (batched RNEA), randomised in the arm's own terms
  (:class:`RobotRanges`), one agent per joint (``doc/n_joints_training.md``).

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

import copy
from dataclasses import dataclass, field, replace
import time
from typing import NamedTuple

import numpy as np
import torch

from .agent import DDPGAgent, DDPGConfig, expert_priors
from .compensator import (ActorWeights, Compensator, CompensatorDesign, features,
                          joint_scales, needed_compensation, OBS_DIM, prior_rows, tde_estimate)
from .live import reward as transition_reward, RewardWeights
from .replay import ReplayBuffer
from .schedule import PhaseSchedule, updates_in_ticks
from ..arm.dynamics import ArmParameters, ARRAY_OPS, BatchPlant, NominalModel
from ..arm.scenario import load_scenario
from ..control.controllers import (default_gains, joint_gains, nnftsmc_batch, nnftsmc_joint,
                                   validate_gains)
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
class RobotRanges:
    """
    Randomisation of a URDF arm in its own terms (uniform unless stated; :class:`VecRobotArms`).

    Friction, disturbance and payload are scaled as the shipped scenarios scale them
    (``arm/robot_scenarios.py``): Coulomb 1 %, viscous 0.5 % (per rad/s) and disturbance
    amplitude 2 % of each joint's effort limit times a factor, the payload a share of the arm's
    rated payload at its tool point.  The held-out scenarios (``test/data/unseen_<robot>``) are
    never read: their values lie inside these ranges.
    """

    payload_groups: int = 8
    """Distinct true rigid-body models per episode (arms are dealt round-robin into them;
    the arms of one group share one batched ABA call); group 0 is the default scenario's
    (the rated payload share of :attr:`default_payload` at the tool point, no inertia error)."""
    payload: tuple = (0.0, 1.0)
    """Payload mass, share of the rated payload (ur5 5 kg, panda 3 kg)."""
    payload_offset: float = 0.06
    """Half-width of the uniform offset of the payload's centre of mass from the tool, m."""
    default_payload: float = 1.0
    """Payload of group 0, kg (the default scenarios': 1 kg at the tool point)."""
    inertia_error: tuple = (-0.1, 0.15)
    """True links' masses and inertias (1 + e) times the URDF's (drawn on half the groups)."""
    friction: tuple = (0.0, 3.5)
    """Factor of the friction (1: Coulomb 1 %, viscous 0.5 % of the effort limit)."""
    disturbance: tuple = (0.0, 3.5)
    """Factor of the disturbance amplitude (1: 2 % of the effort limit)."""
    model_error: tuple = (-0.2, 0.2)
    """Nominal links (1 + e) times the URDF's."""
    amplitude: tuple = (0.1, 1.0)
    """Total amplitude of a joint's multi-sine, share of its reach."""
    reach: float = 0.85
    """A joint's reach: this share of min(distance of the centre to a limit, pi + 0.5), rad."""
    frequency: tuple = (0.2, 2.5)
    """Frequency of each sine before the speed cap, rad/s."""
    speed: tuple = (0.05, 0.85)
    """Cap of a joint's peak reference speed, share of its URDF velocity limit."""
    initial_error: float = 0.4
    """Half-width of the uniform initial position error, rad (on ``p_error`` of the arms)."""
    initial_velocity_error: float = 0.6
    """Half-width of the uniform initial velocity error, rad/s (same arms)."""
    p_error: float = 0.5
    """Share of the arms (outside group 0's default arms) that start off the reference."""
    p_default: float = 0.5
    """Share of group 0's arms that run the default scenario's reference from its start."""


@dataclass(frozen=True)
class RobotDesignRule:
    """
    How a URDF arm's compensator design is derived from its model (:func:`robot_design`).

    kv_j = c_j max(kv_min, kv_inertia m_j), m_j = 1 / (M~^-1(q0))_jj the effective inertia of
    joint j at the neutral pose q0 (kg m^2: what joint j's torque moves when the other joints
    are free; the diagonal of M~ overrates it where two axes line up, Panda's joints 1 and 3,
    and the needed compensation then chatters), c_j = ``kv_scale`` (1 for every joint when
    None); a_max_j = max(URDF effort limit, a_min); the d_hat feature scale a_max_j /
    ``d_hat_share`` (the paper arm's 50 N m is 1/8 of its joint-1 a_max).

    kv_j dt / m_j is the loop gain of the reaching term over one tick; with the time-delay
    estimate's own lag it must stay well below 4 - 2 M~/M (a scalar joint, ZOH; the classical
    TDC condition |1 - M~/M| < 1 is its other half), and m_j is smallest away from q0 where
    the axes realign (Panda joint 5: 0.032 at q0, 0.012 in its reach; UR5 joint 1: 4.1 and
    0.32), hence ``kv_min`` 0 and c_j < 1 on those joints (doc/n_joints_training.md, "The
    expert's chatter").
    """

    kv_inertia: float = 400.0
    """1/s."""
    kv_min: float = 10.0
    """N m s/rad."""
    a_min: float = 50.0
    """N m."""
    d_hat_share: float = 8.0
    kv_scale: tuple = None
    """Per-joint factor c_j on kv (dimensionless, one per joint), or None (all 1)."""
    a_max_cap: tuple = None
    """Per-joint upper bound on a_max_j, N m (one per joint, inf: none), or None (no cap):
    the joints whose start-up reaching effort throws a weak wrist past its clamp through the
    coupling of aligned or parallel axes (doc/n_joints_training.md, "The start-up
    transient")."""


#: Training recipe per URDF arm ('urdf': any other arm), chosen by the time-delay expert
#: (tde_nnftsmc with these kv, a_max, lambda_small) on the arm's default scenario, 10 s
#: headless, the rule that tracked every joint best without chattering
#: (doc/n_joints_training.md).  The law's gains are the arm's ddpg_nnftsmc defaults.  With
#: ``prior=True`` (``train --robot``'s default, the shipped checkpoints' recipe) the actors
#: carry that expert as their prior (``CompensatorDesign.prior``: residual policy learning,
#: the MLP starting at 0) and the best actor is chosen by the per-arm validation cost
#: (:func:`per_arm_cost`); with ``prior=False`` (``train --no-prior``) plain actors imitate it.
#: Since the fourth session of 2026-12-24 ("The start-up transient"): Panda's coaxial joints 1
#: and 3 have a_max capped and its wrist joint 6 lambda_small 100 1/s; UR5's elbow kv 3 x 20
#: N m s/rad with a_max capped at 60 N m.  Panda's cap is 70 N m (40 before the sixth
#: session) since its ddpg_nnftsmc sends the 'allocate' output stage's torque
#: (``controllers.SATURATION_DEFAULTS``; "A start-up within every joint's limit").
ROBOT_RECIPES = {
    'urdf': {'rule': RobotDesignRule(), 'lambda_small': 400.0},
    'panda': {'rule': RobotDesignRule(kv_min=4.0, kv_scale=(1.0, 1.0, 1.0, 1.0, 0.25, 1.0, 1.0),
                                      a_max_cap=(70.0, np.inf, 70.0, np.inf, np.inf, np.inf,
                                                 np.inf)),
              'lambda_small': (400.0, 400.0, 400.0, 400.0, 400.0, 100.0, 400.0)},
    'ur5': {'rule': RobotDesignRule(kv_inertia=100.0, kv_min=20.0,
                                    kv_scale=(0.5, 1.0, 3.0, 1.0, 1.0, 0.5),
                                    a_max_cap=(np.inf, np.inf, 60.0, np.inf, np.inf, np.inf)),
            'lambda_small': 200.0},
}
#: What every URDF recipe sets besides its rule (:func:`robot_config`).
ROBOT_RECIPE_COMMON = {'prior': False, 'validation': 'absolute', 'validation_tv_weight': 0.0,
                       'selection_margin': 0.0, 'residual_scale': 'none',
                       'joint_selection': False}
#: What ``robot_config(..., prior=True)`` (``train --prior``) sets instead: the residual
#: scaled per joint by the expert's median action, selected by the per-arm cost with the
#: torque TV (doc/n_joints_training.md, "Residual scale and per-arm selection").
ROBOT_RECIPE_PRIOR = {'prior': True, 'validation': 'per_arm', 'validation_tv_weight': 0.25,
                      'selection_margin': 0.0, 'residual_scale': 'expert_median',
                      'joint_selection': True}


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
    the scenarios' plant default is (400, 200); a URDF arm: None is its URDF effort limits).
    The time-delay feature d_hat is always computed from the torque the plant applied
    (clamped)."""
    robot: str = None
    """None: the paper's arm; else a URDF arm (``ur5``, ``panda`` or a URDF path)."""
    robot_ranges: RobotRanges = RobotRanges()
    robot_design: RobotDesignRule = RobotDesignRule()
    """How the URDF arm's a_max, kv and feature scales follow from its model."""
    validation: str = 'absolute'
    """Validation cost (:func:`validation_cost`): 'absolute' (the paper arm's: RMS errors in
    fixed units, mean over joints), 'per_joint' (each joint's RMS errors over those of the
    starting actor, validated at tick 0 too) or 'per_arm' (:func:`per_arm_cost`: per arm and
    joint, RMS errors and torque TV over the starting actor's on the same arm)."""
    validation_tv_weight: float = 0.0
    """Share of the torque-TV ratio in the 'per_arm' cost (the tracking ratios: the rest)."""
    selection_margin: float = 0.0
    """A validated actor replaces the best one so far only if its cost is lower by more than
    this (0: any lower cost; the starting actor, validated first, wins ties)."""
    joint_selection: bool = False
    """With the 'per_arm' cost: also validate the mix of each joint's best validated actor
    (:class:`JointPicks`) and select it if it beats the best whole set."""
    residual_scale: str = 'none'
    """Output scale c_j of a prior actor's residual (:func:`residual_scales`): 'none' (c = 1)
    or 'expert_median' (the median |u_j| of the expert's own rollouts)."""


class _Arms:
    """What both kinds of vectorised arms share: the multi-sine reference, expert and step."""

    def reference(self, t):
        """Return qd, dqd, ddqd (N, joints) at time t (s) of the multi-sines ``self.ref``."""
        amp, w, phase, offset = self.ref
        arg = w * t + phase
        sn, cs = np.sin(arg), np.cos(arg)
        return (offset + (amp * sn).sum(-1), (amp * w * cs).sum(-1),
                -(amp * w * w * sn).sum(-1))

    def expert(self):
        """Return the time-delay expert's normalised action tanh(a*(d_hat_t-1) / a_max)."""
        a = needed_compensation(self.d_hat, self.e1, self.e2, self.kv, self.design, ARRAY_OPS)
        return np.tanh(a / self.a_max)

    def step(self, u):
        """Apply normalised actions u (N, joints); return (next Gamma, reward, u*)."""
        u = np.asarray(u, dtype=np.float64)
        e1, e2, u_prev = self.e1, self.e2, self.u_prev
        tau = self.tau_base + self.a_max * u
        self.prev = self.state_before()
        self.tau_prev = self.plant.step(tau)
        self.u_prev = u
        self.k += 1
        obs = self.observe()
        # Hindsight: d_hat now measures D over the tick just applied.
        a_star = needed_compensation(self.d_hat, e1, e2, self.kv, self.design, ARRAY_OPS)
        u_star = np.tanh(a_star / self.a_max)
        reward = transition_reward(u, u_star, self.e1, self.e2, u_prev, self.reward)
        return obs, reward, u_star


class VecArms(_Arms):
    """
    N randomised arms under the DDPG-NNFTSMC law, stepped together (numpy arrays (N,)).

    ``observe()`` returns Gamma (N, 2, obs_dim) at the current tick; ``step(u)`` applies the
    normalised actions u (N, 2), advances one tick and returns the reward (N, 2), the
    normalised needed compensation u* (N, 2) of the tick just applied (known in hindsight)
    and the expert's normalised action for the new tick (N, 2).  ``torque_limit`` (N m per
    joint, None: unlimited) clamps the plant's torque; the time-delay estimate d_hat uses the
    applied (clamped) torque, as the deployed law does (``controllers.AppliedTorque``).
    """

    joints = 2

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

    def state_before(self):
        """Return what the time-delay estimate keeps of this tick: q2, dq1, dq2 (arrays (N,))."""
        x = self.plant.x
        return (x[1].copy(), x[2].copy(), x[3].copy())

    def weights(self, agents, version=0):
        """Return the deployable :class:`ActorWeights` of the agents (the design's scales)."""
        return make_weights(agents, self.design, version)


def effective_inertia(model, q=None):
    """Return m_j = 1 / (M(q)^-1)_jj per joint, kg m^2 (q: the neutral pose by default)."""
    q = model.neutral() if q is None else np.asarray(q, dtype=float)
    return 1.0 / np.diag(np.linalg.inv(model.mass_matrix(q)))


def _per_joint(values, n, name, what):
    """Return a rule's per-joint values as an array (n,), or a one-line ValueError."""
    if len(values) != n:
        raise ValueError(f'{name}: expected one {what} per joint ({n}), got {len(values)}')
    return np.asarray(values, dtype=np.float64)


def robot_design(model, rule=RobotDesignRule(), base=CompensatorDesign()):
    """
    Return (design, feature scale (n, 5)) of a URDF arm's compensator (:class:`RobotDesignRule`).

    The design keeps ``base``'s reaching reference (lambda_s, lambda_l, e_c), feature clip and
    squash; a_max and kv get one entry per joint.
    """
    n = model.n
    a_max = np.maximum(model.effort_limit, rule.a_min)
    if rule.a_max_cap is not None:
        a_max = np.minimum(a_max, _per_joint(rule.a_max_cap, n, 'a_max_cap', 'bound'))
    kv = np.maximum(rule.kv_min, rule.kv_inertia * effective_inertia(model))
    if rule.kv_scale is not None:
        kv = kv * _per_joint(rule.kv_scale, n, 'kv_scale', 'factor')
    design = replace(base, a_max=tuple(a_max.tolist()), kv=tuple(kv.tolist()))
    scale = joint_scales(base.feature_scale, n)
    scale[:, 3] = a_max / rule.d_hat_share
    return design, scale


def robot_spec(model):
    """Return (rated payload kg, tool point m, centre rad (n,)) of a URDF arm's randomisation."""
    from ..arm.robot_scenarios import ARMS
    spec = ARMS.get(model.name, {'rated': 0.0, 'tcp': (0.0, 0.0, 0.0), 'centre': None})
    centre = model.neutral() if spec.get('centre') is None else np.array(spec['centre'])
    return float(spec['rated']), tuple(spec['tcp']), centre


class VecRobotArms(_Arms):
    """
    N randomised URDF arms under the DDPG-NNFTSMC law, stepped together (arrays (N, n)).

    The interface of :class:`VecArms` for n joints: ``observe()`` returns Gamma (N, n, 5),
    ``step(u)`` applies the normalised actions u (N, n) and returns (next Gamma, reward (N, n),
    u* (N, n)), ``expert()`` the time-delay expert's action.  The true arms are a
    :class:`~.robot_plant.BatchRobotPlant` (payload on the last link, true inertia error,
    friction, disturbance, clamp at the URDF effort limits unless ``torque_limit``); the law's
    bias~ + M~ v and the time-delay estimate's M~ ddq + bias~ come from
    :class:`~.batch_nominal.BatchNominal` (each arm's model error).  The reference of each joint
    is a multi-sine about the joint's centre within its reach and under a share of its URDF
    velocity limit (:class:`RobotRanges`); group 0's default arms run the arm's default
    scenario motion (``arm/robot_scenarios.default_motion``) from its start, at rest.
    """

    def __init__(self, n, dt, design, gains, ranges, reward, seed=0, torque_limit=None,
                 model=None, feature_scale=None):
        from ..arm.urdf_model import UrdfModel
        self.model = model if hasattr(model, 'effort_limit') else UrdfModel.load(model)
        self.joints = self.model.n
        self.n, self.dt = int(n), float(dt)
        self.torque_limit = 'urdf' if torque_limit is None else torque_limit
        self.design, self.ranges, self.reward = design, ranges, reward
        self.gains = validate_gains('ddpg_nnftsmc', gains, n=self.joints,
                                    defaults=default_gains('ddpg_nnftsmc', self.model.name))
        self._joint = joint_gains(self.gains, self.joints)
        self.kd = np.array([g['kd'] for g in self._joint])
        self.rng = np.random.default_rng(seed)
        self.scale = np.asarray(feature_scale, dtype=float)
        self.clip = None if design.feature_clip is None else np.asarray(design.feature_clip)
        self.squash = design.feature_squash
        self.a_max = np.asarray(design.a_max, dtype=float)
        self.kv = np.asarray(design.kv, dtype=float)
        self.rated, self.tcp, self.centre = robot_spec(self.model)
        lo, hi = self.model.position_lower, self.model.position_upper
        self.reach = ranges.reach * np.minimum(np.minimum(hi - self.centre, self.centre - lo),
                                               np.pi + 0.5)
        from ..arm.robot_scenarios import ARMS, default_motion
        spec = ARMS.get(self.model.name)
        self.default = None if spec is None else default_motion(self.model, spec)

    def _plants(self):
        """Return (BatchRobotPlant, default-arm mask (N,)) of a new draw."""
        from ..arm.robot_plant import BatchRobotPlant, RobotPlantParameters
        n, rng, r, m = self.n, self.rng, self.ranges, self.model
        effort = m.effort_limit
        groups = np.arange(n) % max(1, int(r.payload_groups))
        default = (groups == 0) & (rng.random(n) < r.p_default) & (self.default is not None)
        true = []
        for g in range(groups.max() + 1):
            if g == 0:
                mass, com, err = r.default_payload, np.array(self.tcp), 0.0
            else:
                mass = self.rated * rng.uniform(*r.payload)
                com = np.array(self.tcp) + rng.uniform(-r.payload_offset, r.payload_offset, 3)
                err = rng.uniform(*r.inertia_error) if rng.random() < 0.5 else 0.0
            cube = mass * 0.1 * 0.1 / 6.0
            true.append((mass, tuple(com.tolist()), (cube,) * 3, err))
        fric = np.where(default | (rng.random(n) < 0.5) & (groups == 0), 1.0,
                        rng.uniform(*r.friction, n))
        dist = np.where(default | (rng.random(n) < 0.5) & (groups == 0), 1.0,
                        rng.uniform(*r.disturbance, n))
        params = [RobotPlantParameters(*true[g], viscous=tuple(0.005 * f * effort),
                                       friction=tuple(0.01 * f * effort),
                                       disturbance_amplitude=tuple(0.02 * d * effort))
                  for g, f, d in zip(groups, fric, dist)]
        return BatchRobotPlant(m, params, self.dt, self.torque_limit), default

    def reset(self):
        """Draw new arms, references and initial states; return the first Gamma."""
        from ..arm.batch_nominal import BatchNominal
        n, rng, r, j = self.n, self.rng, self.ranges, self.joints
        self.plant, default = self._plants()
        err = np.where(default & (rng.random(n) < 0.5), 0.0, rng.uniform(*r.model_error, n))
        self.nominal = BatchNominal(self.model, err)
        # References: q_d = c + offset + sum_k A_k sin(w_k t + phi_k), K = 3 terms per joint.
        k = 3
        n_terms = rng.integers(1, k + 1, (n, j))
        split = rng.dirichlet(np.ones(k), (n, j)) * (np.arange(k) < n_terms[..., None])
        split /= split.sum(axis=-1, keepdims=True)
        total = rng.uniform(*r.amplitude, (n, j)) * self.reach
        amp = total[..., None] * split
        w = rng.uniform(*r.frequency, (n, j, k))
        cap = rng.uniform(*r.speed, (n, j)) * self.model.velocity_limit
        peak = (amp * w).sum(-1)
        w *= np.minimum(1.0, cap / np.maximum(peak, 1e-12))[..., None]
        phase = rng.uniform(0.0, 2.0 * np.pi, (n, j, k))
        offset = self.centre + rng.uniform(-1.0, 1.0, (n, j)) * (self.reach - total)
        if self.default is not None and default.any():
            centre, a0, w0 = self.default
            amp[default] = 0.0
            amp[default, :, 0] = a0
            w[default] = w0[:, None]
            phase[default] = 0.0
            offset[default] = centre
        self.ref = (amp, w, phase, offset)
        qd, dqd, _ = self.reference(0.0)
        moving = rng.random((n, 1)) < 0.5
        off = (rng.random((n, 1)) < r.p_error) & ~default[:, None]
        q0 = qd + off * rng.uniform(-r.initial_error, r.initial_error, (n, j))
        dq0 = np.where(moving & ~default[:, None], dqd, 0.0) + off * rng.uniform(
            -r.initial_velocity_error, r.initial_velocity_error, (n, j))
        self.plant.reset(q0, dq0)
        self.k = 0
        self.prev = None
        self.tau_prev = np.zeros((n, j))
        self.u_prev = np.zeros((n, j))
        self.d_hat = np.zeros((n, j))
        return self.observe()

    def observe(self):
        """Evaluate the law at the current tick and return Gamma (N, n, obs_dim)."""
        q, dq = self.plant.q, self.plant.dq
        qd, dqd, ddqd = self.reference(self.k * self.dt)
        self.e1, self.e2 = q - qd, dq - dqd
        s = np.empty_like(q)
        v = np.empty_like(q)
        for j, g in enumerate(self._joint):  # controllers.nnftsmc_arrays' kernel, per joint
            s[:, j], v[:, j] = nnftsmc_joint(g, self.e1[:, j], self.e2[:, j], ddqd[:, j],
                                             ARRAY_OPS)
        # Coupled by one batched RNEA (bias~ + M~ v) instead of M~ and bias~ apart.
        self.tau_base = self.nominal.computed_torque(q, dq, v) - self.kd * s
        self.s = s
        if self.prev is not None:
            q_prev, dq_prev = self.prev
            acc = (dq - dq_prev) / self.dt  # tde_estimate_joints, batched
            self.d_hat = self.tau_prev - self.nominal.computed_torque(q_prev, dq_prev, acc)
        self.obs = features(self.e1, self.e2, self.s, self.d_hat, self.u_prev, self.scale,
                            self.clip, self.squash)
        return self.obs.astype(np.float32)

    def state_before(self):
        """Return what the time-delay estimate keeps of this tick: q, dq (arrays (N, n))."""
        return (self.plant.q.copy(), self.plant.dq.copy())

    def weights(self, agents, version=0):
        """Return the deployable :class:`ActorWeights` (per-joint scales, bounds, prior)."""
        clip = None if self.clip is None else [self.clip] * self.joints
        prior = prior_rows(self.design, self.joints) if self.design.prior else None
        return ActorWeights([a.actor_arrays() for a in agents], self.scale, self.a_max,
                            version, clip, self.squash, prior)

    def priors(self):
        """Return each joint's :class:`~.agent.ExpertPrior` (None per joint: no prior)."""
        return expert_priors(self.design, self.scale, self.joints)


def make_env(config, n, seed, model=None):
    """Return the vectorised arms of ``config`` (:class:`VecArms` or :class:`VecRobotArms`)."""
    if config.robot is None:
        return VecArms(n, config.dt, config.design, config.law_gains, config.randomisation,
                       config.reward, seed=seed, torque_limit=config.torque_limit)
    model = config.robot if model is None else model
    if not hasattr(model, 'effort_limit'):
        from ..arm.urdf_model import UrdfModel
        model = UrdfModel.load(model)
    design, scale = robot_design(model, config.robot_design, config.design)
    return VecRobotArms(n, config.dt, design, config.law_gains, config.robot_ranges,
                        config.reward, seed=seed, torque_limit=config.torque_limit,
                        model=model, feature_scale=scale)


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


def residual_scales(config, model=None, arms=32, seconds=1.0, seed_offset=3000):
    """
    Return the residual's output scale c_j per joint (array (n,), dimensionless).

    ``config.residual_scale`` 'none': ones.  'expert_median': the time-delay expert alone
    drives ``arms`` arms of the training distribution (seed ``config.seed + seed_offset``, not
    the training or validation arms) for ``seconds``; c_j is the median over arms and ticks of
    |u_j| = |tanh(a*_j / a_max_j)|, the expert's typical normalised action on joint j.  The
    median, not the RMS or a high percentile: those are set by the arms that start 0.4 rad off
    the reference, where the expert saturates on the heavy joints (Panda joint 2: RMS of
    a* / a_max 6.9), whereas the residual's fit floor matters near the reference (Panda
    joint 7: median 0.0084, i.e. an MLP floor of 1e-3 becomes 1e-5).
    """
    env = make_env(config, arms, config.seed + seed_offset, model)
    if config.residual_scale == 'none':
        return np.ones(env.joints)
    if config.residual_scale != 'expert_median':
        raise ValueError(f"residual_scale must be 'none' or 'expert_median', got "
                         f'{config.residual_scale!r}')
    env.reset()
    ticks = int(round(seconds / config.dt))
    u = np.empty((ticks, env.n, env.joints))
    for k in range(ticks):
        u[k] = env.expert()
        env.step(u[k])
    return np.median(np.abs(u), axis=(0, 1))


def validation_cost(agents, config, model=None, reference=None):
    """
    Return the validation cost of the deterministic actors (lower is better).

    A fixed, seeded set of ``validation_arms`` randomised arms (training distribution, not
    the benchmark scenarios) runs ``validation_s`` seconds without noise; the cost is the
    mean over arms and joints of RMS e1 / 0.01 rad + RMS e2 / 0.1 rad/s.  ``reference``
    (the starting actor's :class:`ValidationRun`): with ``config.validation`` 'per_joint' the
    per-joint cost instead (:func:`per_joint_cost`, RMS over all arms), with 'per_arm'
    :func:`per_arm_cost` (ratios per arm and joint, the torque TV included).
    """
    run = validation_run(agents, config, model)
    return run.cost if reference is None else relative_cost(run, reference, config)


def relative_cost(run, reference, config):
    """Return the 'per_joint' or 'per_arm' cost (``config.validation``) of a run over another."""
    if config.validation == 'per_arm':
        return per_arm_cost(run, reference, config.validation_tv_weight)
    return per_joint_cost((run.rms_e1, run.rms_e2), (reference.rms_e1, reference.rms_e2))


def per_joint_cost(rms, reference):
    """Return mean_j (e1_j / ref e1_j + e2_j / ref e2_j) / 2 of per-joint RMS errors."""
    with np.errstate(all='ignore'):
        ratio = 0.5 * (rms[0] / reference[0] + rms[1] / reference[1])
    return float(np.mean(np.nan_to_num(ratio, nan=1e6, posinf=1e6)))


def per_arm_ratios(run, reference, tv_weight):
    """
    Return the per arm and joint cost ratios (array (arms, n)) of a run over a reference.

    (1 - w) (RMS e1 / ref + RMS e2 / ref) / 2 + w TV / ref TV, each on the same arm and joint
    (the validation arms are seeded: arm i is the same arm in both runs), w = ``tv_weight``;
    1 everywhere for the reference itself.  0 over a reference of 0 is 1 (a joint that
    stays exactly on its reference in both runs); non-finite ratios count as 1e6.
    """
    w = float(tv_weight)

    def over(x, ref):
        with np.errstate(all='ignore'):
            return np.where(ref > 0.0, x / ref, np.where(x == 0.0, 1.0, np.inf))

    track = 0.5 * (over(run.arm_e1, reference.arm_e1) + over(run.arm_e2, reference.arm_e2))
    ratio = (1.0 - w) * track + w * over(run.arm_tv, reference.arm_tv) if w else track
    return np.nan_to_num(ratio, nan=1e6, posinf=1e6)


def per_arm_cost(run, reference, tv_weight):
    """
    Return the 'per_arm' validation cost: mean over joints and arms of :func:`per_arm_ratios`.

    1.0 is the reference (the starting actor, with a prior the expert).  A ratio per arm sees
    what an RMS over all arms hides: a residual that chatters near the reference (E_s of
    1e-4 rad where the expert has 1e-5, Panda joint 7) is a ratio of ~10 on those arms,
    however small next to the arms that start 0.4 rad off.  Ratios are not capped: an arm
    made worse costs more than one made better by the same factor gains.
    """
    return float(np.mean(per_arm_ratios(run, reference, tv_weight)))


def per_arm_detail(run, reference):
    """Return the log's per-joint means over arms of the tracking and the TV ratios."""
    return {key: [round(float(v), 6) for v in per_arm_ratios(run, reference, w).mean(axis=0)]
            for key, w in (('validation_tracking', 0.0), ('validation_tv', 1.0))}


class ValidationRun(NamedTuple):
    """What a validation run measured (:func:`validation_run`)."""

    rms_e1: np.ndarray
    """RMS e1 per joint over all arms and ticks, rad (n,)."""
    rms_e2: np.ndarray
    """RMS e2 per joint over all arms and ticks, rad/s (n,)."""
    cost: float
    """The absolute cost (mean over arms and joints of RMS e1 / 0.01 + RMS e2 / 0.1)."""
    arm_e1: np.ndarray
    """RMS e1 per arm and joint, rad (arms, n)."""
    arm_e2: np.ndarray
    """RMS e2 per arm and joint, rad/s (arms, n)."""
    arm_tv: np.ndarray
    """Applied torque's total variation per second per arm and joint, N m/s (arms, n)."""


def validation_run(agents, config, model=None):
    """Run the actors on the validation arms; return a :class:`ValidationRun`."""
    env = make_env(config, config.validation_arms, config.seed + 1000, model)
    obs = env.reset()
    n = int(round(config.validation_s / config.dt))
    se1 = np.zeros((env.n, env.joints))
    se2 = np.zeros((env.n, env.joints))
    tv = np.zeros((env.n, env.joints))
    last = None
    for _ in range(n):
        obs, _, _ = env.step(_act(agents, obs))
        se1 += env.e1 ** 2
        se2 += env.e2 ** 2
        if last is not None:
            tv += np.abs(env.tau_prev - last)
        last = np.array(env.tau_prev, copy=True)
    cost = np.sqrt(se1 / n) / 0.01 + np.sqrt(se2 / n) / 0.1
    with np.errstate(all='ignore'):
        per_joint = (np.sqrt(se1.mean(axis=0) / n), np.sqrt(se2.mean(axis=0) / n))
    return ValidationRun(*per_joint, float(np.mean(np.nan_to_num(cost, nan=1e6))),
                         np.sqrt(se1 / n), np.sqrt(se2 / n), tv / (n * config.dt))


def _act(agents, obs):
    with torch.no_grad():
        t = torch.as_tensor(obs)
        return np.concatenate([agents[j].actor(t[:, j]).numpy() for j in range(len(agents))],
                              axis=1)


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
    Train one agent per joint; return a :class:`TrainResult`.

    ``progress(dict)`` is called about every 1000 env ticks with the phase, tick, losses and
    mean reward.  Seeded: the same config gives the same weights (single-threaded torch).
    """
    torch.set_num_threads(int(config.threads))
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed + 1)
    model = None
    if config.robot is not None:
        from ..arm.urdf_model import UrdfModel
        model = UrdfModel.load(config.robot)
    env = make_env(config, config.n_envs, config.seed + 2, model)
    joints = env.joints
    agents = [DDPGAgent(OBS_DIM, 1, config.ddpg, seed=config.seed + 10 + j)
              for j in range(joints)]
    scales = None
    if config.robot is not None and config.design.prior:
        # Residual policy: the actor is the expert prior plus c_j times an MLP that starts at 0.
        scales = residual_scales(config, model)
        for agent, prior, c in zip(agents, env.priors(), scales):
            agent.set_prior(prior._replace(residual_scale=float(c)))
            agent.zero_residual()
    buffers = [ReplayBuffer(config.buffer_size, OBS_DIM, 1, aux_dim=1,
                            seed=config.seed + 20 + j) for j in range(joints)]
    episode_ticks = int(round(config.episode_s / config.dt))
    total = config.warm_steps + config.ddpg_steps
    obs = env.reset()
    schedule = training_schedule(config)
    log, updates = [], 0
    t_env = t_upd = 0.0
    stats = {'loss': [], 'reward': []}
    best = reference = picks = None
    start = time.perf_counter()
    relative = config.validation in ('per_joint', 'per_arm')
    if config.robot is not None and relative and config.validate_every:
        # The starting actor (with a prior: the expert itself) is a candidate, the reference.
        reference = validation_run(agents, config, model)
        best = (relative_cost(reference, reference, config), 0, env.weights(agents, version=0))
        entry = {'tick': 0, 'phase': 'start', 'validation_cost': best[0],
                 'wall_s': time.perf_counter() - start}
        if scales is not None and config.residual_scale != 'none':
            entry['residual_scale'] = [float(c) for c in scales]
        if config.joint_selection and config.validation == 'per_arm':
            picks = JointPicks(agents, config.selection_margin)
        log.append(entry)
        if progress is not None:
            progress(entry)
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
        for j in range(joints):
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
            for j in range(joints):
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
                if reference is None:
                    entry['validation_cost'] = validation_cost(agents, config, model)
                else:
                    run = validation_run(agents, config, model)
                    entry['validation_cost'] = relative_cost(run, reference, config)
                    if config.validation == 'per_arm':
                        entry.update(per_arm_detail(run, reference))
                        if picks is not None:
                            picks.offer(per_arm_ratios(run, reference,
                                                       config.validation_tv_weight).mean(0),
                                        tick + 1, agents)
                if best is None or (entry['validation_cost']
                                    < best[0] - config.selection_margin):
                    best = (entry['validation_cost'], tick + 1,
                            env.weights(agents, version=updates))
            log.append(entry)
            if progress is not None:
                progress(entry)
    if picks is not None and len(set(picks.ticks)) > 1:
        # Per joint the validated residual with the lowest ratio, validated together.
        mixed = picks.agents(agents)
        run = validation_run(mixed, config, model)
        entry = {'joint_ticks': picks.ticks,
                 'validation_cost': relative_cost(run, reference, config)}
        entry.update(per_arm_detail(run, reference))
        if entry['validation_cost'] < best[0] - config.selection_margin:
            best = (entry['validation_cost'], 'joints', env.weights(mixed, version=updates))
        log.append(entry)
        if progress is not None:
            progress(entry)
    wall = time.perf_counter() - start
    if best is not None:
        weights = best[2]
        log.append({'selected_tick': best[1], 'validation_cost': best[0]})
    else:
        weights = env.weights(agents, version=updates)
    return TrainResult(agents, weights, log, wall, total, total * config.n_envs * joints,
                       updates, config, {'env_s': t_env, 'update_s': t_upd})


class JointPicks:
    """
    Per joint, the validated actor with the lowest per-arm ratio (``joint_selection``).

    Starts at the starting actors (tick 0, ratio 1: with a prior, the expert); a later
    actor of joint j replaces joint j's pick only if its ratio (:func:`per_arm_ratios`, mean
    over arms) is lower by more than ``margin``.  The joints' agents are independent, the
    arm is not: :func:`train` validates the mix before it can be selected.
    """

    def __init__(self, agents, margin):
        self.margin = float(margin)
        self.picks = [(1.0, 0, agent.actor_arrays()) for agent in agents]

    @property
    def ticks(self):
        """Return the tick of each joint's pick (list of int)."""
        return [tick for _, tick, _ in self.picks]

    def offer(self, ratios, tick, agents):
        """Offer the agents validated at ``tick`` with per-joint ratios (n,)."""
        for j, r in enumerate(ratios):
            if r < self.picks[j][0] - self.margin:
                self.picks[j] = (float(r), int(tick), agents[j].actor_arrays())

    def agents(self, agents):
        """Return copies of ``agents`` acting with the picked actors."""
        out = []
        for agent, (_, _, layers) in zip(agents, self.picks):
            agent = copy.deepcopy(agent)
            agent.load_actor_arrays(layers)
            out.append(agent)
        return out


def robot_config(base, robot, name=None, prior=False):
    """
    Return ``base`` set to train for the URDF arm ``robot`` with its :data:`ROBOT_RECIPES`.

    ``name``: the recipe's key (default ``robot``; a URDF path without an entry gets 'urdf').
    ``prior`` False: plain actors and the absolute validation cost (``train --no-prior``,
    last session's recipe); True (``train --robot``'s default, the shipped checkpoints'
    recipe): :data:`ROBOT_RECIPE_PRIOR`, the expert prior plus c_j times a residual MLP,
    selected by the per-arm cost (doc/n_joints_training.md).  A prior with a feature clip in
    ``base`` is a ValueError (one line).
    """
    recipe = ROBOT_RECIPES.get(robot if name is None else name, ROBOT_RECIPES['urdf'])
    recipe = ROBOT_RECIPE_COMMON | recipe
    if prior:
        recipe = recipe | ROBOT_RECIPE_PRIOR
    return replace(base, robot=robot, robot_design=recipe['rule'],
                   validation=recipe['validation'],
                   validation_tv_weight=recipe['validation_tv_weight'],
                   selection_margin=recipe['selection_margin'],
                   residual_scale=recipe['residual_scale'],
                   joint_selection=recipe['joint_selection'],
                   design=replace(base.design, lambda_small=recipe['lambda_small'],
                                  prior=recipe['prior']))


def quick_config(**changes):
    """Return a small, fast configuration (tests, smoke runs) with ``changes`` applied."""
    base = TrainConfig(n_envs=16, warm_steps=1500, ddpg_steps=200, critic_warmup=50,
                       buffer_size=20000, batch_size=128)
    return replace(base, **changes)
