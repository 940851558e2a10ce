"""
Multi-process tests on URDF arms (issue 22): arm_sim and controller over DDS, n joints.

Lockstep over ROS must reproduce the headless run of the same scenario (Panda, 7 joints; UR5,
6 joints), as test_ros_processes.py checks it for the paper arm.
"""

import os

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.harness.ros_runner import run_ros_episode
import numpy as np
import pytest
from scenario_files import short_scenario

pytestmark = pytest.mark.processes

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), '..'))


@pytest.mark.parametrize('name,joints', [('panda_default', 7), ('ur5_default', 6)])
def test_lockstep_equals_headless_on_urdf_arm(tmp_path, name, joints):
    """Run nnftsmc over 1 s: the ROS series equals the headless one exactly, n joints each."""
    path = short_scenario(tmp_path, name, 1.0)
    ros_ep = run_ros_episode(path, 'nnftsmc', timeout=120.0, workdir=str(tmp_path / 'run'))
    scenario = load_scenario(path)
    ref = run_episode(scenario, build_law(scenario, 'nnftsmc'))
    assert len(ros_ep.t) == len(ref.t) == 1000
    assert ros_ep.q.shape == ref.q.shape == (1000, joints)
    for field in ('t', 'q', 'dq', 'tau', 'qd', 'dqd', 's'):
        assert np.array_equal(getattr(ros_ep, field), getattr(ref, field)), field
    limit = np.asarray(scenario.torque_limit)
    assert np.array_equal(np.clip(ros_ep.extra['controller_tau'], -limit, limit), ref.tau)
    # Every tick answered once: a state republished while the controller was still
    # discovering (0.1 s, a loaded machine) is answered twice, the copy dropped.
    sim = ros_ep.extra['sim_counters']
    assert sim['commands'] - sim['duplicates_dropped'] == 1000, sim
    assert ros_ep.extra['sim_counters']['rejected_length'] == 0
