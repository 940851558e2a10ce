"""
Measure the stable range of every gain, headless: the numbers behind the gain bounds.

For each law and gain, the other gains at their defaults, :func:`edge` searches (doubling or
halving, then bisection on a log scale) the nearest value above and below the default for
which the closed loop of :func:`nnftsmc_ros.control.simulate.run_episode` on the scenario is
no longer stable.  A run is *stable* when it completes every tick with finite numbers, max
|q - q_d| < :data:`STABLE_ERROR` and max |tau| < :data:`STABLE_TORQUE` N m (the controller's
default ``fault_torque``: above it the node latches a fault anyway).  A stable run may still
track poorly (a small kd gives errors of 2 rad): the bounds are about stability, tracking is
the benchmark's business.

::

    python -m nnftsmc_ros.control.gain_sweep [--scenario F] [--laws nnftsmc,...] [--json F]
    python -m nnftsmc_ros.control.gain_sweep --scenario F --laws tsmc --steps 3000 \
        --try '{kd: 10}' '{kd: 20, switching_gain: 5}'

The second form measures tracking instead (:func:`tracking`: E_s and TV per joint, their max
and mean) for each gain set given, on the scenario's arm (its default gains below the ones
given, ``controllers.default_gains``).  The third picks one gain per joint
(:func:`pick_per_joint`), the gain set of ``--try`` (at most one) below it::

    python -m nnftsmc_ros.control.gain_sweep --scenario F --laws ntsmc --steps 3000 \
        --ladder kd --try '{beta: 3}'

how the URDF arms' defaults were chosen (doc/n_joints.md, "Default gains").

The bounds in :data:`nnftsmc_ros.control.controllers.GAIN_BOUNDS` come from this on the
default scenario (dt = 1 ms), checked at the bound on the unseen scenarios
(doc/ros_graph.md, "Gain bounds").
"""

import argparse
import dataclasses
import math
import sys

import numpy as np

from .controllers import DEFAULT_GAINS, GAIN_BOUNDS, validate_gains
from .simulate import build_law, run_episode
from ..arm.scenario import load_scenario
from ..reporting.report import write_json

#: N m; a run whose torque exceeds this is not stable (the node's default fault_torque).
STABLE_TORQUE = 1e4
#: rad; a run whose tracking error exceeds this (a full turn) is not stable.
STABLE_ERROR = 2.0 * math.pi


def run(scenario, law, gains, compensator=None):
    """
    Return (stable, max |e1| rad, max |tau| N m) of one headless run with ``gains``.

    ``gains`` (a full dict, validated by the caller, possibly beyond :data:`GAIN_BOUNDS`)
    are set on the law directly; ``run_episode`` resets the law with them.
    """
    # The law's own stability edge: no actuator limit (a limit only slows the divergence
    # down, and the bounds must hold for arms with any limit).
    scenario = dataclasses.replace(scenario, torque_limit=None)
    ctl = build_law(scenario, law, None, compensator)
    ctl.set_gains(dict(gains), bounds={})
    try:
        ep = run_episode(scenario, ctl)
    except (ArithmeticError, ValueError):
        return False, math.inf, math.inf
    if ep.diverged_at is not None or len(ep.t) < scenario.steps:
        return False, math.inf, math.inf
    table = ep.table()
    if not np.all(np.isfinite(table)):
        return False, math.inf, math.inf
    err = float(np.max(np.abs(ep.q - ep.qd)))
    tau = float(np.max(np.abs(ep.tau)))
    return err < STABLE_ERROR and tau < STABLE_TORQUE, err, tau


def tracking(scenario, law, gains=None, steps=None, compensator=None):
    """
    Return {max_E_s, mean_E_s (rad), max_TV (N m/s), diverged_at} of one headless run.

    ``gains`` (number or list per joint) on top of the arm's defaults, validated with the
    bounds; ``steps`` ticks (None: the whole scenario).  Max and mean over the joints.
    """
    ep = run_episode(scenario, build_law(scenario, law, gains, compensator), steps=steps)
    m = ep.metrics()
    return {'max_E_s': float(np.max(m['rms_position'])),
            'mean_E_s': float(np.mean(m['rms_position'])),
            'max_TV': float(np.max(m['torque_tv_per_s'])), 'diverged_at': m['diverged_at'],
            'E_s': [float(v) for v in m['rms_position']],
            'TV': [float(v) for v in m['torque_tv_per_s']]}


#: The values :func:`pick_per_joint` tries (x 2 from 5 to the bound of kd and kv, 160).
LADDER = (5.0, 10.0, 20.0, 40.0, 80.0, 160.0)
#: A joint chatters when its torque TV (N m/s) is above this fraction of 2 tau_max / dt, the
#: TV of a torque flipping between its limits at every tick.
CHATTER_FRACTION = 0.05


