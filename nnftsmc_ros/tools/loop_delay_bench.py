"""
``loop-delay``: the time-delay laws in a late real-time loop, with and without the hand-over.

For each law and loop pattern (every m-th state answered, d periods late) it runs
:func:`nnftsmc_ros.control.late_loop.run_late_loop` twice, ``max_loop_delay`` 0 (no
hand-over) and the controller's default, and prints the peak |tau| (N m), the RMS position
error per joint over the last 2/3 of the run (rad) and the hand-overs::

    python -m nnftsmc_ros.tools.loop_delay_bench [--scenario FILE] [--seconds 6]
"""

import argparse

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.late_loop import run_late_loop
from nnftsmc_ros.control.parameters import PARAMETERS
from nnftsmc_ros.learning.compensator import default_checkpoint_path, load_compensator
from nnftsmc_ros.tools.cli import HelpFormatter

PATTERNS = ((1, 0), (2, 1), (3, 2), (4, 3), (5, 4))
LAWS = ('nnftsmc', 'tde_nnftsmc', 'ddpg_nnftsmc')


def main(argv=None):
    """Print the table; return 0."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip('`'),
                                     formatter_class=HelpFormatter)
    parser.add_argument('--scenario', default=None, help='scenario YAML (default: paper)')
    parser.add_argument('--seconds', type=float, default=6.0, help='run length, s')
    parser.add_argument('--max-loop-delay', type=float,
                        default=PARAMETERS['max_loop_delay'].default,
                        help='the hand-over threshold, periods')
    args = parser.parse_args(argv)
    scenario = load_scenario(args.scenario)
    print('law, every m-th state, d late: peak N m, E_s1 / E_s2 rad | with the hand-over')
    for law in LAWS:
        # Loaded once: every run starts an episode, which resets the compensator's state.
        comp = load_compensator(default_checkpoint_path()) if law == 'ddpg_nnftsmc' else None
        for every, late in PATTERNS:
            cells = []
            for limit in (0.0, args.max_loop_delay):
                r = run_late_loop(scenario, law, every, late, limit, args.seconds, comp)
                handed = (r.step.loop.counts['degradations'] if law != 'nnftsmc' else '-')
                cells.append(f'{r.peak_torque:7.0f}, {r.rms_error[0]:.4f} / '
                             f'{r.rms_error[1]:.4f} ({handed} hand-overs)')
            print(f'{law:13s} {every} {late}: {cells[0]} | {cells[1]}', flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
