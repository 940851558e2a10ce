"""
Test hosts on one machine: Linux network namespaces joined by veth pairs to a bridge.

Each host is a network namespace with one interface on a private bridge (the LAN of the test
hosts); addresses are ``10.<a>.<b>.<k>/24`` with ``a.b`` derived from a per-run id, so that
parallel runs never share a subnet, and only addresses inside these namespaces are ever
used.  Faults: :meth:`TestLan.partition` / :meth:`TestLan.heal` take a host's cable out and
put it back (``ip link set ... down/up`` on the bridge side), :meth:`TestLan.set_loss` drops
a random share of the packets a host receives with nftables (``numgen random mod 100``).
This kernel has no ``tc netem``, so there is no delay injection.  Needs root (CI runs as
root); :func:`available` says why not otherwise.  See ``doc/fleet.md``.

DDS inside: processes on one machine would still reach each other through Fast DDS's
shared-memory transport, which no cable cut stops, so :meth:`TestLan.env` sets
``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` and ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``: traffic
crosses the LAN as it would between real hosts.
"""

import os
import re
import shutil
import subprocess
from typing import Dict, List, Optional


class NetnsError(RuntimeError):
    """A namespace, link or rule could not be made (the message says which command)."""


def _run(args: List[str], check: bool = True) -> subprocess.CompletedProcess:
    done = subprocess.run(args, capture_output=True, text=True, timeout=30)
    if check and done.returncode != 0:
        raise NetnsError(f'{" ".join(args)}: {done.stderr.strip() or done.returncode}')
    return done


def available() -> Optional[str]:
    """Return None when test hosts can be made here, else the reason they cannot."""
    if os.geteuid() != 0:
        return 'network namespaces need root'
    if shutil.which('ip') is None:
        return 'the ip command (iproute2) is missing'
    probe = f'nnprobe{os.getpid() % 100000}'
    made = _run(['ip', 'netns', 'add', probe], check=False)
    if made.returncode != 0:
        return f'ip netns add failed: {made.stderr.strip()}'
    _run(['ip', 'netns', 'del', probe], check=False)
    return None


def loss_available() -> Optional[str]:
    """Return None when packet loss can be injected (nftables), else why not."""
    if shutil.which('nft') is None:
        return 'nft (Debian package nftables) is not installed'
    return None


