"""
Closed-loop reinforcement learning stage of the compensator (residual TD3 from a start actor).

The warm start of :mod:`.training` imitates a hand-designed expert (the time-delay estimate
plus the designed reaching term, the law ``tde_nnftsmc``).  This stage optimises the closed
loop instead: its reward is measured tracking performance after the tick, with no hindsight
target term (u - u*)^2.  It starts from a given actor (the warm-start actor: residual RL in the
sense of Johannink et al., "Residual reinforcement learning for robot control", ICRA 2019, who
used TD3) and may keep a behaviour-cloning term toward that *starting* actor whose weight
decays to zero.  The arms are the vectorised, randomised arms of :func:`.training.make_env`
under the DDPG-NNFTSMC law (eq. 11-12 plus a = a_max tanh(mu(Gamma))): the paper's two-link
arm (:class:`.training.VecArms`, batch RK4 plant) or a URDF arm of n joints
(``base.robot``: :class:`.training.VecRobotArms`, one agent per joint, its ranges
:class:`.training.RobotRanges`; ``doc/rl_n_joints.md``).  One code path for both: the paper
arm's stage gives the same weights bit for bit as before the n-joint port.

Closed-loop reward of joint j per tick (dimensionless, <= 0; :func:`closed_loop_reward`)::

    r = -c ( w_e1 h(e1'/s_e1) + w_e2 h(e2'/s_e2) + w_du ((u - u_prev)/s_du)^2
             + w_eff relu(|u| - u_bound)^2 )

e1' (rad), e2' (rad/s) the errors after the tick, u the normalised action (a / a_max),
h(x) = sqrt(1 + x^2) - 1 (pseudo-Huber, quadratic near 0, linear far: large initial errors do
not swamp the critic) or h(x) = x^2 (``form='square'``), c the reward scale.

Joint-coupling term (``RLReward.cross``, default 0: the reward above, bit for bit): the
joints are coupled through M(q) (eq. 1), so joint j's actor also moves the other joints; with
cross weight x_j the reward of joint j also pays for the other joints' errors after the tick,
their mean (so the term's size does not grow with the number of joints n)::

    r_j -= c x_j / (n - 1) sum_{k != j} ( w_e1 h(e1'_k/s_e1) + w_e2 h(e2'_k/s_e2) )

with the same h, weights, scales and c as the own-joint terms (x_j dimensionless, >= 0; one
value for every joint or one per joint, e.g. (x, 0) on the paper arm: only joint 1 pays for
joint 2).  With two joints the mean is the other joint's term exactly (:func:`other_joints`).

Named options (:class:`RLConfig`), each tested in ``test/test_rl.py``:

- TD3 (Fujimoto et al. 2018): twin critics, delayed actor, target policy smoothing
  (:class:`.agent.DDPGConfig` fields ``twin_critics``, ``policy_delay``, ``target_noise``);
- n-step returns: R = sum_{i<n} gamma^i r_i, bootstrapped with gamma^n (:class:`NStep`);
- action repeat: one decision every ``decision_period`` ticks, the action held in between
  and the per-tick rewards of a decision summed; gamma is per decision, so the horizon
  1 / (1 - gamma) decisions spans ``decision_period / (1 - gamma)`` ticks;
- reward scale c; observation scaling is the design's fixed feature scales (they ship with
  the weights, so the stage keeps them), optionally clipped per feature (the design's
  ``feature_clip``, :func:`.compensator.normalise_features`; it ships with the weights too);
- a curriculum over initial errors and payloads, in the arm's own terms
  (:func:`curriculum_ranges`: payload_scale on the paper arm, a share of the rated payload on
  a URDF arm);
- a centralised critic (``agent.central_critic``, MADDPG, Lowe et al. 2017; off by default;
  two joints only, refused in one line on a URDF arm: :func:`check_central`): joint j's
  replay stores o_j = [Gamma_j, Gamma_k] (own features first, k the other joint) and its
  critic(s) Q_j(o_j, a_j) see both joints (:func:`critic_observation`), where the critic of
  eq. 23-26 sees Gamma_j only; the actor stays mu_j(Gamma_j), 5 inputs;
- a behaviour-cloning term toward the starting actor, weight decaying linearly from
  ``bc_start`` to ``bc_end`` over ``bc_decay`` of the stage; ``bc_end`` one floor for every
  joint or one per joint (e.g. a higher floor that holds joint 2 near its start).

The actor kept is the best of the validations (seeded arms of the final curriculum ranges,
never the benchmark scenarios) by :func:`validation_metrics`; the log holds the held-out
RMS position error per validation (learning curves: ``tools/rl_curves.py``).
"""

