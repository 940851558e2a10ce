"""
The closed-loop publication guard of online training (no rclpy): rollouts, not hindsight.

A candidate actor pair is published only if headless closed-loop rollouts of the
DDPG-NNFTSMC law with it (:func:`nnftsmc_ros.control.simulate.run_episode` with
:func:`~nnftsmc_ros.control.simulate.build_law`, the loop the benchmark runs; the law gains of
training, ``e2_boundary`` 0.05 rad/s) score not worse than the published pair on the same
*guard scenarios*, within a declared tolerance.

Guard scenarios (:func:`guard_scenarios`): ``draws`` scenarios drawn, seeded, from the
training distribution (:class:`~nnftsmc_ros.learning.training.Randomisation`: payload
0.5-1.5, friction 0-4 N m, disturbance 0-20 N m, model error +-20 %, multi-sines of 1-3
terms, initial error U(+-0.4 rad) on half of them, at rest), *without* the share of the
default reference (``p_default`` is 0 here), so the demo's scenario (q_d = sin t from rest,
default plant) is not among them; plus any scenario files given.  Each is cut to a window of
``window_s`` seconds from its start (the reaching phase included), with the default torque
limit [400, 200] N m unless the file sets one.  For a URDF arm (``scenario_file`` names a
scenario with a ``robot:``) the draws are that arm's own (:func:`draw_robot_scenario_dicts`:
payload 0 to the rated payload at the tool point, friction and disturbance 0-2x the shipped
scenarios' defaults, model error +-20 %, one sine per joint within its range and half its
velocity limit), the rollouts run on its URDF plant and nominal model
(:func:`nnftsmc_ros.arm.robot_plant.plant_and_model`, through ``run_episode``), and every
scenario file must be of the same arm.

Cost of one rollout, per joint j (dimensionless; weights of :class:`GuardCost`)::

    c_j = E_s,j / 0.01 rad + E_v,j / 0.1 rad/s + TV_j / 1000 N m/s

E_s, E_v the RMS position and velocity errors over the window (eq. 34), TV the torque total
variation per second.  The cost of an actor pair is the mean of c_j over scenarios and joints.
A candidate is accepted if every rollout is finite (no divergence, no non-finite action:
the law would replace it by 0, the guard counts it as a failure) and

    mean_s,j c_s,j(candidate) <= (1 + tolerance) mean_s,j c_s,j(published)   and
    c_s,j(candidate) <= (1 + scenario_tolerance) c_s,j(published)   for every s and j,

so a gain on one joint or scenario may pay for at most ``scenario_tolerance`` (20 %) of loss
on another; on the scenario files (the task the trainer serves, e.g. its nominal-model twin)
each of E_s, E_v and TV of every joint must also stay within (1 + ``metric_tolerance``, 10 %)
of the published pair's: the combined cost alone let E_s of one joint grow by 12 % there.

The same tests are also made against the *start* pair (:attr:`ClosedLoopGuard.start`: the
first published pair the guard scored that ran finite, e.g. the shipped checkpoint the trainer
latched).  Judged only against the last publication, the slack could add up over several:
two accepted steps of +20 % on one scenario are +44 % over the start.  With both references
the guarantee holds for whatever is published: its mean cost is not above the start pair's
(times 1 + tolerance), no scenario's joint cost more than ``scenario_tolerance`` above the
start pair's, no metric on the files more than ``metric_tolerance`` above it.

:meth:`ClosedLoopGuard.choose` also tries the candidate of each joint alone with the published
actors of the others (when the candidates of all the changed joints together, the 'pair',
fail), and takes the lowest-cost variant that passes.  A variant
stops at the first scenario where it exceeds the per-scenario cap (it has failed already), so
a clearly worse candidate costs about one rollout; the published pair's scores are cached.

:class:`GuardWorker` runs the guard's rollouts (:func:`choose_job`, :func:`own_rows_job`) in
one worker *process* (spawn start method, started at the first job), so that the trainer's
executor thread keeps taking transitions and publishing diagnostics meanwhile (a worker
thread would hold the GIL for the rollouts); a worker that dies is counted and replaced.
This module imports no torch (training's defaults are imported where they are used), so
the worker starts without it.
"""

from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
import math
import multiprocessing
import signal
import time

import numpy as np

