"""Build script of the nnftsmc_ros ament_python package."""

from glob import glob

from setuptools import find_packages, setup
from setuptools.command.install_scripts import install_scripts

package_name = 'nnftsmc_ros'

# Every executable, as `ros2 run nnftsmc_ros <name>` would start it: the nodes, the umbrella
# command `nnftsmc <verb>` and, as its aliases, the per-tool executables.
NODES = ('arm_sim', 'controller', 'trainer', 'recorder', 'player', 'foxglove_bridge',
         'composed')
TOOLS = ('benchmark', 'train', 'bringup', 'echo', 'plot', 'demo', 'bag', 'bag_benchmark',
         'ros_benchmark', 'train_from_bags', 'headless_bag', 'ddpg_eval', 'fault_campaign',
         'rl_eval', 'rl_curves', 'fleet')
EXECUTABLES = {name: f'nnftsmc_ros.nodes.{name}:main' for name in NODES}
EXECUTABLES['nnftsmc'] = 'nnftsmc_ros.tools.cli:main'
EXECUTABLES.update({name: f'nnftsmc_ros.tools.cli:{name}' for name in TOOLS})
EXECUTABLES['weights_key'] = 'nnftsmc_ros.tools.weights_key:main'

# The installed executables: a few lines that find the package's site-packages next to the
# script (no `source install/setup.bash` needed; an explicit PYTHONPATH still wins) and call
# the entry point, instead of setuptools' template, which looks the entry point up with
# importlib.metadata (a raw PackageNotFoundError without the sourced PYTHONPATH, and slow
# imports before a node can defer Ctrl-C).
SCRIPT = """import os as _os, sys as _sys  # nnftsmc_ros: the package next to this script
_site = _os.path.normpath(_os.path.join(_os.path.dirname(_os.path.realpath(__file__)), '..',
                          'python%d.%d' % _sys.version_info[:2], 'site-packages'))
if _os.path.isdir(_site) and _site not in [_os.path.normpath(p) for p in _sys.path]:
    _sys.path.append(_site)
from {module} import {function}
_sys.exit({function}())
"""


class InstallScripts(install_scripts):
    """Write each console script of EXECUTABLES as :data:`SCRIPT`, with its shebang."""

    def write_script(self, script_name, contents, mode='t', *ignored):
        """Replace setuptools' entry-point script by SCRIPT, then write it."""
        target = EXECUTABLES.get(script_name)
        if target and 'b' not in mode and contents.startswith('#!'):
            module, function = target.split(':')
            contents = contents.partition('\n')[0] + '\n' + SCRIPT.format(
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
        ('share/' + package_name + '/config/foxglove', glob('config/foxglove/*.json')),
        ('share/' + package_name + '/checkpoints', glob('checkpoints/*')),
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
