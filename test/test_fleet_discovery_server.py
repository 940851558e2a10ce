"""
Trainer host + actor host discovering each other only through a Fast DDS discovery server.

Every host drops all multicast (nftables), so simple (multicast) discovery cannot work: with
the server, transitions and weights flow; without it (the control), nothing is discovered.
"""

import os
import subprocess
import sys
import time

from fleet_lan_utils import lan_run_id
from nnftsmc_ros.harness import discovery_server as ds
from nnftsmc_ros.harness import netns
from nnftsmc_ros.tools.fleet import run_fleet
import pytest

pytestmark = pytest.mark.network


def _reason():
    reason = netns.available() or netns.loss_available()
    if reason:
        return f'no network namespaces / nftables here: {reason}'
    try:
        ds.find_server()
    except ds.DiscoveryServerError as exc:
        return str(exc)
    return None


REASON = _reason()

#: A publisher or a subscriber of a String topic for a few seconds; prints what it got.
PUBSUB = r"""
import sys, time
import rclpy
from std_msgs.msg import String
role, seconds = sys.argv[1], float(sys.argv[2])
rclpy.init()
node = rclpy.create_node('ds_' + role)
got = []
if role == 'pub':
    pub = node.create_publisher(String, 'ds_probe', 10)
    node.create_timer(0.05, lambda: pub.publish(String(data='x')))
else:
    node.create_subscription(String, 'ds_probe', lambda m: got.append(m.data), 10)
end = time.monotonic() + seconds
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
print('received', len(got), flush=True)
node.destroy_node()
rclpy.try_shutdown()
"""


def _probe(lan, env, seconds=8.0):
    """Run the publisher on the trainer host and the subscriber on a0; return messages got."""
    from nnftsmc_ros.harness.launch import ros_environment
    full = ros_environment(env)
    procs = [subprocess.Popen(lan.prefix(host) + [sys.executable, '-c', PUBSUB, role,
                                                  str(seconds)],
                              env=full, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True)
             for host, role in (('trainer', 'pub'), ('a0', 'sub'))]
    try:
        out = procs[1].communicate(timeout=seconds + 30)[0]
        procs[0].communicate(timeout=30)
    finally:
        from nnftsmc_ros.harness.procs import stop_popens
        stop_popens(procs)
    lines = [line for line in out.splitlines() if line.startswith('received ')]
    assert lines, f'the subscriber printed no count: {out[-500:]}'
    return int(lines[-1].split()[1])


@pytest.mark.skipif(REASON is not None, reason=str(REASON))
def test_multicast_blocked_no_discovery_without_the_server_and_with_it(tmp_path):
    """Control: with multicast dropped, the two hosts meet only through the server."""
    from nnftsmc_ros.harness.procs import ProcessGroup
    start = time.monotonic()
    lan = netns.TestLan(['trainer', 'a0'], run_id=lan_run_id(3)).up()
    try:
        for host in lan.hosts:
            lan.block_multicast(host)
        env = {k: lan.env()[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE',
                                         'FASTDDS_BUILTIN_TRANSPORTS')}
        without = _probe(lan, env)
        dropped = lan.multicast_dropped('trainer') + lan.multicast_dropped('a0')
        with ProcessGroup(output=None) as group:
            ds.start_server(group, lan.addresses['trainer'], prefix=lan.prefix('trainer'))
            env.update(ds.client_env(lan.addresses['trainer']))
            with_server = _probe(lan, env)
    finally:
        lan.down()
    assert without == 0, 'discovered without the server although multicast was dropped'
    assert dropped > 0, 'no multicast was dropped: the control proves nothing'
    assert with_server > 20, f'only {with_server} messages through the discovery server'
    assert time.monotonic() - start < 60.0
    print(f'multicast dropped {dropped}; received without server {without}, with '
          f'{with_server}')


@pytest.mark.skipif(REASON is not None, reason=str(REASON))
def test_fleet_over_a_discovery_server_with_multicast_blocked(tmp_path):
    """Transitions reach the trainer host, signed weights reach the actor: 0 lost."""
    start = time.monotonic()
    lan_id = lan_run_id(4)
    report = run_fleet(1, 1, str(tmp_path / 'run'), seed=1, duration=1.0, hosts=True,
                       timeout=45.0, say=lambda text: None, lan_id=lan_id,
                       discovery_server=True, block_multicast=True, startup_timeout=45.0)
    assert time.monotonic() - start < 75.0
    assert report['discovery_server'].endswith(':11811') and report['multicast_blocked']
    actor = report['per_actor']['arm0']
    assert actor['rows'] == 999 and actor['lost'] == 0 and actor['sessions'] == 1
    assert report['lost_batches'] == 0
    versions = report['versions_seen']['arm0']
    assert versions and min(versions) > 0  # the actor ran the trainer's signed weights
    with open(tmp_path / 'run' / 'logs' / 'discovery_server.log', encoding='utf-8') as f:
        assert ds.READY_TEXT in f.read()
    assert f'nb{lan_id % 60000:x}' not in os.popen('ip -br link').read()