class TestLan:
    """
    A bridge and ``hosts`` network namespaces on it; a context manager that removes all.

    ``hosts``: host names (short, letters and digits); ``run_id``: a small integer making
    every name and the subnet unique (default: the process id).
    """

    __test__ = False  # not a pytest test class

    def __init__(self, hosts: List[str], run_id: Optional[int] = None):
        """Remember the plan; :meth:`up` makes it."""
        self.run_id = int(os.getpid() if run_id is None else run_id) % 60000
        self.hosts = list(hosts)
        tag = f'{self.run_id:x}'
        self.bridge = f'nb{tag}'
        self.namespaces = {h: f'nn{tag}{h}' for h in self.hosts}
        # veth names are at most 15 characters: v<tag><index> / p<tag><index>
        self.outer = {h: f'v{tag}x{i}' for i, h in enumerate(self.hosts)}
        self.inner = {h: f'p{tag}x{i}' for i, h in enumerate(self.hosts)}
        subnet = 100 + self.run_id % 150, self.run_id // 150 % 250
        self.addresses = {h: f'10.{subnet[0]}.{subnet[1]}.{i + 1}'
                          for i, h in enumerate(self.hosts)}
        self._made: List[List[str]] = []

    def up(self) -> 'TestLan':
        """Make the bridge, the namespaces and the cables; raise NetnsError on failure."""
        try:
            _run(['ip', 'link', 'add', self.bridge, 'type', 'bridge'])
            self._made.append(['ip', 'link', 'del', self.bridge])
            _run(['ip', 'link', 'set', self.bridge, 'up'])
            for host in self.hosts:
                ns, outer, inner = self.namespaces[host], self.outer[host], self.inner[host]
                _run(['ip', 'netns', 'add', ns])
                self._made.append(['ip', 'netns', 'del', ns])
                _run(['ip', 'link', 'add', outer, 'type', 'veth', 'peer', 'name', inner])
                self._made.append(['ip', 'link', 'del', outer])
                _run(['ip', 'link', 'set', inner, 'netns', ns])
                _run(['ip', 'link', 'set', outer, 'master', self.bridge])
                _run(['ip', 'link', 'set', outer, 'up'])
                _run(['ip', '-n', ns, 'addr', 'add', f'{self.addresses[host]}/24', 'dev', inner])
                _run(['ip', '-n', ns, 'link', 'set', inner, 'up'])
                _run(['ip', '-n', ns, 'link', 'set', 'lo', 'up'])
                # multicast (DDS discovery) leaves through the LAN interface
                _run(['ip', '-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', inner], check=False)
        except (NetnsError, subprocess.TimeoutExpired):
            self.down()
            raise
        return self

    def down(self) -> None:
        """Remove everything made, in reverse order; never raises."""
        while self._made:
            args = self._made.pop()
            try:
                _run(args, check=False)
            except (OSError, subprocess.TimeoutExpired):
                pass

    def __enter__(self):
        """Make the LAN."""
        return self.up()

    def __exit__(self, *exc):
        """Remove the LAN."""
        self.down()
        return False

    def prefix(self, host: str) -> List[str]:
        """Return the argv prefix that runs a command on ``host``."""
        return ['ip', 'netns', 'exec', self.namespaces[host]]

    @staticmethod
    def env(base: Optional[Dict[str, str]] = None, domain_id: Optional[int] = None,
            discovery_server: Optional[str] = None) -> Dict[str, str]:
        """
        Return the environment of a ROS process on a test host.

        Discovery over the LAN (``SUBNET``), UDP only (no shared memory across hosts);
        ``discovery_server`` (``ip:port``): use a Fast DDS discovery server instead of
        multicast (``ROS_DISCOVERY_SERVER``).
        """
        env = dict(os.environ if base is None else base)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SUBNET'
        env['FASTDDS_BUILTIN_TRANSPORTS'] = 'UDPv4'
        env.pop('ROS_STATIC_PEERS', None)
        if domain_id is not None:
            env['ROS_DOMAIN_ID'] = str(domain_id)
        if discovery_server:
            env['ROS_DISCOVERY_SERVER'] = discovery_server
        else:
            env.pop('ROS_DISCOVERY_SERVER', None)
        return env

    def partition(self, host: str) -> None:
        """Cut ``host`` off the LAN (100 % loss both ways)."""
        _run(['ip', 'link', 'set', self.outer[host], 'down'])

    def heal(self, host: str) -> None:
        """Put ``host`` back on the LAN."""
        _run(['ip', 'link', 'set', self.outer[host], 'up'])

    def set_loss(self, host: str, percent: int, lan_only: bool = False) -> None:
        """
        Drop about ``percent`` % of the packets ``host`` receives (0: none); nftables.

        ``lan_only``: only those that come in over its LAN cable (not over ``lo``, i.e. not
        the host's own traffic, e.g. between two processes of one actor graph).
        """
        ns = self.namespaces[host]
        _run(['ip', 'netns', 'exec', ns, 'nft', 'delete', 'table', 'inet', 'nnloss'],
             check=False)
        percent = int(percent)
        if percent <= 0:
            return
        if not 0 < percent <= 100:
            raise NetnsError(f'loss {percent} % must be in 0..100')
        _run(['ip', 'netns', 'exec', ns, 'nft', 'add', 'table', 'inet', 'nnloss'])
        _run(['ip', 'netns', 'exec', ns, 'nft', 'add', 'chain', 'inet', 'nnloss', 'in',
              '{ type filter hook input priority 0; }'])
        rule = ['iifname', self.inner[host]] if lan_only else []
        rule += ['numgen', 'random', 'mod', '100', '<', str(percent), 'drop']
        _run(['ip', 'netns', 'exec', ns, 'nft', 'add', 'rule', 'inet', 'nnloss', 'in'] + rule)

    def block_multicast(self, host: str) -> None:
        """
        Drop every IPv4 multicast packet ``host`` sends or receives (nftables, counted).

        With it, Fast DDS's simple (multicast) discovery cannot work on ``host``; only a
        discovery server (unicast) can introduce its participants.  See
        :meth:`multicast_dropped`.
        """
        ns = self.namespaces[host]
        nft = ['ip', 'netns', 'exec', ns, 'nft']
        _run(nft + ['delete', 'table', 'ip', 'nnmcast'], check=False)
        _run(nft + ['add', 'table', 'ip', 'nnmcast'])
        for chain, hook in (('in', 'input'), ('out', 'output')):
            _run(nft + ['add', 'chain', 'ip', 'nnmcast', chain,
                        f'{{ type filter hook {hook} priority 0; }}'])
            _run(nft + ['add', 'rule', 'ip', 'nnmcast', chain, 'ip', 'daddr', '224.0.0.0/4',
                        'counter', 'drop'])

    def multicast_dropped(self, host: str) -> int:
        """Return how many multicast packets :meth:`block_multicast` dropped on ``host``."""
        done = _run(['ip', 'netns', 'exec', self.namespaces[host], 'nft', 'list', 'table',
                     'ip', 'nnmcast'], check=False)
        return sum(int(n) for n in re.findall(r'counter packets (\d+)', done.stdout))