from .compensator import Compensator, WeightError
from ..arm.scenario import load_scenario, scenario_from_dict, ScenarioError
from ..control.simulate import build_law, run_episode


#: The per-joint metrics the files' cap compares (key of ``Episode.metrics()``, name).
METRICS = (('rms_position', 'E_s'), ('rms_velocity', 'E_v'), ('torque_tv_per_s', 'TV'))


@dataclass(frozen=True)
class GuardCost:
    """Scales of the closed-loop cost c_j = E_s / pos + E_v / vel + TV / tv (per joint)."""

    pos: float = 0.01
    """rad: E_s of 0.01 rad costs 1."""
    vel: float = 0.1
    """rad/s: E_v of 0.1 rad/s costs 1."""
    tv: float = 1000.0
    """N m/s: a torque total variation of 1000 N m/s costs 1 (0: TV not counted)."""

    def joint_costs(self, metrics):
        """Return c_j (n,) of one rollout's metrics (``Episode.metrics()``)."""
        es = np.asarray(metrics['rms_position'], dtype=np.float64)
        ev = np.asarray(metrics['rms_velocity'], dtype=np.float64)
        cost = es / self.pos + ev / self.vel
        if self.tv > 0:
            cost = cost + np.asarray(metrics['torque_tv_per_s'], dtype=np.float64) / self.tv
        return cost


@dataclass(frozen=True)
class ClosedLoopConfig:
    """Guard scenarios, window, tolerances (the trainer's ``guard_*`` parameters)."""

    draws: int = 8
    """Scenarios drawn from the training distribution (without the default reference)."""
    seed: int = 1000
    """Seed of the draws (fixed: the same scenarios at every check and every run)."""
    scenarios: tuple = ()
    """Scenario files added to the draws."""
    window_s: float = 2.0
    """s of each rollout, from the scenario's start."""
    tolerance: float = 0.0
    """Relative slack on the mean cost."""
    scenario_tolerance: float = 0.2
    """Relative slack on each scenario's and joint's cost (caps any one regression)."""
    metric_tolerance: float = 0.1
    """On the scenario *files* only: relative slack on each of E_s, E_v, TV per joint."""
    cost: GuardCost = field(default_factory=GuardCost)
    scenario_file: str = ''
    """A scenario of the arm served: the draws are for its robot (empty: the paper's arm)."""

    def validate(self):
        """Raise ValueError with the reason for a value that cannot work."""
        if int(self.draws) < 0:
            raise ValueError(f'guard_draws must be >= 0, got {self.draws!r}')
        if int(self.draws) == 0 and not self.scenarios:
            raise ValueError('the closed-loop guard needs guard scenarios: guard_draws >= 1 '
                             'or guard_scenarios files')
        if not (math.isfinite(self.window_s) and 0.01 <= self.window_s <= 60.0):
            raise ValueError(f'guard_window must be in [0.01, 60] s, got {self.window_s!r}')
        for name in ('tolerance', 'scenario_tolerance', 'metric_tolerance'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'guard_{name} must be finite and >= 0, got {value!r}')
        c = self.cost
        if not (c.pos > 0 and c.vel > 0 and c.tv >= 0 and all(
                math.isfinite(v) for v in (c.pos, c.vel, c.tv))):
            raise ValueError(f'guard cost scales must be finite, pos and vel > 0: {c}')