def pick_per_joint(scenario, law, key, gains=None, steps=None, ladder=LADDER):
    """
    Return ({value: tracking}, picks): per joint, the ``key`` of ``ladder`` that tracks best.

    Every value of ``ladder`` for all joints at once (``gains`` below it); for joint j the
    pick is the value with the least E_s of joint j (to 4 digits; the smaller value on a tie)
    among the runs that did not diverge and whose TV of joint j is below
    :data:`CHATTER_FRACTION` x 2 tau_max_j / dt (tau_max: the plant's clamp; none: no TV
    test).  The laws cancel the coupling through M~, so the joints' picks hardly interact;
    the caller checks the list of picks (``--try``) on the arm's held-out scenarios.
    """
    law_obj = build_law(scenario, law, gains)
    limit = law_obj.torque_limit
    runs = {v: tracking(scenario, law, dict(gains or {}, **{key: v}), steps) for v in ladder}
    picks = []
    for j in range(law_obj.n):
        scale = math.inf if limit is None else CHATTER_FRACTION * 2.0 * limit[j] / scenario.dt
        ok = [(round(r['E_s'][j], 4), v) for v, r in runs.items()
              if r['diverged_at'] is None and r['TV'][j] < scale]
        picks.append(min(ok)[1] if ok else None)
    return runs, picks


def _unbounded(law, key):
    """Return the gains with the measured upper bound of ``law.key`` lifted (for the sweep)."""
    return {k: v for k, v in GAIN_BOUNDS.get(law, {}).items() if k != key}


def edge(scenario, law, key, compensator=None, start=None, limit=1e9, rel=0.05, factor=2.0):
    """
    Return the unstable value of ``law.key`` nearest to ``start`` found, or None.

    Multiplies ``start`` (default: the default gain, or 1e-3 for a default of 0) by
    ``factor`` (2: upwards, 0.5: downwards) until a run is unstable or ``limit`` is passed
    (upwards; downwards: the admissible low end or 1e-6), then bisects on a log scale to
    ``rel``.
    """
    default = DEFAULT_GAINS[law][key]
    good = float(start if start is not None else default)
    if good <= 0.0:
        good = 1e-3
    bad = None
    value = good
    while (value <= limit) if factor > 1.0 else (value >= 1e-6):
        value = value * factor
        stable = _try(scenario, law, key, value, compensator)
        if stable is None:  # outside the admissible range: no unstable value inside it
            return None
        if not stable:
            bad = value
            break
        good = value
    if bad is None:
        return None
    while max(bad / good, good / bad) > 1.0 + rel:
        mid = math.sqrt(good * bad)
        if _try(scenario, law, key, mid, compensator):
            good = mid
        else:
            bad = mid
    return bad


def _try(scenario, law, key, value, compensator):
    """Return whether the run with ``law.key = value`` is stable (None: not admissible)."""
    try:
        gains = validate_gains(law, {key: value}, bounds=_unbounded(law, key))
    except ValueError:
        return None
    return run(scenario, law, gains, compensator)[0]


#: Mantissas of the "nice" bound values (1, 1.5, 2, ... 8 times a power of ten).
NICE = (1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0)
#: A bound keeps this margin to the measured edge: at most 0.8 x an upper edge, at least
#: 1.25 x a lower one.
MARGIN = 0.8


def nice_values(limit, stop):
    """Yield the nice values from ``limit`` towards ``stop`` (both included if nice)."""
    low, high = sorted((limit, stop))
    exponents = range(math.floor(math.log10(low)) - 1, math.floor(math.log10(high)) + 2)
    values = sorted({float(f'{m * 10.0 ** e:.12g}') for e in exponents for m in NICE})
    inside = [v for v in values if low <= v <= high]
    yield from (reversed(inside) if limit > stop else inside)


def propose(scenarios, law, key, bad, upper, compensator=None):
    """
    Return the bound proposed for the measured edge ``bad`` (upper or lower).

    That is the nice value nearest to MARGIN x ``bad`` (inside it) that is stable on every
    scenario, or the default if none is.
    """
    default = DEFAULT_GAINS[law][key]
    limit = bad * MARGIN if upper else bad / MARGIN
    for value in nice_values(limit, max(default, 1e-3 * limit)):
        if all(_try(sc, law, key, value, compensator) for sc in scenarios):
            return value
    return default


