"""Build script of the nnftsmc_ros ament_python package."""

import functools
from glob import glob
import subprocess

from setuptools import find_packages, setup
from setuptools.command.install_scripts import install_scripts

package_name = 'nnftsmc_ros'

# Every executable, as `ros2 run nnftsmc_ros <name>` would start it: the nodes, the umbrella
# command `nnftsmc <verb>` and, as its aliases, the per-tool executables.
NODES = ('arm_sim', 'controller', 'trainer', 'recorder', 'player', 'foxglove_bridge',
         'composed')
TOOLS = ('benchmark', 'train', 'bringup', 'echo', 'plot', 'demo', 'bag', 'bag_benchmark',
         'ros_benchmark', 'train_from_bags', 'headless_bag', 'ddpg_eval', 'fault_campaign',
         'rl_eval', 'rl_curves', 'fleet', 'weights_key')
EXECUTABLES = {name: f'nnftsmc_ros.nodes.{name}:main' for name in NODES}
EXECUTABLES['nnftsmc'] = 'nnftsmc_ros.tools.cli:main'
EXECUTABLES.update({name: f'nnftsmc_ros.tools.cli:{name}' for name in TOOLS})

# The installed executables: a few lines that find the package's site-packages next to the
# script (no `source install/setup.bash` needed; an explicit PYTHONPATH still wins) and call
# the entry point, instead of setuptools' template, which looks the entry point up with
# importlib.metadata (a raw PackageNotFoundError without the sourced PYTHONPATH, and slow).
# A Ctrl-C must never end one with a traceback, also while the interpreter starts (its `site`
# import and the `.pth` files take 10-200 ms, during which a KeyboardInterrupt is a "Fatal
# Python error" with a traceback): the shebang starts Python through `env --block-signal`, so
# SIGINT / SIGTERM stay pending until the script's first lines hold them in `_held`;
# nnftsmc_ros.ros.stop.run_entry_point then hands them to the node or tool (ros/stop.py).
SCRIPT = """import signal as _signal, sys as _sys  # nnftsmc_ros launcher (setup.py SCRIPT)
_held = []  # SIGINT / SIGTERM that came before the program took them over


def _hold(signum, _frame):
    _held.append(signum)


for _sig in (_signal.SIGINT, _signal.SIGTERM):
    if _signal.getsignal(_sig) is not _signal.SIG_IGN:
        _signal.signal(_sig, _hold)
_signal.pthread_sigmask(_signal.SIG_UNBLOCK, (_signal.SIGINT, _signal.SIGTERM))
import os as _os  # noqa: E402
_site = _os.path.normpath(_os.path.join(_os.path.dirname(_os.path.realpath(__file__)), '..',
                          'python%d.%d' % _sys.version_info[:2], 'site-packages'))
if _os.path.isdir(_site) and _site not in [_os.path.normpath(p) for p in _sys.path]:
    _sys.path.append(_site)
from nnftsmc_ros.ros.stop import run_entry_point  # noqa: E402
if __name__ == '__main__':  # not when a spawned worker process imports it (__mp_main__)
    _sys.exit(run_entry_point('{module}', '{function}', _held, _hold))
"""

#: The longest shebang line every Linux kernel reads whole (BINPRM_BUF_SIZE before 5.1).
SHEBANG_MAX = 127


def blocking_shebang(shebang, env='/usr/bin/env'):
    """
    Return ``shebang`` (``#!python [args]``) started through ``env --block-signal=INT,TERM``.

    Unchanged when that would not work: no GNU env >= 8.31 with ``-S`` and
    ``--block-signal`` (probed), a quoted interpreter path (spaces), or a line longer
    than :data:`SHEBANG_MAX`; the script's own handler then covers all but the interpreter's
    start.
    """
    command = shebang[2:].strip()
    line = f'#!{env} -S --block-signal=INT,TERM {command}'
    if not shebang.startswith('#!') or '"' in command or "'" in command:
        return shebang
    if len(line) > SHEBANG_MAX or not _env_blocks_signals(env):
        return shebang
    return line


@functools.lru_cache(maxsize=None)
def _env_blocks_signals(env):
    try:
        probe = subprocess.run([env, '-S', '--block-signal=INT,TERM true'],
                               capture_output=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return False
    return probe.returncode == 0


class InstallScripts(install_scripts):
    """Write each console script of EXECUTABLES as :data:`SCRIPT`, with its shebang."""

    def write_script(self, script_name, contents, mode='t', *ignored):
        """Replace setuptools' entry-point script by SCRIPT, then write it."""
        target = EXECUTABLES.get(script_name)
        if target and 'b' not in mode and contents.startswith('#!'):
            module, function = target.split(':')
            contents = blocking_shebang(contents.partition('\n')[0]) + '\n' + SCRIPT.format(
                module=module, function=function)
        super().write_script(script_name, contents, mode, *ignored)


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/config/scenarios', glob('config/scenarios/*.yaml')),
        ('share/' + package_name + '/config/robots', glob('config/robots/*.urdf')),
        ('share/' + package_name + '/config/foxglove', glob('config/foxglove/*.json')),
        ('share/' + package_name + '/checkpoints', glob('checkpoints/*')),
        ('share/' + package_name + '/doc', glob('doc/rl_curves_*.png')),
    ],
    package_data={package_name: ['data/*']},
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='nnftsmc_ros developers',
    maintainer_email='dev@nnftsmc-ros.invalid',
    description='DDPG-NNFTSMC learned sliding mode control of a two-link arm on ROS 2.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    cmdclass={'install_scripts': InstallScripts},
    entry_points={
        'console_scripts': [f'{name} = {target}' for name, target in EXECUTABLES.items()],
    },
)