def draw_scenario_dicts(n, seed, ranges=None, window_s=2.0, dt=0.001):
    """
    Return ``n`` scenario dictionaries drawn from the training distribution, seeded.

    The ranges are those of :class:`~.training.Randomisation` (per joint 1-3 sines, total
    amplitude, frequencies, phases, offset; payload, friction, disturbance, model error; an
    initial error U(+-initial_error) on half the draws, at rest), without its share of the
    default reference.  ``ranges`` None: training's default ranges.
    """
    if ranges is None:
        from .training import Randomisation
        ranges = Randomisation()
    rng = np.random.default_rng(int(seed))
    out = []
    for i in range(int(n)):
        payload = float(rng.uniform(*ranges.payload))
        friction = float(rng.uniform(*ranges.friction))
        dist = float(rng.uniform(*ranges.disturbance))
        err = float(rng.uniform(*ranges.model_error))
        reference, q0 = [], []
        for _ in range(2):
            k = int(rng.integers(1, 4))
            split = rng.dirichlet(np.ones(k))
            amp = float(rng.uniform(*ranges.amplitude)) * split
            w = rng.uniform(*ranges.frequency, k)
            phase = rng.uniform(0.0, 2.0 * np.pi, k)
            offset = float(rng.uniform(*ranges.offset))
            reference.append({'offset': offset, 'sines': [
                {'amplitude': float(a), 'frequency': float(f), 'phase': float(p)}
                for a, f, p in zip(amp, w, phase)]})
            q0.append(offset + float(np.sum(amp * np.sin(phase))))
        e0 = rng.uniform(-ranges.initial_error, ranges.initial_error, 2)
        if rng.random() < 0.5:
            q0 = [q + float(e) for q, e in zip(q0, e0)]
        out.append({'name': f'guard_draw_{seed}_{i}', 'duration': float(window_s), 'dt': dt,
                    'initial_state': {'position': q0, 'velocity': [0.0, 0.0]},
                    'reference': reference,
                    'plant': {'payload_scale': payload, 'friction': friction,
                              'disturbance_amplitude': dist},
                    'model_error': err})
    return out


#: Per URDF arm without an entry in ``arm.robot_scenarios.ARMS``: rated payload (kg) and
#: tool point (m, in the last joint's frame) of the drawn guard scenarios.
OTHER_ARM = {'rated': 1.0, 'tcp': (0.0, 0.0, 0.0)}


def draw_robot_scenario_dicts(n, seed, spec, model, window_s=2.0, dt=0.001):
    """
    Return ``n`` guard scenario dictionaries of a URDF arm, drawn seeded.

    ``spec`` the scenario's :class:`~nnftsmc_ros.arm.scenario.RobotSpec`, ``model`` its
    :class:`~nnftsmc_ros.arm.urdf_model.UrdfModel` (joint limits).  Per draw: payload
    U(0, rated) at the tool point (``arm.robot_scenarios.ARMS``), friction and disturbance
    U(0, 2) times the shipped defaults (1 % Coulomb, 0.5 % viscous, 2 % disturbance of the
    effort limits: ``plant_section``), model error U(+-0.2); per joint one sine about a
    centre drawn in the middle half of the range, amplitude U(0.1, 0.5) of the room left to
    the nearer limit (at most pi), frequency U(0.3, 1.5) rad/s lowered so that the peak speed
    is at most half the velocity limit; an initial error U(+-0.1 rad) on half the draws
    (inside the limits), at rest.
    """
    from ..arm.robot_scenarios import ARMS, plant_section
    arm = ARMS.get(spec.name, OTHER_ARM) if spec.urdf is None else OTHER_ARM
    rng = np.random.default_rng(int(seed))
    lo = np.maximum(model.position_lower, -2.0 * np.pi)
    hi = np.minimum(model.position_upper, 2.0 * np.pi)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    robot = {'name': spec.name} if spec.urdf is None else {'urdf': spec.urdf}
    out = []
    for i in range(int(n)):
        plant = plant_section(model, arm['tcp'], float(rng.uniform(0.0, arm['rated'])),
                              friction=float(rng.uniform(0.0, 2.0)),
                              disturbance=float(rng.uniform(0.0, 2.0)))
        err = float(rng.uniform(-0.2, 0.2))
        centre = mid + rng.uniform(-0.5, 0.5, model.n) * half
        room = np.minimum(np.minimum(centre - lo, hi - centre), np.pi)
        amp = rng.uniform(0.1, 0.5, model.n) * room
        freq = np.minimum(rng.uniform(0.3, 1.5, model.n),
                          0.5 * model.velocity_limit / np.maximum(amp, 1e-9))
        phase = rng.uniform(0.0, 2.0 * np.pi, model.n)
        q0 = centre + amp * np.sin(phase)
        e0 = rng.uniform(-0.1, 0.1, model.n)
        if rng.random() < 0.5:
            q0 = np.clip(q0 + e0, model.position_lower, model.position_upper)
        out.append({'name': f'guard_draw_{spec.name}_{seed}_{i}', 'duration': float(window_s),
                    'dt': dt, 'robot': dict(robot),
                    'initial_state': {'position': [float(q) for q in q0],
                                      'velocity': [0.0] * model.n},
                    'reference': [{'offset': float(c), 'sines': [
                        {'amplitude': float(a), 'frequency': float(f), 'phase': float(p)}]}
                        for c, a, f, p in zip(centre, amp, freq, phase)],
                    'plant': plant, 'model_error': err})
    return out


