"""
The fleet for URDF arms (issue 22): actors drawn for the arm, one trainer of n agents.

Unit tier: the fleet's scenarios for UR5 (6 joints) and Panda (7), its untrained start
actors, and the trainer logic a fleet runs (several actors' signed batches, sequence gaps,
n-joint guard entries the monitor turns into the held-out error).
"""

import os

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.learning.arm_design import arm_design, scenario_arm
from nnftsmc_ros.learning.compensator import Compensator, load_checkpoint
from nnftsmc_ros.learning.live import pack_transitions, TransitionRecorder
from nnftsmc_ros.learning.online import OnlineConfig, OnlineTrainer
from nnftsmc_ros.tools import fleet
import numpy as np
import pytest

pytestmark = pytest.mark.unit

KEY = b'f' * 32
ARMS = {6: 'ur5', 7: 'panda'}


@pytest.mark.parametrize('n', [6, 7])
def test_fleet_of_urdf_arms_into_one_trainer(n, tmp_path):
    robot = ARMS[n]
    paths = fleet.write_scenarios(str(tmp_path / 'scenarios'), 3, 5, 0.2, robot)
    again = fleet.write_scenarios(str(tmp_path / 'again'), 3, 5, 0.2, robot)
    scenarios = [load_scenario(p) for p in paths]
    assert [open(p).read() for p in paths] == [open(p).read() for p in again]  # seeded
    for sc in scenarios:
        assert sc.robot.name == robot and sc.n == n and sc.duration == pytest.approx(0.2)
    assert len({sc.reference for sc in scenarios}) == 3  # one scenario per actor
    arm = scenario_arm(paths[0])
    start = fleet.write_untrained_checkpoint(str(tmp_path / 'untrained.npz'), 0, arm)
    weights, _ = load_checkpoint(start)
    assert weights.n_joints == n and weights.version == 0
    params = fleet.actor_params(1, paths[1], str(tmp_path), checkpoint=start, key_file='k')
    assert params['/arm1/controller']['checkpoint'] == start
    assert params['/arm1/controller']['actor_id'] == 'arm1'
    # The trainer the fleet starts (scenario_file: actor 0's) fed by the three actors.
    trainer = OnlineTrainer(OnlineConfig(scenario_file=paths[0], min_buffer=100,
                                         batch_size=32, publish_every=20, warm_updates=40,
                                         guard_own_rows=False),
                            start, str(tmp_path / 'trainer.npz'), key=KEY)
    published = []
    trainer.on_publish = published.append
    design = arm_design(n, robot, weights)
    for k, sc in enumerate(scenarios):
        law = build_law(sc, 'ddpg_nnftsmc', {'e2_boundary': 0.05})
        rec = TransitionRecorder(Compensator(weights, law.nominal, sc.dt), design)
        law.set_compensator(rec)
        run_episode(sc, law)
        rows = rec.drain()
        for seq, batch in enumerate(np.array_split(rows, 4)):
            if k == 2 and seq == 1:
                continue  # a batch of arm2 lost on the way
            ok, reason = trainer.add_message(*pack_transitions(batch, f'arm{k}', seq, 's',
                                                               key=KEY))
            assert ok, reason
    status = trainer.status_dict()
    assert sorted(status['actors']) == ['arm0', 'arm1', 'arm2']
    assert status['lost_batches'] == 1 and status['actors']['arm2']['lost'] == 1
    assert status['transitions'] + status['held_out'] == 3 * 199 - 50
    assert trainer.step(40) == 40 and published
    assert published[-1].n_joints == n
    entry = fleet.history_entry(trainer.status_dict(), 1.0)
    assert len(entry['mse']) == n and all(m is not None for m in entry['mse'])
    assert fleet.held_out_error(entry) == pytest.approx(max(entry['mse']))
    saved, meta = load_checkpoint(str(tmp_path / 'trainer.npz'))
    assert saved.n_joints == n and meta['robot'] == robot
    assert os.path.basename(paths[2]) == 'arm2.yaml'
