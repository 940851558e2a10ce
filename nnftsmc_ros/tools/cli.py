"""
``nnftsmc <verb> [args]``: every tool of the package behind one command, ROS 2 style.

Like ``ros2 topic echo`` or ``ros2 bag info``, one umbrella command with verbs, so that no
tool name clashes with anything on PATH or in the shell (``echo`` is a shell builtin: use
``nnftsmc echo``)::

    nnftsmc bringup --loop                 # the graph, episode after episode
    nnftsmc echo /joint_states --once      # like ros2 topic echo
    nnftsmc bag info runs/bag1             # like ros2 bag info
    nnftsmc <verb> --help                  # every option with its default

The old per-tool executables (``install/nnftsmc_ros/lib/nnftsmc_ros/<tool>``, ``ros2 run
nnftsmc_ros <tool>``) stay, as aliases of the verbs.  Every tool runs through
:func:`run_tool`: a bad path, argument or file ends in one line ``<tool>: error: ...`` and a
non-zero exit, never a traceback (``NNFTSMC_TRACEBACK=1`` shows it, for debugging).
"""

import argparse
import contextlib
import copy
import importlib
import os
import signal
import sys
from typing import Callable, List, Optional

#: verb -> (module with ``main(argv)``, one-line summary).
VERBS = {
    'bringup': ('nnftsmc_ros.tools.bringup', 'start the graph (arm_sim, controller, ...) '
                'as a launch file would; errors per episode, --loop'),
    'demo': ('nnftsmc_ros.tools.demo', 'the main job: learn online over ROS, compare the '
             'five laws, write a report'),
    'benchmark': ('nnftsmc_ros.tools.benchmark', 'run the laws on a scenario (headless or '
                  '--ros), Tables 4-5, CSVs, figures'),
    'train': ('nnftsmc_ros.tools.train', 'train the DDPG compensator headless'),
    'train-from-bags': ('nnftsmc_ros.tools.train_from_bags', 'train the compensator from '
                        'rosbag2 bags'),
    'ddpg-eval': ('nnftsmc_ros.tools.ddpg_eval', 'untrained vs trained compensator on '
                  'scenarios'),
    'echo': ('nnftsmc_ros.tools.echo', 'print a topic live or from a bag (like ros2 topic '
             'echo)'),
    'topic': ('nnftsmc_ros.tools.topic', "list / info / hz / type / echo of the graph's "
              'topics (like ros2 topic)'),
    'param': ('nnftsmc_ros.tools.param', "list / get / set / describe / dump / load a node's "
              'parameters (like ros2 param)'),
    'plot': ('nnftsmc_ros.tools.plot', 'plot topic fields live or from a bag'),
    'bag': ('nnftsmc_ros.tools.bag', 'bag info / reindex / repair (like ros2 bag)'),
    'ros-benchmark': ('nnftsmc_ros.tools.ros_benchmark', 'lockstep ticks/s and real-time '
                      'timeliness of the ROS graph'),
    'bag-benchmark': ('nnftsmc_ros.tools.bag_benchmark', 'recorder (or player) at 1 kHz: '
                      'loss and CPU'),
    'headless-bag': ('nnftsmc_ros.tools.headless_bag', 'write a bag of a headless run'),
    'rl-eval': ('nnftsmc_ros.tools.rl_eval', 'every law on the unseen set and the issue-9 '
                'goal checks'),
    'rl-curves': ('nnftsmc_ros.tools.rl_curves', 'learning curves (mean and spread over '
                  'seeds) as PNG'),
    'fault-campaign': ('nnftsmc_ros.harness.fault_campaign', 'SIGINT / SIGKILL the nodes at '
                       'random moments: deaths, non-finite outputs, data lost'),
    'fleet': ('nnftsmc_ros.tools.fleet', 'N namespaced arms learning into one trainer '
              '(locally or one netns per host); report'),
    'loop-delay': ('nnftsmc_ros.tools.loop_delay_bench', 'the time-delay laws in a late '
                   'real-time loop, with and without the hand-over to NNFTSMC'),
    'send': ('nnftsmc_ros.tools.send', 'send a JointTrajectory to the controller; --wait TOL'),
    'weights-key': ('nnftsmc_ros.tools.weights_key', 'make the key file that signs the actor '
                    'weights (trainer and controllers)'),
}
#: The installed per-tool executables (setup.py console scripts) and their verbs.
ALIASES = {verb.replace('-', '_'): verb for verb in VERBS}