def nominal_twin_dict(data):
    """
    Return the nominal-model twin of a scenario dictionary (the YAML's content).

    Same reference, initial state, duration, payload and torque limit, but none of what the
    controller does not model: no friction, no disturbance, no model error.  It is what a
    trainer could simulate of the task it serves (the reference and the nominal model), not
    the plant it runs on.
    """
    twin = dict(data)
    twin['name'] = f"{data.get('name', 'scenario')}_nominal_twin"
    plant = dict(data.get('plant') or {})
    plant.update(friction=0.0, disturbance_amplitude=0.0)
    twin['plant'] = plant
    twin['model_error'] = 0.0
    twin.pop('description', None)
    return twin


def guard_scenarios(config):
    """
    Return the guard's scenarios: the seeded draws, then the files, cut to the window.

    The draws are for the arm of ``config.scenario_file`` (the paper's arm without one);
    a file of another arm is a ScenarioError (one line).
    """
    from dataclasses import replace
    spec = load_scenario(config.scenario_file).robot if config.scenario_file else None
    if spec is None:
        dicts = draw_scenario_dicts(config.draws, config.seed, window_s=config.window_s)
    else:
        from ..arm.urdf_model import UrdfModel
        dicts = draw_robot_scenario_dicts(config.draws, config.seed, spec,
                                          UrdfModel.load(spec.source), config.window_s)
    scenarios = [scenario_from_dict(d) for d in dicts]
    for path in config.scenarios:
        sc = load_scenario(path)  # ScenarioError (one line) on a bad file
        if _arm_name(sc.robot) != _arm_name(spec):
            raise ScenarioError(f'{path} is a scenario of {_arm_name(sc.robot)}, the arm of the '
                                f'guard is {_arm_name(spec)}')
        scenarios.append(replace(sc, duration=min(sc.duration, float(config.window_s))))
    return scenarios


def _arm_name(spec):
    return 'paper_arm' if spec is None else (spec.urdf or spec.name)


def record_rows(weights, scenarios, design, gains=None, every=10):
    """
    Return transition rows (m, 12 n) of headless rollouts of ``weights`` on ``scenarios``.

    Every ``every``-th tick of each rollout (:class:`.live.TransitionRecorder`, u* with the
    gains of ``design``), law gains ``gains`` (default: training's).  The trainer's own
    held-out rows (:class:`.online.OnlineTrainer`, ``guard_own_rows``): their u* is that of
    simulated plants, which no transition source can feed.
    """
    from .live import row_width, TransitionRecorder
    if gains is None:
        from .training import LAW_GAINS as gains
    out = []
    for sc in scenarios:
        law = build_law(sc, 'ddpg_nnftsmc', dict(gains))
        rec = TransitionRecorder(Compensator(weights, law.nominal, sc.dt), design)
        law.set_compensator(rec)
        with np.errstate(all='ignore'):
            run_episode(sc, law)
        out.append(rec.drain()[::max(1, int(every))])
    return np.concatenate(out) if out else np.zeros((0, row_width(weights.n_joints)))


@dataclass
class Evaluation:
    """Closed-loop scores of one actor pair on the guard scenarios."""

    costs: np.ndarray
    """(n_scenarios, n): c_j per scenario and joint (inf where a rollout failed)."""
    metrics: list
    """Per scenario: E_s, E_v, TV (per joint) and diverged_at."""
    wall_s: float
    error: str = ''

    @property
    def scenario_costs(self):
        """Return (n_scenarios,): the mean of c_j over the joints."""
        return self.costs.mean(axis=1)

    @property
    def cost(self):
        """Return the mean cost over scenarios and joints (inf if any rollout failed)."""
        return float(np.mean(self.costs)) if self.costs.size else float('inf')

    @property
    def finite(self):
        """Return True if every rollout ran to its end with finite scores."""
        return not self.error and bool(np.all(np.isfinite(self.costs)))

    def summary(self):
        """Return a JSON-able summary: the guard log's entry."""
        return {'cost': self.cost, 'scenario_costs': [float(c) for c in self.scenario_costs],
                'wall_s': self.wall_s, 'error': self.error}