import copy
from dataclasses import dataclass, field, replace
import time

import numpy as np
import torch

from .agent import DDPGAgent, DDPGConfig
from .compensator import OBS_DIM
from .replay import ReplayBuffer
from .training import _act, make_env, TrainConfig, VecArms


@dataclass(frozen=True)
class RLReward:
    """Weights and scales of the closed-loop reward (:func:`closed_loop_reward`)."""

    e1: float = 1.0
    e1_scale: float = 0.01
    """rad."""
    e2: float = 0.1
    e2_scale: float = 0.1
    """rad/s."""
    du: float = 0.5
    du_scale: float = 0.01
    """Normalised action change per tick."""
    effort: float = 10.0
    u_bound: float = 0.9
    """|u| beyond this is penalised (bounded effort, normalised action)."""
    clamp_bound: bool = False
    """
    Scale ``u_bound`` per joint by the share of a_max the plant applies: u_bound_j = u_bound
    min(1, limit_j / a_max_j) (:func:`effort_bound`; Panda's wrists: 12 of 50 N m), so the
    action beyond the plant's torque clamp is penalised; False: u_bound on every joint.
    """
    form: str = 'huber'
    """'huber' (pseudo-Huber h) or 'square'."""
    scale: float = 0.1
    """Reward scale c."""
    cross: object = 0.0
    """
    Joint-coupling weight x (dimensionless, >= 0): joint j's reward also carries the other
    joint's error terms times x (module docstring).  One number (both joints) or a pair
    (joint 1, joint 2); 0: off, the reward without the term bit for bit.
    """


def check_cross(cross, joints=2):
    """
    Return the per-joint coupling weights [x_1, ..., x_n] of ``RLReward.cross``.

    ``cross`` is one number (every joint) or one per joint (``joints`` of them).  Raises
    ValueError, saying why, for a weight that is not a finite number >= 0 or another count.
    """
    return _per_joint(cross, 'cross', 'weight', joints)


def _per_joint(value, name, what, joints=2):
    """Return one value per joint of one number or ``joints`` numbers, each finite, >= 0."""
    values = np.atleast_1d(np.asarray(value, dtype=np.float64))
    joints = int(joints)
    if values.ndim != 1 or values.size not in (1, joints):
        each = '(joint 1, joint 2)' if joints == 2 else '(one per joint)'
        raise ValueError(f'{name} needs 1 {what} or {joints} {each}, got {values.size}')
    if not np.all(np.isfinite(values)) or np.any(values < 0.0):
        raise ValueError(f'{name} {what}s must be finite and >= 0, got {values.tolist()}')
    return [float(v) for v in np.broadcast_to(values, (joints,))]


def other_joints(own):
    """
    Return the mean over the other joints k != j of ``own`` (last axis: the n >= 2 joints).

    out[..., j] = sum_{k != j} own[..., k] / (n - 1), the sum in joint order; with two joints
    it is the other joint's value exactly (own[..., ::-1], bit for bit).
    """
    own = np.asarray(own)
    n = np.shape(own)[-1] if np.ndim(own) else 0
    if n < 2:
        raise ValueError(f'the cross term needs errors with a last axis of >= 2 joints, got '
                         f'shape {np.shape(own)}')
    others = np.array([[k for k in range(n) if k != j] for j in range(n)])
    return own[..., others].sum(axis=-1) / (n - 1)


