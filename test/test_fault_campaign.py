"""Fault injection: random SIGINT / SIGKILL of the nodes; nothing else dies, nothing is lost."""

import signal

from nnftsmc_ros.harness import fault_campaign
import pytest

pytestmark = pytest.mark.processes


def test_random_signals_kill_nothing_else_and_lose_nothing(tmp_path):
    """Five seeded faults on a running real-time graph: 0 deaths, 0 non-finite, 0 lost."""
    result = fault_campaign.run_campaign(str(tmp_path / 'faults'), rounds=5, seed=3)
    assert sum(result['faults'].values()) == 5
    assert result['died'] == 0, result['events']
    assert result['nonfinite'] == 0
    assert result['data_lost'] == 0, result['events']
    assert result['states_seen'] > 1000 and result['commands_seen'] > 100
    assert (tmp_path / 'faults' / 'faults.json').exists()


def test_bag_check_flags_a_bag_that_lost_data(tmp_path):
    """The lost-data check fails a bag whose last message is older than the flush window."""
    import time
    from nnftsmc_ros.bags import BagWriter
    path = tmp_path / 'old'
    with BagWriter(path) as writer:
        writer.add_topic('/x', 'std_msgs/msg/String')
        writer.write('/x', b'\x00\x01\x00\x00\x01\x00\x00\x00\x00', int((time.time() - 5) * 1e9))
    recording = ['[INFO] [recorder]: recording /x (std_msgs/msg/String)']
    assert fault_campaign._bag_check(str(path), time.time(), signal.SIGKILL, recording) == 1
    assert fault_campaign._bag_check(str(path), time.time() - 5, signal.SIGKILL, recording) == 0
    missing = str(tmp_path / 'none')
    assert fault_campaign._bag_check(missing, time.time(), signal.SIGINT, recording) == 1
    # stopped before it subscribed to anything: nothing accepted, nothing to lose
    assert fault_campaign._bag_check(missing, time.time(), signal.SIGINT, ['importing']) == 0