class HelpFormatter(argparse.RawDescriptionHelpFormatter,
                    argparse.ArgumentDefaultsHelpFormatter):
    """
    Every option's ``--help`` line ends with its default, also an option without help text.

    Not for flags (store_true / store_false), nor where the help text already names the
    default; descriptions keep their line breaks.
    """

    def _shows_default(self, action) -> bool:
        return (bool(action.option_strings) and action.default is not argparse.SUPPRESS
                and action.nargs != 0 and not action.required
                and 'default' not in (action.help or '').lower())

    def _format_action(self, action):
        if action.help is None and self._shows_default(action):
            action = copy.copy(action)
            action.help = '(default: %(default)s)'
        return super()._format_action(action)

    def _get_help_string(self, action):
        text = (action.help or '').strip()
        if not self._shows_default(action):
            return text
        return f'{text} (default: %(default)s)'.strip()


def sub_verb_parser(prog: str, description: str, names: List[str]):
    """
    Return ``(parser, verbs)``: a verb's parser whose sub-verb ``names`` is required.

    ``verbs`` is the argparse sub-parser action (``verbs.add_parser(...)``); the parsed
    sub-verb is ``args.verb``.  ``nnftsmc param`` and ``nnftsmc topic`` are made this way.
    """
    parser = argparse.ArgumentParser(prog=prog, description=description,
                                     formatter_class=HelpFormatter)
    verbs = parser.add_subparsers(dest='verb', metavar='{' + ','.join(names) + '}')
    verbs.required = True
    return parser, verbs


def _one_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    if isinstance(err, KeyError) or not text:
        return f'{type(err).__name__}: {err}'
    if isinstance(err, OSError) and err.filename and str(err.filename) not in text[0]:
        return f'{text[0]}: {err.filename}'
    return text[0] if len(text) == 1 else f'{text[0]} (...)'


def run_tool(main: Callable[[Optional[List[str]]], Optional[int]],
             argv: Optional[List[str]] = None, prog: Optional[str] = None) -> int:
    """
    Run a tool's ``main(argv)``; return its exit code, one error line instead of a traceback.

    argparse's usage errors are one line too, ``<prog>: error: <message> (<prog> --help
    shows the usage)``, exit code 2 (:func:`one_line_usage_errors`); ``--help`` exits 0;
    Ctrl-C gives 130; any other exception ``<prog>: error: <message>`` on stderr and exit
    code 1.
    """
    prog = prog or os.path.basename(sys.argv[0] or 'nnftsmc')
    try:
        with one_line_usage_errors(prog):
            code = main(argv)
    except SystemExit as exit_:
        return exit_.code if isinstance(exit_.code, int) else (0 if exit_.code is None else 1)
    except KeyboardInterrupt:
        _ignore_sigint()  # leaving: a second Ctrl-C must not interrupt the goodbye
        sys.stderr.write(f'{prog}: interrupted\n')
        return 130
    except Exception as err:  # noqa: B902 - every error of a tool ends in one line
        if os.environ.get('NNFTSMC_TRACEBACK'):
            raise
        sys.stderr.write(f'{prog}: error: {_one_line(err)}\n')
        return 1
    return int(code or 0)