def closed_loop_reward(e1_next, e2_next, u, u_prev, w=RLReward(), u_bound=None):
    """
    Return the closed-loop reward per joint (module docstring), same shape as ``u``.

    Inputs: errors after the tick e1' (rad), e2' (rad/s), the applied and the previous
    normalised actions.  No hindsight target enters.  With a coupling weight
    (``w.cross`` > 0) the last axis must be the joints (n >= 2): joint j also pays c x_j
    times the mean of the other joints' error terms (:func:`other_joints`).  ``u_bound``
    (per joint, :func:`effort_bound`) replaces ``w.u_bound`` when given.
    """
    x1 = np.asarray(e1_next) / w.e1_scale
    x2 = np.asarray(e2_next) / w.e2_scale
    if w.form == 'square':
        h1, h2 = x1 ** 2, x2 ** 2
    elif w.form == 'huber':
        h1, h2 = np.sqrt(1.0 + x1 ** 2) - 1.0, np.sqrt(1.0 + x2 ** 2) - 1.0
    else:
        raise ValueError(f'unknown reward form {w.form!r} (huber, square)')
    du = (np.asarray(u) - np.asarray(u_prev)) / w.du_scale
    over = np.maximum(np.abs(u) - (w.u_bound if u_bound is None else u_bound), 0.0)
    own = w.e1 * h1 + w.e2 * h2
    joints = np.shape(own)[-1] if np.ndim(own) else 1
    cross = check_cross(w.cross, max(joints, 2))
    if not any(cross):
        return -w.scale * (w.e1 * h1 + w.e2 * h2 + w.du * du ** 2 + w.effort * over ** 2)
    other = np.asarray(cross) * other_joints(own)
    return -w.scale * (own + w.du * du ** 2 + w.effort * over ** 2 + other)


class NStep:
    """
    n-step returns over synchronised arms (all arms decide and reset together).

    ``push(obs, u, r)`` stores one decision (arrays with a leading arm axis) and, once n are
    stored, returns (obs_0, u_0, R, discount) with R = sum_{i<n} gamma^i r_i and discount =
    gamma^n (to bootstrap from the observation after the n-th decision); else None.
    ``clear()`` drops the incomplete tail (at an episode reset: time-limit truncation, the
    last n - 1 decisions of an episode are not stored).
    """

    def __init__(self, n, gamma):
        if int(n) < 1:
            raise ValueError(f'n-step must be >= 1, got {n}')
        self.n, self.gamma = int(n), float(gamma)
        self.weights = self.gamma ** np.arange(self.n)
        self.items = []

    def clear(self):
        """Forget the stored decisions."""
        self.items = []

    def push(self, obs, u, r):
        """Store a decision; return the oldest one's n-step sample when n are stored."""
        self.items.append((obs, u, r))
        if len(self.items) < self.n:
            return None
        obs0, u0, _ = self.items[0]
        ret = sum(wi * item[2] for wi, item in zip(self.weights, self.items))
        self.items.pop(0)
        return obs0, u0, ret, self.gamma ** self.n


@dataclass(frozen=True)
class RLConfig:
    """The RL stage (defaults: the shipped stage, see ``doc/ddpg.md``)."""

    steps: int = 20000
    """Env ticks of the stage."""
    decision_period: int = 1
    """Ticks per decision (action repeat)."""
    n_step: int = 10
    """Decisions per n-step return."""
    gamma: float = 0.995
    """Discount per decision."""
    noise_sigma: float = 0.02
    """Exploration noise std, normalised action (eq. 27)."""
    updates_every: int = 2
    """One gradient update per agent every this many decisions."""
    critic_warmup: int = 2000
    """Updates with the actor frozen (the critic learns the starting actor's Q first)."""
    batch_size: int = 256
    buffer_size: int = 300000
    bc_start: float = 1.0
    """Weight of (mu - mu_start)^2 in the actor loss at the first actor update."""
    bc_end: float = 0.0
    """Floor of the BC weight: one for both joints, or a pair (joint 1, joint 2)."""
    bc_decay: float = 0.5
    """Share of the actor updates over which the BC weight decays linearly to bc_end."""
    agent: DDPGConfig = DDPGConfig(actor_lr=1e-5, critic_lr=1e-3, twin_critics=True,
                                   policy_delay=2, target_noise=0.02, grad_clip=1.0,
                                   q_normalise=True)
    reward: RLReward = RLReward()
    initial_error: tuple = (0.4, 1.2)
    """Curriculum: half-width of the initial position error, rad, from the first to the last
    (both kinds of arms: Randomisation / RobotRanges ``initial_error``)."""
    payload: tuple = ((0.8, 1.2), (0.5, 1.5))
    """Curriculum: payload_scale range at the start and at the end (the paper arm)."""
    robot_payload: tuple = ((0.0, 0.5), (0.0, 1.0))
    """Curriculum of a URDF arm: payload range, share of its rated payload (RobotRanges
    ``payload``), at the start and at the end."""
    curriculum: float = 0.5
    """Share of the stage over which the curriculum ranges move from start to end."""
    episode_s: float = 3.0
    validate_every: int = 5000
    """Env ticks between validations (0: only at the start and the end)."""
    validation_arms: int = 32
    validation_s: float = 2.0
    select_ev: float = 1.0
    """Weight of the RMS velocity error in the selection cost (module docstring)."""
    per_joint_select: bool = True
    """Also try each joint's best validated actor together; keep it if it validates better."""
    validation_seed: int = None
    """Seed of the validation arms (None: seed + 5000; fix it to compare seeds' curves)."""
    seed: int = 0
    threads: int = 1
    base: TrainConfig = field(default_factory=TrainConfig)
    """Arms, law gains, design and randomisation (its ranges seed the curriculum)."""
    a_max_per_limit: float = None
    """
    URDF arm: bound the compensation of joint j by K times its effort limit, a_max_j =
    min(a_max_j, K limit_j) (K dimensionless, > 0; :func:`limit_bounds`), so the actor's whole
    range and its exploration noise (normalised, eq. 27) are in the joint's own torque terms;
    None: the recipe's a_max (today's stage, bit for bit; not in the checkpoint's metadata).
    """