@dataclass
class Decision:
    """Outcome of :meth:`ClosedLoopGuard.choose`."""

    choice: str
    """'pair' (the candidates of every changed joint), 'j1' (joint 1's candidate only), 'j2',
    ..., or '' (rejected)."""
    evaluation: Evaluation
    """Of the chosen variant (of the best rejected one if rejected)."""
    published: Evaluation
    tried: dict
    wall_s: float
    start: Evaluation = None
    """Of the start pair (:attr:`ClosedLoopGuard.start`), None before one ran finite."""
    taken: tuple = ()
    """The indices of the joints whose candidate actor is taken (empty if rejected)."""

    @property
    def accepted(self):
        """Return True if a variant passed."""
        return bool(self.choice)

    @property
    def joints(self):
        """Return the indices (0 ... n-1) of the joints whose candidate actor is taken."""
        return tuple(self.taken)

    def summary(self):
        """Return a JSON-able summary."""
        return {'choice': self.choice, 'cost': self.evaluation.cost,
                'cost_published': self.published.cost,
                'scenario_costs': [float(c) for c in self.evaluation.scenario_costs],
                'scenario_costs_published': [float(c) for c in
                                             self.published.scenario_costs],
                'cost_start': None if self.start is None else self.start.cost,
                'tried': dict(self.tried), 'wall_s': self.wall_s,
                'error': self.evaluation.error}


def mix(candidate, published, joints):
    """Return ActorWeights with the candidate's actors for ``joints``, the published ones else."""
    layers = [candidate.layers[j] if j in joints else published.layers[j]
              for j in range(candidate.n_joints)]
    return candidate.with_layers(layers)


class _Counting:
    """A compensator that counts its non-finite outputs (the law replaces them by 0)."""

    def __init__(self, compensator):
        self.compensator = compensator
        self.nonfinite = 0

    def bind(self, nominal, dt):
        self.compensator.bind(nominal, dt)

    def __getattr__(self, name):
        return getattr(self.compensator, name)

    def __call__(self, signals):
        a = self.compensator(signals)
        if not np.all(np.isfinite(a)):
            self.nonfinite += 1
        return a