@contextlib.contextmanager
def one_line_usage_errors(prog: str):
    """
    While active, every argparse error is one line: ``<prog> [sub]: error: <message> (...)``.

    Instead of argparse's usage block (5-10 lines) before the error: the message and where
    the usage is (``--help``), exit code 2.  ``prog`` replaces the parser's own first word
    (a tool's ``prog='echo'`` becomes ``nnftsmc echo``; a sub-command keeps its word).
    """
    original = argparse.ArgumentParser.error

    def error(parser, message):
        words = (parser.prog or prog).split()
        name = ' '.join([prog] + words[1:]) if words and words[0] != prog.split()[0] \
            else ' '.join(words) or prog
        parser.exit(2, f'{name}: error: {message} ({name} --help shows the usage)\n')

    argparse.ArgumentParser.error = error
    try:
        yield
    finally:
        argparse.ArgumentParser.error = original


def _ignore_sigint():
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread
        pass


def usage() -> str:
    """Return the umbrella command's help text."""
    width = max(len(v) for v in VERBS)
    lines = ['usage: nnftsmc <verb> [--help] [args ...]', '',
             'DDPG-NNFTSMC on ROS 2: every tool of nnftsmc_ros as a verb. '
             '`nnftsmc <verb> --help` shows its options and their defaults.', '', 'verbs:']
    lines += [f'  {verb:<{width}}  {summary}' for verb, (_, summary) in VERBS.items()]
    lines += ['', 'Nodes: `ros2 run nnftsmc_ros <node>` on a ROS install, here '
              'install/nnftsmc_ros/lib/nnftsmc_ros/<node> (arm_sim, controller, trainer, '
              'recorder, player).']
    return '\n'.join(lines) + '\n'


def run_verb(verb: str, argv: List[str]) -> int:
    """Run ``nnftsmc <verb> argv``; return the exit code."""
    if verb not in VERBS:
        sys.stderr.write(f'nnftsmc: error: unknown verb {verb!r} (one of '
                         f'{", ".join(VERBS)}; nnftsmc --help)\n')
        return 2
    prog = f'nnftsmc {verb}'
    saved = sys.argv[0]
    sys.argv[0] = prog  # argparse's default prog
    try:
        module, error, interrupted = _import_holding_sigint(VERBS[verb][0])
        if interrupted:  # Ctrl-C while the verb's module (numpy, torch) loaded
            sys.stderr.write(f'{prog}: interrupted\n')
            return 130
        if error is not None:
            sys.stderr.write(f'{prog}: error: cannot load {VERBS[verb][0]}: {error}\n')
            return 1
        return run_tool(module.main, argv, prog)
    finally:
        sys.argv[0] = saved


def _import_holding_sigint(name):
    """
    Import module ``name`` with SIGINT held, as the launcher holds it for the entry point.

    Return (module or None, ImportError or None, whether a SIGINT came meanwhile).  A
    KeyboardInterrupt raised inside an import can come out as another error (numpy's C
    extensions turn it into an ImportError: 'PyCapsule_Import could not import module
    "datetime"'), so the signal is kept and answered once the import is over.
    """
    held = []
    try:
        previous = signal.signal(signal.SIGINT, lambda signum, _frame: held.append(signum))
    except ValueError:  # not the main thread: signals are not this thread's to hold
        previous = None
    module = error = None
    try:
        module = importlib.import_module(name)
    except ImportError as err:
        error = err
    except KeyboardInterrupt:  # a handler of the imported code raised it
        held.append(signal.SIGINT)
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    return module, error, bool(held)


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point of ``nnftsmc``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ('-h', '--help', 'help'):
        sys.stdout.write(usage())
        return 0 if argv else 2
    return run_verb(argv[0], argv[1:])


def _alias(verb: str) -> Callable[[], int]:
    def entry() -> int:
        return run_verb(verb, sys.argv[1:])
    entry.__name__ = verb.replace('-', '_')
    entry.__doc__ = f'Entry point of the per-tool executable, alias of ``nnftsmc {verb}``.'
    return entry


# The per-tool console scripts (setup.py): ``bringup = nnftsmc_ros.tools.cli:bringup``, ...
for _name, _verb in ALIASES.items():
    globals()[_name] = _alias(_verb)


if __name__ == '__main__':
    sys.exit(main())