def check_bc_end(bc_end, joints=2):
    """
    Return None for one BC floor (a number), or the per-joint floors [j1, ..., jn].

    Raises ValueError, saying why, for a floor that is not a finite number >= 0 or a count
    other than 1 or ``joints``.
    """
    floors = _per_joint(bc_end, 'bc_end', 'floor', joints)
    return None if np.ndim(bc_end) == 0 else floors


def check_central(central, joints):
    """Refuse (ValueError, one line) the centralised critic on an arm of other than 2 joints."""
    if central and joints != 2:
        raise ValueError(f'the centralised critic (--rl-central-critic) is two-joint '
                         f"(DDPGAgent's critic sees 2 joints), the arm has {joints}")


def critic_observation(obs, j, central):
    """
    Return joint j's stored observation: Gamma_j (N, 5), or [Gamma_j, Gamma_k] (N, 10).

    ``obs`` (N, 2, 5) the features of both joints; ``central`` (the agent's
    ``central_critic``, two joints only: :func:`check_central`) gives the centralised
    critic's input, own joint first, k = 1 - j.
    """
    if not central:
        return obs[:, j]
    return np.concatenate([obs[:, j], obs[:, 1 - j]], axis=-1)


def run_decision(env, u, k, reward=RLReward()):
    """
    Apply the normalised actions u (N, n) for k ticks (action repeat); return (obs, r).

    r (N, n) is the sum of the per-tick closed-loop rewards (:func:`closed_loop_reward`);
    the action-rate term sees the change only on the first tick of the decision.
    """
    r = np.zeros(np.shape(u))
    u_prev = env.u_prev
    obs = None
    bound = effort_bound(env, reward)
    for _ in range(int(k)):
        obs, _, _ = env.step(u)
        r += closed_loop_reward(env.e1, env.e2, u, u_prev, reward, bound)
        u_prev = u
    return obs, r


def effort_bound(env, reward):
    """
    Return the per-joint bound of |u| of ``reward.clamp_bound`` (None: ``reward.u_bound``).

    u_bound_j = u_bound min(1, limit_j / a_max_j), limit the plant's torque clamp (N m) and
    a_max the design's bound of the compensation (N m); None without a clamp.
    """
    limit = getattr(env.plant, 'torque_limit', None)
    if not reward.clamp_bound or limit is None:
        return None
    share = np.minimum(1.0, np.asarray(limit, dtype=float) / np.asarray(env.a_max))
    return reward.u_bound * share


def check_a_max_per_limit(k, urdf=True):
    """
    Return K of ``RLConfig.a_max_per_limit`` as a float (None stays None).

    Raises ValueError, in one line, for a K that is not a finite number > 0, or for any K on
    the paper arm (``urdf`` False: its a_max is the paper's, not derived from effort limits).
    """
    if k is None:
        return None
    if not urdf:
        raise ValueError('the per-limit bound (--rl-a-max-per-limit) is for a URDF arm '
                         "(--robot: its effort limits); the paper arm's a_max is the paper's")
    try:
        k = float(k)
    except (TypeError, ValueError):
        raise ValueError(f'a_max_per_limit must be a number > 0, got {k!r}') from None
    if not (np.isfinite(k) and k > 0.0):
        raise ValueError(f'a_max_per_limit must be a finite number > 0, got {k!r}')
    return k


