"""Build script of the nnftsmc_ros ament_python package."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'nnftsmc_ros'

# Every executable, as `ros2 run nnftsmc_ros <name>` would start it.
EXECUTABLES = {
    'arm_sim': 'nnftsmc_ros.nodes.arm_sim:main',
    'controller': 'nnftsmc_ros.nodes.controller:main',
    'trainer': 'nnftsmc_ros.nodes.trainer:main',
    'recorder': 'nnftsmc_ros.nodes.recorder:main',
    'player': 'nnftsmc_ros.nodes.player:main',
    'composed': 'nnftsmc_ros.nodes.composed:main',
    'benchmark': 'nnftsmc_ros.tools.benchmark:main',
    'train': 'nnftsmc_ros.tools.train:main',
    'bringup': 'nnftsmc_ros.tools.bringup:main',
    'echo': 'nnftsmc_ros.tools.echo:main',
    'plot': 'nnftsmc_ros.tools.plot:main',
    'demo': 'nnftsmc_ros.tools.demo:main',
    'bag': 'nnftsmc_ros.tools.bag:main',
    'bag_benchmark': 'nnftsmc_ros.tools.bag_benchmark:main',
    'ros_benchmark': 'nnftsmc_ros.tools.ros_benchmark:main',
    'train_from_bags': 'nnftsmc_ros.tools.train_from_bags:main',
    'headless_bag': 'nnftsmc_ros.tools.headless_bag:main',
    'ddpg_eval': 'nnftsmc_ros.tools.ddpg_eval:main',
}

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/config/scenarios', glob('config/scenarios/*.yaml')),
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
    entry_points={
        'console_scripts': [f'{name} = {target}' for name, target in EXECUTABLES.items()],
    },
)