class ClosedLoopGuard:
    """
    Score actor pairs in closed loop on fixed guard scenarios; choose what may be published.

    Parameters
    ----------
    config : ClosedLoopConfig
        Scenarios, window, tolerances, cost scales (validated here).
    gains : dict or None
        Law gains of the rollouts (default: training's, ``e2_boundary`` 0.05 rad/s).

    """

    def __init__(self, config=ClosedLoopConfig(), gains=None):
        config.validate()
        self.config = config
        if gains is None:
            from .training import LAW_GAINS as gains
        self.gains = dict(gains)
        try:
            self.scenarios = guard_scenarios(config)
        except ScenarioError as exc:
            raise ValueError(f'guard_scenarios: {exc}') from None
        self._published = None  # (flat vector bytes, Evaluation)
        self.start = None
        """Evaluation of the start pair: the first published pair scored that ran finite."""

    def evaluate(self, weights, cap=None):
        """
        Return the :class:`Evaluation` of ``weights`` (never raises on bad weights).

        ``cap`` (n_scenarios, n): stop at the first scenario whose cost exceeds it (the
        variant has failed the per-scenario test of :meth:`passes` already); the scenarios
        not run keep an infinite cost and ``error`` says where it stopped.
        """
        start = time.perf_counter()
        n = len(self.scenarios)
        costs = np.full((n, weights.n_joints), np.inf)
        metrics = []
        try:
            weights.validate()
        except WeightError as exc:
            return Evaluation(costs, metrics, time.perf_counter() - start,
                              f'invalid weights: {exc}')
        for i, sc in enumerate(self.scenarios):
            law = build_law(sc, 'ddpg_nnftsmc', dict(self.gains))
            comp = _Counting(Compensator(weights, law.nominal, sc.dt))
            law.set_compensator(comp)
            with np.errstate(all='ignore'):
                m = run_episode(sc, law).metrics()
            metrics.append({'name': sc.name, 'rms_position': m['rms_position'],
                            'rms_velocity': m['rms_velocity'],
                            'torque_tv_per_s': m['torque_tv_per_s'],
                            'diverged_at': m['diverged_at'],
                            'nonfinite_actions': comp.nonfinite})
            if m['diverged_at'] is None and not comp.nonfinite:
                c = self.config.cost.joint_costs(m)
                costs[i] = np.where(np.isfinite(c), c, np.inf)
            if cap is not None and not np.all(costs[i] <= cap[i]):
                return Evaluation(costs, metrics, time.perf_counter() - start,
                                  f'above the cap on {sc.name}: stopped after {i + 1} of '
                                  f'{n} scenarios')
        return Evaluation(costs, metrics, time.perf_counter() - start)

    def evaluate_published(self, weights):
        """Return the evaluation of the published pair (cached while it does not change)."""
        key = weights.to_flat()[0][8:].tobytes()  # without the header (its version)
        if self._published is None or self._published[0] != key:
            self._published = (key, self.evaluate(weights))
        if self.start is None and self._published[1].finite:
            self.start = self._published[1]
        return self._published[1]

    def passes(self, candidate, published, start=None):
        """
        Return True if Evaluation ``candidate`` may replace Evaluation ``published``.

        The mean cost (scenarios and joints) not above the published pair's times
        (1 + tolerance), no scenario's joint cost above its times (1 + scenario_tolerance): a
        gain on one joint may pay for at most that much loss on the other, per scenario; and
        on the scenario files (the task, e.g. a nominal-model twin of it) none of E_s, E_v,
        TV of either joint above the published pair's times (1 + metric_tolerance).  With
        ``start`` (the start pair's Evaluation, :attr:`start` in :meth:`choose`) the same
        tests against it as well, so that the slack does not add up over publications.
        """
        if not candidate.finite:
            return False
        if not published.finite:
            return True  # anything finite beats a published pair that fails in closed loop
        references = [published]
        if start is not None and start is not published:
            references.append(start)
        return all(self._within(candidate, ref) for ref in references)

    def _within(self, candidate, reference):
        """Return True if ``candidate`` is within the tolerances of finite ``reference``."""
        cfg = self.config
        if candidate.cost > reference.cost * (1.0 + cfg.tolerance):
            return False
        if not np.all(candidate.costs <= reference.costs * (1.0 + cfg.scenario_tolerance)):
            return False
        limit = 1.0 + cfg.metric_tolerance
        for i in range(int(cfg.draws), len(self.scenarios)):  # the files: each metric
            c, p = candidate.metrics[i], reference.metrics[i]
            for key, _ in METRICS:
                if not np.all(np.asarray(c[key]) <= limit * np.asarray(p[key])):
                    return False
        return True

    def choose(self, candidate, published, changed=(0, 1)):
        """
        Return the :class:`Decision` between ActorWeights ``candidate`` and ``published``.

        ``changed`` are the joints whose candidate actor differs from the published one.  With
        two or more changed, all of them together (the 'pair') are tried first; if that fails,
        each joint's candidate alone (with the other joints' published actors); the passing
        variant of lowest cost wins.
        """
        start = time.perf_counter()
        pub = self.evaluate_published(published)
        first = self.start
        cap = None
        if pub.finite:
            ref = pub.costs if first is None else np.minimum(pub.costs, first.costs)
            cap = ref * (1.0 + self.config.scenario_tolerance)
        changed = tuple(sorted(set(changed)))
        variants = [('pair', changed)] if len(changed) > 1 else []
        variants += [(f'j{j + 1}', (j,)) for j in changed]
        tried, passing, best_fail = {}, [], None
        for name, joints in variants:
            if passing and passing[0][1] == 'pair':
                break  # the pair passed: the single joints are not tried
            try:
                ev = self.evaluate(mix(candidate, published, joints), cap)
            except WeightError as exc:  # a non-finite actor of the variant
                ev = Evaluation(np.full((len(self.scenarios), candidate.n_joints), np.inf),
                                [], 0.0,
                                f'invalid weights: {exc}')
            tried[name] = ev.cost if ev.finite else None  # None: failed (stopped early)
            if self.passes(ev, pub, first):
                passing.append((ev.cost, name, joints, ev))
            elif best_fail is None or (ev.finite and ev.cost < best_fail.cost):
                best_fail = ev
        wall = time.perf_counter() - start
        if passing:
            _, name, joints, ev = min(passing, key=lambda item: item[0])
            self._published = (mix(candidate, published, joints).to_flat()[0][8:].tobytes(),
                               ev)
            return Decision(name, ev, pub, tried, wall, first, joints)
        return Decision('', best_fail if best_fail is not None else pub, pub, tried, wall,
                        first)


