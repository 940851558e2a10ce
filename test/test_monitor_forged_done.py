"""
Issue 24 case 10 for the bringup monitor: a forged latched ``/arm_sim/done`` ends no episode.

A peer on the domain latches ``done = true`` before bringup starts; the monitor (like the
controller) takes a ``done`` only at the scenario's end tick of arm_sim's own stamps.  The
controller publishes no ``~/state`` here, so no row flow holds the report back: on main the
monitor reported episode 1 0.5 s after the forged message and reset the graph in the middle
of arm_sim's first run (arm_sim then completed one run of the two).
"""

import pytest
from rclpy.node import Node

pytestmark = pytest.mark.processes


def test_a_forged_done_ends_no_episode_of_the_monitor(ros, tmp_path):
    from nnftsmc_ros.names import DONE_TOPIC
    from nnftsmc_ros.ros.qos import latched_qos
    from ros_graph_test_utils import run_bringup, write_scenario
    from std_msgs.msg import Bool
    path = write_scenario(tmp_path / 'short.yaml', duration=2.0)  # 2,000 ticks
    forger = ros.add(Node('forger', context=ros.context))
    done_pub = forger.create_publisher(Bool, DONE_TOPIC, latched_qos())
    forged = Bool()
    forged.data = True
    done_pub.publish(forged)  # latched: every late subscriber gets it
    code, out = run_bringup(tmp_path, '--law', 'nnftsmc', '--scenario', path, '--loop',
                            '--episodes', '2', '--param', 'controller:publish_state:=false')
    assert code == 0, out
    lines = [x for x in out.splitlines() if x.startswith('[bringup] episode ')
             and ' done: ' in x]
    assert len(lines) == 2, out
    # Both runs went to their end: no reset cut one short.
    runs = [x for x in out.splitlines() if x.startswith('[arm_sim]') and 'run done: 2000 ticks'
            in x]
    assert len(runs) == 2, out
    assert 'did not answer' not in out, out
    # The forged message reached the monitor in episode 1 and waited for its end tick (under
    # load the latched message may come after the first states: the tick it came at varies).
    assert 'done message(s) came before the end tick (at tick ' in lines[0], out
    assert '2 episodes done (--episodes): stopping' in out
