"""A checkpoint for a run is bound to the scenario's own nominal model (issue 22, Panda)."""

import numpy as np
import pytest
from scenario_files import short_scenario
import yaml

pytestmark = pytest.mark.unit


def seven_actor_checkpoint(path, seed=3):
    """Save small random actors (hidden 8, 8) for Panda's 7 joints; return the path."""
    from nnftsmc_ros.learning.compensator import (ActorWeights, CompensatorDesign,
                                                  save_checkpoint)
    design = CompensatorDesign(a_max=(5.0,) * 7, kv=(10.0,) * 7)
    weights = ActorWeights.random(design, hidden=(8, 8), seed=seed, n_joints=7)
    save_checkpoint(str(path), weights, {'what': 'test: random 7-actor compensator'})
    return str(path)


def test_the_checkpoint_gets_the_scenarios_nominal_model(tmp_path):
    """Panda: pinocchio's nominal model (links scaled by 1 + model_error); paper: eq. 28-29."""
    from nnftsmc_ros.arm.dynamics import NominalModel
    from nnftsmc_ros.arm.robot_model import RobotModel
    from nnftsmc_ros.arm.robot_plant import plant_and_model
    from nnftsmc_ros.arm.scenario import load_scenario
    from nnftsmc_ros.control.step import load_checkpoint_compensator
    from nnftsmc_ros.learning.compensator import default_checkpoint_path
    panda = load_scenario(short_scenario(tmp_path, 'panda_default', 0.1))
    comp = load_checkpoint_compensator(panda, seven_actor_checkpoint(tmp_path / 'p.npz'))
    assert isinstance(comp.nominal, RobotModel) and comp.nominal.n == 7
    q, dq = np.full(7, 0.3), np.full(7, -0.2)
    nominal = plant_and_model(panda)[1]
    assert np.array_equal(comp.nominal.mass_matrix(q), nominal.mass_matrix(q))
    assert np.array_equal(comp.nominal.bias(q, dq), nominal.bias(q, dq))
    assert comp.dt == panda.dt
    paper = load_scenario(None)
    shipped = default_checkpoint_path()
    if shipped is None:
        pytest.skip('no shipped checkpoint')
    comp = load_checkpoint_compensator(paper, shipped)
    assert isinstance(comp.nominal, NominalModel)
    assert comp.nominal.rho == NominalModel.from_params(paper.params, paper.model_error).rho


def test_shipped_checkpoint_per_arm(tmp_path):
    """The paper's arm: the shipped file; a URDF given by its path: none."""
    from nnftsmc_ros.arm.scenario import load_scenario
    from nnftsmc_ros.learning.compensator import default_checkpoint_path
    from nnftsmc_ros.tools.benchmark import shipped_checkpoint
    assert shipped_checkpoint(load_scenario(None)) == default_checkpoint_path()
    assert default_checkpoint_path('paper_arm') == default_checkpoint_path()
    panda = load_scenario(short_scenario(tmp_path, 'panda_default', 0.1))
    assert shipped_checkpoint(panda) == default_checkpoint_path('panda')
    if shipped_checkpoint(panda) is not None:
        assert shipped_checkpoint(panda).endswith('ddpg_compensator_panda.npz')
    from nnftsmc_ros.arm.urdf_model import UrdfModel
    data = yaml.safe_load(open(short_scenario(tmp_path, 'ur5_default', 0.1)))
    data['robot'] = {'urdf': UrdfModel.load('ur5').urdf_path}
    path = tmp_path / 'by_path.yaml'
    path.write_text(yaml.safe_dump(data), encoding='utf-8')
    assert shipped_checkpoint(load_scenario(str(path))) is None


@pytest.mark.processes
def test_lockstep_equals_headless_on_panda_with_a_checkpoint(tmp_path):
    """ddpg_nnftsmc with a 7-actor checkpoint, 0.5 s: the ROS series equal the headless ones."""
    from nnftsmc_ros.arm.scenario import load_scenario
    from nnftsmc_ros.control.simulate import build_law, run_episode
    from nnftsmc_ros.learning.compensator import load_compensator
    from nnftsmc_ros.harness.ros_runner import run_ros_episode
    path = short_scenario(tmp_path, 'panda_default', 0.5)
    ckpt = seven_actor_checkpoint(tmp_path / 'panda7.npz')
    ros_ep = run_ros_episode(path, 'ddpg_nnftsmc', extra_controller_params={'checkpoint': ckpt},
                             timeout=120.0, workdir=str(tmp_path / 'run'))
    scenario = load_scenario(path)
    ref = run_episode(scenario, build_law(scenario, 'ddpg_nnftsmc',
                                          compensator=load_compensator(ckpt)))
    none = run_episode(scenario, build_law(scenario, 'ddpg_nnftsmc'))
    assert ros_ep.q.shape == ref.q.shape == (500, 7)
    for field in ('t', 'q', 'dq', 'tau', 'qd', 'dqd', 's'):
        assert np.array_equal(getattr(ros_ep, field), getattr(ref, field)), field
    assert not np.array_equal(ref.tau, none.tau)  # the compensator acted (a != 0)
    # Every tick answered once: a state republished while the controller was still
    # discovering (0.1 s, a loaded machine) is answered twice, the copy dropped.
    sim = ros_ep.extra['sim_counters']
    assert sim['commands'] - sim['duplicates_dropped'] == 500, sim


def test_run_gains_are_checked_for_the_arm(tmp_path):
    """ros_runner's gains: per-joint lists of the arm's n, numbers cast, bad lengths refused."""
    from nnftsmc_ros.arm.scenario import load_scenario
    from nnftsmc_ros.harness.ros_runner import typed_gains
    panda = load_scenario(short_scenario(tmp_path, 'panda_default', 0.1))
    assert typed_gains('tde_nnftsmc', {'kv': [10] * 7, 'kd': 12}, panda) == {
        'kv': [10.0] * 7, 'kd': 12.0}
    assert typed_gains('tde_nnftsmc', {'a_max': 40}, panda) == {'a_max': 40.0}
    assert typed_gains('rbf_smc', {'nodes': 9.0}, panda) == {'nodes': 9}
    with pytest.raises(ValueError, match='a list of 7 numbers'):
        typed_gains('nnftsmc', {'kd': [100.0, 80.0]}, panda)
    assert typed_gains('tde_nnftsmc', {'kv': [400, 200]}) == {'kv': [400.0, 200.0]}
