"""
A 7-joint (Panda) bag through the bag tools: rosbags reads it, info, echo and plot use it.

The bag is written headless (``headless_bag``'s ``write_episode_bag`` with the arm's joint
names; no DDS).  Not the ROS recorder: see doc/bags.md.
"""

import os
from pathlib import Path

from nnftsmc_ros.arm.scenario import load_scenario
from nnftsmc_ros.bags.dataset import write_episode_bag
from nnftsmc_ros.control.simulate import build_law, run_episode
from nnftsmc_ros.tools import bag as bag_tool, echo, plot
import numpy as np
import pytest
from rosbags.highlevel import AnyReader

pytestmark = pytest.mark.unit

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
NAMES = [f'panda_joint{i}' for i in range(1, 8)]


def test_a_panda_bag_reads_back_with_rosbags_and_the_tools(tmp_path, capsys):
    """Decode every message with rosbags (seven names); run info, echo and plot on it."""
    scenario = load_scenario(os.path.join(REPO, 'config', 'scenarios', 'panda_default.yaml'))
    episode = run_episode(scenario, build_law(scenario, 'tsmc'), steps=200)
    bag = str(tmp_path / 'panda')
    counts = write_episode_bag(bag, episode, joint_names=scenario.robot.joint_names,
                               start_ns=10**18)
    assert counts == {'/joint_states': 200, '/effort_controller/commands': 200,
                      '/reference': 200}
    seen = {}
    with AnyReader([Path(bag)]) as reader:
        for conn, _, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            seen.setdefault(conn.topic, []).append(msg)
    states = seen['/joint_states']
    assert len(states) == 200 and all(list(m.name) == NAMES for m in states)
    np.testing.assert_array_equal(np.array([m.position for m in states]), episode.q)
    np.testing.assert_array_equal(np.array([m.data for m in seen['/effort_controller/commands']]),
                                  episode.tau)
    assert bag_tool.main(['info', bag]) == 0
    assert echo.main(['--bag', bag, '/joint_states', '--count', '1', '--field', 'name']) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in NAMES)
    png = str(tmp_path / 'q7.png')
    assert plot.main(['--bag', bag, '/joint_states/position[6]', '/reference/position[6]',
                      '-o', png]) == 0
    assert os.path.getsize(png) > 1000