def choose_job(guard, candidate, published, changed):
    """
    Return (Decision, guard) of :meth:`ClosedLoopGuard.choose` (run in the worker process).

    The guard comes back with its caches (the published pair's evaluation, the start pair),
    which the caller keeps: the worker holds no state between two jobs, so a replaced worker
    judges exactly as the one that died would have.
    """
    return guard.choose(candidate, published, changed), guard


def own_rows_job(weights, scenarios, design, gains):
    """Return :func:`record_rows` (run in the worker process: numpy only, no torch)."""
    return record_rows(weights, scenarios, design, gains)


def _worker_start():
    """Run first in the worker: a stop signal is its parent's (which ends it), SIGTERM kills."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


#: Seconds :meth:`GuardWorker.close` waits for the executor's manager thread (a bound on a
#: hang; it ends as soon as its worker processes are gone).
MANAGER_JOIN_S = 10.0


def _spawn_pool():
    """Return a pool of one worker process started with spawn (no fork of rclpy's threads)."""
    return ProcessPoolExecutor(1, mp_context=multiprocessing.get_context('spawn'),
                               initializer=_worker_start)


class WorkerDied(RuntimeError):
    """The guard's worker process died before it returned a job's result."""


class GuardWorker:
    """
    One worker process for the guard's rollouts, started at the first job, replaced if it dies.

    ``factory`` returns the executor (default: a ProcessPoolExecutor of one spawned process;
    a test may give a thread pool).  :meth:`result` raises :class:`WorkerDied` (and counts
    :attr:`deaths`) when the process died under a job; the next :meth:`submit` starts a new
    one.  :meth:`close` stops it without waiting for a job in flight.
    """

    def __init__(self, factory=None):
        """Start nothing yet."""
        self.factory = factory or _spawn_pool
        self._pool = None
        self.deaths = 0
        self.jobs = 0

    def submit(self, fn, *args):
        """Return the Future of ``fn(*args)`` in the worker (started or replaced if needed)."""
        for attempt in (0, 1):
            if self._pool is None:
                self._pool = self.factory()
            try:
                future = self._pool.submit(fn, *args)
            except BrokenProcessPool:  # it died between two jobs
                self._lost()
                if attempt:
                    raise WorkerDied('the guard worker died at its start') from None
                continue
            self.jobs += 1
            return future

    def result(self, future):
        """Return the job's result; WorkerDied (counted) if the process died under it."""
        try:
            return future.result()
        except BrokenProcessPool:
            self._lost()
            raise WorkerDied('the guard worker process died during the job') from None

    def _lost(self):
        self.deaths += 1
        self._drop(wait=False)

    def pids(self):
        """Return the process ids of the worker (empty before the first job, or threads)."""
        return sorted(getattr(self._pool, '_processes', None) or {})

    def _drop(self, wait):
        pool, self._pool = self._pool, None
        if pool is None:
            return
        # A job in flight is not waited for: stop the process (Python 3.14 has
        # terminate_workers for this; 3.11 keeps them in _processes).
        processes = list((getattr(pool, '_processes', None) or {}).values())
        # A process pool's shutdown(wait=False) forgets its manager thread, so the later
        # shutdown(wait=True) no longer joins it: keep it here.  Left running at the
        # interpreter's exit, it closes its wake-up pipe while concurrent.futures' exit hook
        # writes to it (CPython 3.11: "OSError: [Errno 9] Bad file descriptor" printed by
        # threading._shutdown after a trainer's clean stop).
        manager = getattr(pool, '_executor_manager_thread', None)
        pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            if process.is_alive():
                process.terminate()
        for process in processes:
            process.join(5.0)
            if process.is_alive():
                process.kill()
        if wait:
            pool.shutdown(wait=True)  # a thread pool's (tests) threads are joined here
            if manager is not None:
                manager.join(MANAGER_JOIN_S)  # its workers are gone: it ends at once

    def close(self):
        """Stop the worker (a job in flight is abandoned)."""
        self._drop(wait=True)
