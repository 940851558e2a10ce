"""
What learning adds: the DDPG compensator against its untrained self and against NNFTSMC.

Runs headless (the same loop as ``benchmark``) on the default scenario and on any scenario
files given, for: ``nnftsmc`` (as printed), ``tde_nnftsmc`` (the non-learned expert the
compensator is warm-started on), ``ddpg_nnftsmc`` with no compensator (a = 0), with
an untrained actor (random init, seed 0) and with the checkpoint; prints RMS position and
velocity errors and torque total variation per joint, and the compensator's own inference time
(p50 / p99 over 20000 calls, both joints)::

    python -m nnftsmc_ros.tools.ddpg_eval [--checkpoint PATH] [SCENARIO.yaml ...]
"""

import argparse
import os
import sys

from nnftsmc_ros.arm.scenario import load_scenario, ScenarioError
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.learning.compensator import (ActorWeights, benchmark_inference, Compensator,
                                              CompensatorDesign, default_checkpoint_path,
                                              load_checkpoint, WeightError)
from nnftsmc_ros.reporting.report import write_json


def run_case(scenario, law_name, weights=None):
    """Return the metrics of one law (with optional actor weights) on a scenario."""
    law = build_law(scenario, law_name)
    if weights is not None:
        law.set_compensator(Compensator(weights, law.nominal, scenario.dt))
    return run_episode(scenario, law).metrics()


def load_inputs(checkpoint, scenario_paths, json_path):
    """
    Read the checkpoint and every scenario, check the --json target; before any run.

    Return (checkpoint path, (weights, metadata), [scenarios]); raise ValueError with a
    one-line message naming the bad path (missing, unreadable or malformed).
    """
    path = checkpoint or default_checkpoint_path()
    if not path:
        raise ValueError('no checkpoint given and the shipped one was not found; '
                         'pass --checkpoint PATH')
    if not os.path.isfile(path):
        raise ValueError(f'checkpoint {path!r} does not exist')
    try:
        loaded = load_checkpoint(path)
        scenarios = [load_scenario(p) for p in [None] + list(scenario_paths)]
    except (WeightError, ScenarioError) as exc:
        raise ValueError(str(exc).splitlines()[0]) from None
    if json_path:
        directory = os.path.dirname(os.path.abspath(json_path))
        if not os.path.isdir(directory) or not os.access(directory, os.W_OK):
            raise ValueError(f'cannot write --json {json_path!r}: {directory} is not a '
                             'writable directory')
    return path, loaded, scenarios


def main(argv=None):
    """Print the comparison table (and JSON with --json); return 0 (1 on a bad input)."""
    from nnftsmc_ros.tools.cli import HelpFormatter
    p = argparse.ArgumentParser(prog='ddpg_eval', description=__doc__.split('\n\n')[0].strip())
    p.formatter_class = HelpFormatter
    p.add_argument('scenarios', nargs='*', help='scenario YAML files (default scenario first)')
    p.add_argument('--checkpoint', default=None, help='default: the shipped checkpoint')
    p.add_argument('--scenario', action='append', default=[], metavar='FILE',
                   help='one more scenario YAML (repeatable; same as the positional ones)')
    p.add_argument('--json', default=None, help='also write the numbers to this file')
    args = p.parse_args(argv)
    try:
        path, (trained, meta), scenarios = load_inputs(args.checkpoint,
                                                       list(args.scenarios) + list(args.scenario),
                                                       args.json)
    except ValueError as exc:
        print(f'ddpg_eval: error: {exc}', file=sys.stderr)
        return 1
    untrained = ActorWeights.random(CompensatorDesign(), seed=0)
    timing = benchmark_inference(Compensator(trained))
    print(f'checkpoint {path} (weights version {trained.version}); compensator inference '
          f'p50 {timing["p50_us"]:.1f} us, p99 {timing["p99_us"]:.1f} us (both joints)')
    out = {'checkpoint': path, 'inference': timing, 'scenarios': {}}
    cases = [('nnftsmc', 'nnftsmc', None), ('tde_nnftsmc', 'tde_nnftsmc', None),
             ('ddpg a=0', 'ddpg_nnftsmc', None),
             ('ddpg untrained', 'ddpg_nnftsmc', untrained),
             ('ddpg trained', 'ddpg_nnftsmc', trained)]
    for scenario in scenarios:
        print(f'\n{scenario.name}')
        print(f'  {"case":<15} {"E_s1":>8} {"E_s2":>8} {"E_v1":>8} {"E_v2":>8} '
              f'{"TV1":>9} {"TV2":>9}')
        rows = {}
        for label, law, weights in cases:
            m = run_case(scenario, law, weights)
            keys = ('rms_position', 'rms_velocity', 'torque_tv_per_s')
            rows[label] = {k: m[k] for k in keys}
            e, v, tv = m['rms_position'], m['rms_velocity'], m['torque_tv_per_s']
            print(f'  {label:<15} {e[0]:8.4f} {e[1]:8.4f} {v[0]:8.4f} {v[1]:8.4f} '
                  f'{tv[0]:9.0f} {tv[1]:9.0f}')
        out['scenarios'][scenario.name] = rows
    if args.json:
        write_json(args.json, out, indent=1)
    return 0


if __name__ == '__main__':
    from nnftsmc_ros.tools.cli import run_tool
    sys.exit(run_tool(main))
