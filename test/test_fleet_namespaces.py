"""Namespaced actor graphs: two arm_sim + controller pairs side by side, no cross-talk."""

import os

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.harness.procs import ProcessGroup
from nnftsmc_ros.harness.ros_runner import merge_records
from nnftsmc_ros.names import in_namespace, JOINT_STATES_TOPIC
from nnftsmc_ros.tools.fleet import actor_params, start_actor, wait_children, write_scenarios
import numpy as np
import pytest

pytestmark = pytest.mark.processes


def test_in_namespace_names():
    assert in_namespace(JOINT_STATES_TOPIC, '/arm0') == '/arm0/joint_states'
    assert in_namespace('effort_controller/commands', 'arm3/') == (
        '/arm3/effort_controller/commands')
    assert in_namespace(JOINT_STATES_TOPIC, '/') == JOINT_STATES_TOPIC


def test_two_namespaced_pairs_equal_headless(tmp_path):
    """/arm0 and /arm1 run lockstep at once, each on its own scenario = its headless run."""
    scenarios = write_scenarios(str(tmp_path / 'scenarios'), 2, seed=3, duration=0.4)
    assert open(scenarios[0]).read() != open(scenarios[1]).read()
    work = str(tmp_path / 'work')
    os.makedirs(work)
    with ProcessGroup(output=None, log_dir=str(tmp_path / 'logs'), sigint_timeout=5.0) as group:
        children = []
        for k in range(2):
            children += start_actor(group, k, actor_params(k, scenarios[k], work,
                                                           law='nnftsmc', learn=False), work)
        wait_children(children, 90.0, 'two namespaced pairs')
    for k in range(2):
        scenario = load_scenario(scenarios[k])
        with np.load(os.path.join(work, f'arm{k}_arm_sim.npz')) as sim, \
                np.load(os.path.join(work, f'arm{k}_controller.npz')) as ctl:
            ep = merge_records(sim, ctl, scenario.dt)
        ref = run_episode(scenario, build_law(scenario, 'nnftsmc'))
        assert len(ep.t) == len(ref.t) == 400
        for name in ('q', 'dq', 'tau', 'qd', 's'):
            diff = np.max(np.abs(getattr(ep, name) - getattr(ref, name)))
            assert diff <= 1e-9, (k, name, diff)
        assert ep.extra['sim_counters']['commands'] == 400  # no command from the other pair
