"""Test hosts in network namespaces: DDS crosses the LAN, a cut stops it, a heal resumes it."""

import os
import subprocess
import sys
import time

from fleet_lan_utils import lan_run_id
from nnftsmc_ros.harness import netns
import pytest

pytestmark = pytest.mark.network

REASON = netns.available()

PUBLISHER = """
import sys, time, rclpy
from std_msgs.msg import Int64
rclpy.init(); node = rclpy.create_node('lan_pub')
pub = node.create_publisher(Int64, '/lan_probe', 10)
i, end = 0, time.time() + float(sys.argv[1])
while time.time() < end:
    pub.publish(Int64(data=i)); i += 1
    rclpy.spin_once(node, timeout_sec=0.02)
"""

SUBSCRIBER = """
import sys, time, rclpy
from std_msgs.msg import Int64
rclpy.init(); node = rclpy.create_node('lan_sub')
out = open(sys.argv[2], 'a', buffering=1)
node.create_subscription(Int64, '/lan_probe',
                         lambda m: out.write(f'{time.time():.3f} {m.data}\\n'), 10)
end = time.time() + float(sys.argv[1])
while time.time() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
"""


def received(path):
    """Return the (arrival time, value) pairs written so far."""
    try:
        with open(path) as handle:
            return [tuple(float(x) for x in line.split()) for line in handle if line.strip()]
    except OSError:
        return []


def wait_until(predicate, timeout):
    """Poll ``predicate`` every 0.1 s for ``timeout`` s; return its last value."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.1)
    return predicate()


@pytest.mark.skipif(REASON is not None, reason=f'no test hosts here: {REASON}')
def test_partition_stops_dds_and_heal_resumes(tmp_path):
    """A publisher on host a, a subscriber on host b: messages stop while b is cut off."""
    log = tmp_path / 'received.txt'
    procs = []
    with netns.TestLan(['a', 'b'], run_id=lan_run_id(0)) as lan:
        env = lan.env(domain_id=150 + os.getpid() % 80)
        try:
            procs.append(subprocess.Popen(lan.prefix('b') + [
                sys.executable, '-c', SUBSCRIBER, '90', str(log)], env=env))
            procs.append(subprocess.Popen(lan.prefix('a') + [
                sys.executable, '-c', PUBLISHER, '90'], env=env))
            assert wait_until(lambda: len(received(log)) >= 20, 45.0), 'no traffic over the LAN'
            lan.partition('b')
            cut = time.time()
            time.sleep(3.0)
            lan.heal('b')
            healed = time.time()
            assert wait_until(lambda: any(t > healed + 0.5 for t, _ in received(log)), 30.0)
        finally:
            for proc in procs:
                proc.kill()
                proc.wait(timeout=10)
    times = [t for t, _ in received(log)]
    # nothing arrives from 0.3 s after the cut until the heal (0.3 s: what was in flight)
    assert not [t for t in times if cut + 0.3 < t < healed], 'traffic crossed a cut link'
    assert any(t > healed for t in times)


@pytest.mark.skipif(REASON is not None, reason=f'no test hosts here: {REASON}')
def test_lan_is_removed_also_on_failure():
    """Every namespace, bridge and veth is gone after the context, even after an error."""
    with pytest.raises(RuntimeError):
        with netns.TestLan(['a', 'b'], run_id=lan_run_id(0)) as lan:
            names = list(lan.namespaces.values())
            raise RuntimeError('boom')
    listed = subprocess.run(['ip', 'netns', 'list'], capture_output=True, text=True).stdout
    assert not [n for n in names if n in listed]
    links = subprocess.run(['ip', 'link', 'show'], capture_output=True, text=True).stdout
    assert lan.bridge not in links and lan.outer['a'] not in links


@pytest.mark.skipif(REASON is not None or netns.loss_available() is not None,
                    reason=f'no loss injection here: {REASON or netns.loss_available()}')
def test_loss_rule_is_applied_and_removed():
    """set_loss installs an nftables drop rule in the host (all or LAN only); 0 removes it."""
    with netns.TestLan(['a'], run_id=lan_run_id(0)) as lan:
        lan.set_loss('a', 10)
        rules = subprocess.run(lan.prefix('a') + ['nft', 'list', 'ruleset'],
                               capture_output=True, text=True).stdout
        assert 'numgen random mod 100 < 10 drop' in rules
        assert 'iifname' not in rules  # everything the host receives, lo included
        lan.set_loss('a', 10, lan_only=True)  # replaces the rule: only its LAN cable
        rules = subprocess.run(lan.prefix('a') + ['nft', 'list', 'ruleset'],
                               capture_output=True, text=True).stdout
        assert f'iifname "{lan.inner["a"]}" numgen random mod 100 < 10 drop' in rules
        assert rules.count('drop') == 1
        lan.set_loss('a', 0)
        rules = subprocess.run(lan.prefix('a') + ['nft', 'list', 'ruleset'],
                               capture_output=True, text=True).stdout
        assert 'nnloss' not in rules