def main(argv=None):
    """Sweep every gain of the laws asked for; print (and optionally write) the edges."""
    parser = argparse.ArgumentParser(prog='gain_sweep', description=__doc__.split('\n')[1])
    parser.add_argument('--scenario', default=None, help='scenario YAML (default: default)')
    parser.add_argument('--laws', default=','.join(DEFAULT_GAINS), help='comma-separated')
    parser.add_argument('--gains', default='', help='only these gain names (comma-separated)')
    parser.add_argument('--checkpoint', default='default',
                        help="ddpg_nnftsmc compensator ('default': shipped; 'none')")
    parser.add_argument('--check', nargs='*', default=[],
                        help='scenario YAMLs the proposed bounds must also be stable on')
    parser.add_argument('--json', default=None, help='write the results here')
    parser.add_argument('--try', dest='tries', nargs='*', default=None,
                        help='gain sets to measure tracking with (YAML mappings, e.g. '
                             '"{kd: 10}"), instead of the stability sweep')
    parser.add_argument('--steps', type=int, default=None,
                        help='--try / --ladder: ticks per run (default: the whole scenario)')
    parser.add_argument('--ladder', default=None, metavar='GAIN',
                        help='pick GAIN per joint from 5, 10, ..., 160 (the --try set below)')
    ns = parser.parse_args(argv)
    scenario = load_scenario(ns.scenario) if ns.scenario else load_scenario()
    if ns.ladder is not None:
        return _main_ladder(parser, ns, scenario)
    if ns.tries is not None:
        return _main_tracking(parser, ns, scenario)
    checks = [scenario] + [load_scenario(path) for path in ns.check]
    only = {g for g in ns.gains.split(',') if g}
    results = {}
    for law in ns.laws.split(','):
        comp = None
        if law == 'ddpg_nnftsmc' and ns.checkpoint != 'none':
            from ..learning.compensator import default_checkpoint_path, load_compensator
            path = default_checkpoint_path() if ns.checkpoint == 'default' else ns.checkpoint
            comp = load_compensator(path) if path else None
        for key in DEFAULT_GAINS[law]:
            if only and key not in only:
                continue
            if key == 'nodes':
                continue  # a compute-time bound, not a stability one (doc/ros_graph.md)
            default = DEFAULT_GAINS[law][key]
            if isinstance(default, list):
                continue  # a per-joint default (tde kv, a_max): no bound of one number
            bad = edge(scenario, law, key, comp)
            low = edge(scenario, law, key, comp, factor=0.5) if default > 0 else None
            proposed = (None if low is None else propose(checks, law, key, low, False, comp),
                        None if bad is None else propose(checks, law, key, bad, True, comp))
            results[f'{law}.{key}'] = {'default': default, 'first_unstable': bad,
                                       'unstable_below': low, 'proposed': proposed,
                                       'bound': GAIN_BOUNDS.get(law, {}).get(key)}
            print(f'{law}.{key}: default {default:g}, first unstable above '
                  f'{"none up to 1e9" if bad is None else f"{bad:.4g}"}, below '
                  f'{"none" if low is None else f"{low:.4g}"}; proposed {proposed}, bound '
                  f'{GAIN_BOUNDS.get(law, {}).get(key)}', flush=True)
    if ns.json:
        write_json(ns.json, results, indent=1)
    return 0


def _gain_set(parser, text):
    """Return the ``--try`` mapping ``text``, or exit 2 with one line."""
    import yaml
    try:
        gains = yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        parser.exit(2, f'gain_sweep: --try {text!r}: {exc}\n')
    if not isinstance(gains, dict):
        parser.exit(2, f'gain_sweep: --try {text!r}: expected a mapping gain: value\n')
    return gains


def _per_joint(values, digits):
    return ' / '.join(f'{v:.{digits}f}' for v in values)


def _main_tracking(parser, ns, scenario):
    """Measure :func:`tracking` for every law and ``--try`` gain set; print (and write)."""
    results = {}
    for law in ns.laws.split(','):
        for text in ns.tries or ['{}']:
            try:
                out = tracking(scenario, law, _gain_set(parser, text), ns.steps)
            except ValueError as exc:
                parser.exit(2, f'gain_sweep: {exc}\n')
            results[f'{law} {text}'] = out
            print(f'{law} {text}: max E_s {out["max_E_s"]:.4f} rad, mean E_s '
                  f'{out["mean_E_s"]:.4f} rad, max TV {out["max_TV"]:.0f} N m/s, diverged '
                  f'{out["diverged_at"]}; per joint E_s {_per_joint(out["E_s"], 4)} rad, TV '
                  f'{_per_joint(out["TV"], 0)} N m/s', flush=True)
    if ns.json:
        write_json(ns.json, results, indent=1)
    return 0


def _main_ladder(parser, ns, scenario):
    """Pick ``--ladder`` per joint for every law (:func:`pick_per_joint`); print (and write)."""
    if ns.tries is not None and len(ns.tries) > 1:
        parser.exit(2, 'gain_sweep: --ladder takes at most one --try gain set\n')
    base = _gain_set(parser, ns.tries[0]) if ns.tries else {}
    results = {}
    for law in ns.laws.split(','):
        try:
            runs, picks = pick_per_joint(scenario, law, ns.ladder, base, ns.steps)
        except ValueError as exc:
            parser.exit(2, f'gain_sweep: {exc}\n')
        for value, out in runs.items():
            print(f'{law} {ns.ladder} {value:g}: per joint E_s {_per_joint(out["E_s"], 4)} '
                  f'rad, TV {_per_joint(out["TV"], 0)} N m/s, diverged {out["diverged_at"]}',
                  flush=True)
        print(f'{law} {base}: {ns.ladder} per joint {picks}', flush=True)
        results[law] = {'runs': {str(v): r for v, r in runs.items()}, 'picks': picks}
    if ns.json:
        write_json(ns.json, results, indent=1)
    return 0


if __name__ == '__main__':
    sys.exit(main())