def limit_bounds(config, model):
    """
    Return ``config`` with a_max_j <= K limit_j (``a_max_per_limit`` K; None: ``config``).

    The cap enters the arm's design rule (``RobotDesignRule.a_max_cap``, the smaller of the
    recipe's cap and K limit_j, N m), so the design's a_max_j = min(max(limit_j, a_min),
    cap_j) and, as the rule ties them, the d_hat feature scale a_max_j / d_hat_share
    (:func:`.training.robot_design`).  On Panda with K = 1: the wrists' (joints 5-7) a_max
    50 -> 12 N m, the other joints unchanged.  ``model``: the URDF arm (None: the paper arm,
    refused by :func:`check_a_max_per_limit`).
    """
    k = check_a_max_per_limit(config.a_max_per_limit, model is not None)
    if k is None:
        return config
    rule = config.base.robot_design
    cap = k * np.asarray(model.effort_limit, dtype=np.float64)
    if rule.a_max_cap is not None:
        cap = np.minimum(cap, np.asarray(rule.a_max_cap, dtype=np.float64))
    rule = replace(rule, a_max_cap=tuple(cap.tolist()))
    return replace(config, base=replace(config.base, robot_design=rule))


def curriculum_ranges(config, progress):
    """
    Return the arms' ranges at stage progress in [0, 1] (linear, then held).

    The paper arm: its Randomisation with ``initial_error`` (rad) and ``payload``
    (payload_scale); a URDF arm (``base.robot``): its RobotRanges with ``initial_error`` (rad)
    and ``robot_payload`` (share of the rated payload).
    """
    f = min(1.0, max(0.0, progress / config.curriculum)) if config.curriculum > 0 else 1.0
    if config.base.robot is None:
        ranges, payload = config.base.randomisation, config.payload
    else:
        ranges, payload = config.base.robot_ranges, config.robot_payload
    (p0, p1), (q0, q1) = payload
    e0, e1 = config.initial_error
    return replace(ranges, initial_error=e0 + f * (e1 - e0),
                   payload=(p0 + f * (q0 - p0), p1 + f * (q1 - p1)))


def stage_env(config, n, seed, progress, model=None):
    """Return the vectorised arms of the stage (:func:`.training.make_env`) at ``progress``."""
    b = config.base
    ranges = curriculum_ranges(config, progress)
    b = (replace(b, randomisation=ranges) if b.robot is None
         else replace(b, robot_ranges=ranges))
    return make_env(b, n, seed, model)


def validation_metrics(agents, config, model=None):
    """
    Return held-out metrics of the deterministic actors, acting every tick (as deployed).

    ``validation_arms`` seeded arms of the final curriculum ranges (seed ``validation_seed``
    or ``seed + 5000``, never the benchmark scenarios) run ``validation_s`` s: mean RMS
    position error E_s (rad) and velocity error E_v (rad/s) per joint, mean torque total
    variation per s (N m/s) and the selection cost mean(E_s)/0.01 + select_ev mean(E_v)/0.1.
    ``model``: the URDF arm's loaded model (None: loaded from ``base.robot``).
    """
    b = config.base
    env = stage_env(config, config.validation_arms,
                    config.seed + 5000 if config.validation_seed is None
                    else config.validation_seed, 1.0, model)
    obs = env.reset()
    n = int(round(config.validation_s / b.dt))
    se1 = np.zeros((env.n, env.joints))
    se2 = np.zeros((env.n, env.joints))
    tv = np.zeros((env.n, env.joints))
    tau_prev = None
    for _ in range(n):
        u = _act(agents, obs)
        obs, _, _ = env.step(u)
        tau = env.tau_prev  # the torque applied (clamped at the plant's limit, if any)
        if tau_prev is not None:
            tv += np.abs(tau - tau_prev)
        tau_prev = tau
        se1 += env.e1 ** 2
        se2 += env.e2 ** 2
    es = np.nan_to_num(np.sqrt(se1 / n), nan=10.0)
    ev = np.nan_to_num(np.sqrt(se2 / n), nan=100.0)
    cost = float(np.mean(es) / 0.01 + config.select_ev * np.mean(ev) / 0.1)
    return {'E_s': es.mean(axis=0).tolist(), 'E_v': ev.mean(axis=0).tolist(),
            'tv_per_s': (tv.mean(axis=0) / config.validation_s).tolist(), 'cost': cost}


@dataclass
class RLResult:
    """Output of :func:`train_rl`."""

    agents: list
    weights: object
    log: list
    wall_s: float
    env_ticks: int
    updates: int
    config: RLConfig = None


def _load_start(agents, start):
    """Set the agents' actors from ActorWeights ``start`` (None: keep the random init)."""
    if start is None:
        return
    if len(start.layers) != len(agents):
        raise ValueError(f'the start actor has {len(start.layers)} actors, the arm '
                         f'{len(agents)} joints')
    for j, agent in enumerate(agents):
        agent.load_actor_arrays(start.layers[j])


def train_rl(config=RLConfig(), start=None, progress=None, wall_offset=0.0, tick_offset=0):
    """
    Run the closed-loop RL stage from ``start`` (ActorWeights; None: untrained actors).

    Returns an :class:`RLResult` whose ``weights`` are the best validated actors (the start
    actor included: the stage never returns something worse on validation than it began
    with).  ``progress(entry)`` gets each log entry.  ``wall_offset`` and ``tick_offset``
    shift the logged wall time and env ticks (a stage after a warm start).  Seeded.
    """
    b = config.base
    if start is not None and start.feature_clip is not None and (
            start.design_clip() != b.design.feature_clip
            or start.feature_squash != b.design.feature_squash):
        raise ValueError(f'the start actor has feature_clip {start.design_clip()} '
                         f'(feature_squash {start.feature_squash}), the design of the stage '
                         f'{b.design.feature_clip} ({b.design.feature_squash}): give the same '
                         'clip and squash')
    model = None
    if b.robot is not None:
        from ..arm.urdf_model import UrdfModel
        model = UrdfModel.load(b.robot)
    given, config = config, limit_bounds(config, model)
    b = config.base
    joints = VecArms.joints if model is None else model.n
    per_joint_bc = check_bc_end(config.bc_end, joints)
    check_cross(config.reward.cross, joints)
    check_central(config.agent.central_critic, joints)
    bc_ends = [config.bc_end] * joints if per_joint_bc is None else per_joint_bc
    torch.set_num_threads(int(config.threads))
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed + 1)
    k = max(1, int(config.decision_period))
    env = stage_env(config, b.n_envs, config.seed + 2, 0.0, model)
    agents = [DDPGAgent(OBS_DIM, 1, config.agent, seed=config.seed + 10 + j)
              for j in range(joints)]
    _load_start(agents, start)
    for agent in agents:
        agent.sync_targets()
    start_actors = [copy.deepcopy(agent.actor) for agent in agents]
    for actor in start_actors:
        for p in actor.parameters():
            p.requires_grad_(False)
    central = bool(config.agent.central_critic)
    buffers = [ReplayBuffer(config.buffer_size, agents[j].critic_obs_dim, 1, aux_dim=1,
                            seed=config.seed + 20 + j) for j in range(joints)]
    nsteps = [NStep(config.n_step, config.gamma) for _ in range(joints)]
    episode_ticks = int(round(config.episode_s / b.dt))
    n_decisions = config.steps // k
    actor_updates_total = max(1, (n_decisions // max(1, config.updates_every)
                                  - config.critic_warmup) // max(1, config.agent.policy_delay))
    log, updates, actor_updates = [], 0, 0
    start_t = time.perf_counter()
    stats = {'reward': [], 'loss': []}

    def validate(tick):
        m = validation_metrics(agents, config, model)
        entry = {'tick': tick_offset + tick, 'phase': 'rl', 'updates': updates,
                 'wall_s': wall_offset + time.perf_counter() - start_t,
                 'reward': float(np.mean(stats['reward'])) if stats['reward'] else None,
                 'critic_loss': float(np.mean(stats['loss'])) if stats['loss'] else None,
                 'bc_weight': logged_bc(), 'validation': m}
        stats['reward'], stats['loss'] = [], []
        log.append(entry)
        if progress is not None:
            progress(entry)
        for j in range(joints):
            cj = m['E_s'][j] / 0.01 + config.select_ev * m['E_v'][j] / 0.1
            if best_joint[j] is None or cj < best_joint[j][0]:
                best_joint[j] = (cj, tick, agents[j].actor_arrays())
        return m['cost']

    def bc_weight(j=0):
        f = min(1.0, actor_updates / max(1.0, config.bc_decay * actor_updates_total))
        return config.bc_start + f * (bc_ends[j] - config.bc_start)

    def logged_bc():
        return bc_weight() if per_joint_bc is None else [bc_weight(j) for j in range(joints)]

    v0 = 0 if start is None else int(start.version)
    best_joint = [None] * joints
    best = (validate(0), 0, env.weights(agents, version=v0))
    obs = env.reset()
    tick = 0
    next_validation = config.validate_every
    for d in range(n_decisions):
        u = _act(agents, obs)
        u = np.clip(u + config.noise_sigma * rng.standard_normal(u.shape), -1.0, 1.0)
        obs0 = obs
        obs, r = run_decision(env, u, k, config.reward)
        tick += k
        stats['reward'].append(float(r.mean()))
        for j in range(joints):
            sample = nsteps[j].push(critic_observation(obs0, j, central), u[:, j:j + 1],
                                    r[:, j])
            if sample is not None:
                o0, a0, ret, disc = sample
                buffers[j].add(o0, a0, ret, critic_observation(obs, j, central),
                               aux=np.full((b.n_envs, 1), disc))
        if env.k >= episode_ticks:
            env.ranges = curriculum_ranges(config, tick / max(1, config.steps))
            obs = env.reset()
            for ns in nsteps:
                ns.clear()
        if len(buffers[0]) >= config.batch_size and d % config.updates_every == 0:
            warm = updates < config.critic_warmup
            for j in range(joints):
                agent = agents[j]
                batch = buffers[j].sample(config.batch_size)
                agent.config = agent.config._replace(bc_weight=bc_weight(j))
                with torch.no_grad():
                    target = start_actors[j](agent.own(torch.as_tensor(batch.obs))).numpy()
                info = agent.update(batch, update_actor=not warm, discount=batch.aux[:, 0],
                                    bc_target=target)
                stats['loss'].append(info.critic_loss)
            if not warm and (updates - config.critic_warmup) % max(
                    1, config.agent.policy_delay) == 0:
                actor_updates += 1
            updates += 1
        if config.validate_every and tick >= next_validation and d + 1 < n_decisions:
            next_validation += config.validate_every
            cost = validate(tick)
            if cost < best[0]:
                best = (cost, tick, env.weights(agents, version=v0 + updates))
    cost = validate(tick)
    if cost < best[0]:
        best = (cost, tick, env.weights(agents, version=v0 + updates))
    selected = {'selected_tick': tick_offset + best[1], 'validation_cost': best[0]}
    if config.per_joint_select and len({bj[1] for bj in best_joint}) > 1:
        # Each joint's best actor, validated together (the joints are coupled); kept if better.
        final = [agent.actor_arrays() for agent in agents]
        for j in range(joints):
            agents[j].load_actor_arrays(best_joint[j][2])
        m = validation_metrics(agents, config, model)
        if m['cost'] < best[0]:
            best = (m['cost'], None, env.weights(agents, version=v0 + updates))
            selected = {'selected_tick': [tick_offset + bj[1] for bj in best_joint],
                        'validation_cost': m['cost'], 'per_joint': True,
                        'combined_validation': m}
        for j in range(joints):
            agents[j].load_actor_arrays(final[j])
    log.append(selected)
    return RLResult(agents, best[2], log, time.perf_counter() - start_t, tick, updates,
                    given)


def quick_rl_config(**changes):
    """Return a tiny RL configuration (tests, smoke runs) with ``changes`` applied."""
    base = replace(TrainConfig(), n_envs=8)
    cfg = RLConfig(steps=400, critic_warmup=20, batch_size=64, buffer_size=5000,
                   validate_every=200, validation_arms=4, validation_s=0.2, base=base,
                   n_step=3)
    return replace(cfg, **changes)
