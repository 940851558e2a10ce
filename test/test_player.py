"""Tests of the player node on bags written by rosbags (rosbag2 layout) and by our writer."""

import threading
import time

from mcap.reader import make_reader
from nnftsmc_ros import bags as bag
from nnftsmc_ros.nodes.player import parse_remaps, Player
import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbag_test_utils import RosHarness, run_node_to_exit, wait_for
from rosbags.rosbag2 import StoragePlugin, Writer as RosbagsWriter
from rosbags.typesys import get_typestore, Stores
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

pytestmark = pytest.mark.processes

TS = get_typestore(Stores.ROS2_JAZZY)
JS = 'sensor_msgs/msg/JointState'
FMA = 'std_msgs/msg/Float64MultiArray'
T0 = 1_700_000_000 * 10**9
N = 50
STEP_NS = 10**7  # 10 ms between ticks: 0.49 s of bag


def js_bytes(i):
    """Return CDR bytes of a JointState with position [i, 0] rad."""
    t = TS.types
    msg = t[JS](
        header=t['std_msgs/msg/Header'](
            stamp=t['builtin_interfaces/msg/Time'](sec=1, nanosec=i), frame_id=''),
        name=['joint1', 'joint2'], position=np.array([float(i), 0.0]),
        velocity=np.array([0.0, 0.0]), effort=np.array([0.0, 0.0]))
    return bytes(TS.serialize_cdr(msg, JS))


def cmd_bytes(i):
    """Return CDR bytes of a Float64MultiArray [i] N m."""
    t = TS.types
    msg = t[FMA](layout=t['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0),
                 data=np.array([float(i)]))
    return bytes(TS.serialize_cdr(msg, FMA))


@pytest.fixture(scope='module')
def rosbags_bag(tmp_path_factory):
    """Write a rosbag2 MCAP bag with rosbags: N JointStates and N commands, 10 ms apart."""
    path = tmp_path_factory.mktemp('play') / 'rosbags_bag'
    with RosbagsWriter(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        c_js = writer.add_connection('/joint_states', JS, typestore=TS)
        c_cmd = writer.add_connection('/effort_controller/commands', FMA, typestore=TS)
        for i in range(N):
            writer.write(c_js, T0 + i * STEP_NS, js_bytes(i))
            writer.write(c_cmd, T0 + i * STEP_NS + 10**6, cmd_bytes(i))
    return path


ROS_HARNESS = RosHarness  # the conftest fixture ``ros`` spins in a thread


class Sink:
    """Raw subscriptions that keep (bytes, monotonic time) per topic."""

    def __init__(self, ros, topics):
        """Subscribe to ``topics`` {name: class} in a node of the harness."""
        self.node = ros.add(Node(f'sink_{abs(hash(tuple(topics))) % 10**6}',
                                 context=ros.context))
        self.got = {name: [] for name in topics}
        self.lock = threading.Lock()
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.subs = [self.node.create_subscription(cls, name, self._cb(name), qos, raw=True)
                     for name, cls in topics.items()]

    def _cb(self, name):
        def on_message(data):
            with self.lock:
                self.got[name].append((data, time.monotonic()))
        return on_message

    def count(self, name):
        """Return how many messages arrived on ``name``."""
        with self.lock:
            return len(self.got[name])


def make_player(ros, bag_path, **params):
    """Create a player (not started) in the harness."""
    overrides = [Parameter('bag', value=str(bag_path))]
    overrides += [Parameter(k, value=v) for k, v in params.items()]
    return ros.add(Player(context=ros.context, parameter_overrides=overrides))


def matched(player, n=1):
    """Tell whether every publisher of the player has at least n subscribers."""
    return all(p.get_subscription_count() >= n for p in player.publishers_by_topic.values())


def cut_in_third_chunk(mcap_path):
    """Return the bytes of an .mcap cut in the middle of its third chunk."""
    with open(mcap_path, 'rb') as handle:
        chunks = make_reader(handle).get_summary().chunk_indexes
    assert len(chunks) >= 4
    return mcap_path.read_bytes()[:chunks[2].chunk_start_offset + chunks[2].chunk_length // 2]


def test_parse_remaps():
    """Remap entries parse; malformed ones are reported."""
    remaps, bad = parse_remaps(['/a:=/b', 'c:=d', 'nonsense', ':=/x'])
    assert remaps == {'/a': '/b', '/c': '/d'} and bad == ['nonsense', ':=/x']


def test_plays_rosbags_bag_with_original_timing(ros, rosbags_bag):
    """Every message arrives, byte-identical, in order, spread over the bag's 0.49 s."""
    sink = Sink(ros, {'/joint_states': JointState,
                      '/effort_controller/commands': Float64MultiArray})
    player = make_player(ros, rosbags_bag)
    assert wait_for(lambda: matched(player), 10.0)
    player.start()
    assert player.done.wait(10.0)
    assert wait_for(lambda: sink.count('/joint_states') == N
                    and sink.count('/effort_controller/commands') == N, 5.0)
    assert [d for d, _ in sink.got['/joint_states']] == [js_bytes(i) for i in range(N)]
    assert [d for d, _ in sink.got['/effort_controller/commands']] == \
        [cmd_bytes(i) for i in range(N)]
    times = [t for _, t in sink.got['/joint_states']]
    span = times[-1] - times[0]
    assert 0.40 < span < 0.75, span
    assert player.counts == {'/joint_states': N, '/effort_controller/commands': N}
    assert player.reader.report.ok


def test_rate_filter_remap_clock(ros, rosbags_bag):
    """Rate 2 halves the span; the filter drops a topic; remap renames; /clock runs bag time."""
    sink = Sink(ros, {'/replayed': JointState, '/effort_controller/commands': Float64MultiArray,
                      '/clock': Clock})
    player = make_player(ros, rosbags_bag, rate=2.0, topics=['/joint_states'],
                         remap=['/joint_states:=/replayed'], clock=True,
                         clock_frequency=100.0)
    assert wait_for(lambda: matched(player) and player.clock_publisher.get_subscription_count(),
                    10.0)
    player.start()
    assert player.done.wait(10.0)
    assert wait_for(lambda: sink.count('/replayed') == N, 5.0)
    time.sleep(0.1)
    assert sink.count('/effort_controller/commands') == 0
    times = [t for _, t in sink.got['/replayed']]
    assert 0.18 < times[-1] - times[0] < 0.40, times[-1] - times[0]
    clocks = []
    for data, _ in sink.got['/clock']:
        msg = TS.deserialize_cdr(data, 'rosgraph_msgs/msg/Clock')
        clocks.append(msg.clock.sec * 10**9 + msg.clock.nanosec)
    assert len(clocks) >= 15  # 100 Hz over ~0.25 s
    assert clocks == sorted(clocks)
    assert T0 <= clocks[0] and clocks[-1] <= T0 + N * STEP_NS + 5 * 10**7


def test_start_offset_and_loop(ros, rosbags_bag):
    """start_offset skips the first seconds; loop plays again."""
    sink = Sink(ros, {'/joint_states': JointState})
    player = make_player(ros, rosbags_bag, start_offset=0.25, topics=['/joint_states'],
                         rate=4.0)
    assert wait_for(lambda: matched(player), 10.0)
    player.start()
    assert player.done.wait(10.0)
    assert wait_for(lambda: sink.count('/joint_states') == 25, 5.0)
    assert [d for d, _ in sink.got['/joint_states']] == [js_bytes(i) for i in range(25, N)]
    sink2 = Sink(ros, {'/effort_controller/commands': Float64MultiArray})
    looping = make_player(ros, rosbags_bag, loop=True, rate=5.0,
                          topics=['/effort_controller/commands'])
    assert wait_for(lambda: matched(looping), 10.0)
    looping.start()
    assert wait_for(lambda: sink2.count('/effort_controller/commands') >= 2 * N + 5, 10.0)
    looping.stop()
    assert looping.loops >= 2 and looping.done.is_set()
    data = [d for d, _ in sink2.got['/effort_controller/commands']]
    assert data[:2 * N] == [cmd_bytes(i) for i in range(N)] * 2


def test_plays_truncated_bag_and_reports(ros, tmp_path):
    """A truncated bag (no footer, no metadata.yaml) plays what is readable and says so."""
    path = tmp_path / 'ours'
    with bag.BagWriter(path, chunk_size=800) as writer:
        writer.add_topic('/joint_states', JS)
        for i in range(N):
            writer.write('/joint_states', js_bytes(i), T0 + i * 10**6)
    cut = tmp_path / 'cut'
    cut.mkdir()
    (cut / 'cut_0.mcap').write_bytes(cut_in_third_chunk(path / 'ours_0.mcap'))
    readable = [m.data for m in bag.BagReader(cut).messages()]
    assert 0 < len(readable) < N
    sink = Sink(ros, {'/joint_states': JointState})
    player = make_player(ros, cut)
    assert wait_for(lambda: matched(player), 10.0)
    player.start()
    assert player.done.wait(10.0)
    assert wait_for(lambda: sink.count('/joint_states') == len(readable), 5.0)
    assert [d for d, _ in sink.got['/joint_states']] == readable
    assert not player.reader.report.ok
    assert 'truncated' in player.reader.report.summary()


def test_player_process_on_damaged_bag(tmp_path):
    """As a process: plays the readable part of a damaged .mcap, logs what it could not read."""
    path = tmp_path / 'ours'
    with bag.BagWriter(path, chunk_size=800) as writer:
        writer.add_topic('/player_proc/js', JS)
        for i in range(N):
            writer.write('/player_proc/js', js_bytes(i), T0 + i * 10**6)
    damaged = tmp_path / 'damaged.mcap'
    damaged.write_bytes(cut_in_third_chunk(path / 'ours_0.mcap'))
    code, text = run_node_to_exit('nnftsmc_ros.nodes.player', {'bag': str(damaged)},
                                  tmp_path / 'player.log')
    assert code == 0, text
    readable = len(list(bag.BagReader(damaged).messages()))
    assert f'played {readable} messages' in text
    assert 'the bag is damaged' in text and 'truncated' in text
    code, text = run_node_to_exit('nnftsmc_ros.nodes.player',
                                  {'bag': str(tmp_path / 'missing')}, tmp_path / 'p2.log')
    assert code == 1
    assert 'does not exist' in text and 'Traceback' not in text


def test_replay_is_recorded_identically(ros, rosbags_bag, tmp_path):
    """Player -> recorder: the new bag holds the same bytes with the same spacing."""
    from nnftsmc_ros.nodes.recorder import Recorder
    from rosbags.highlevel import AnyReader
    out = tmp_path / 'again'
    recorder = ros.add(Recorder(context=ros.context, parameter_overrides=[
        Parameter('output', value=str(out)), Parameter('discovery_period', value=0.1),
        Parameter('topics', value=['/again/joint_states'])]))
    player = make_player(ros, rosbags_bag, topics=['/joint_states'],
                         remap=['/joint_states:=/again/joint_states'])
    assert wait_for(lambda: matched(player), 10.0)
    player.start()
    assert player.done.wait(10.0)
    assert wait_for(lambda: recorder.stats()['written'].get('/again/joint_states') == N, 5.0)
    recorder.close()
    with AnyReader([out]) as reader:
        rows = [(t, bytes(raw)) for _, t, raw in reader.messages()]
    assert [raw for _, raw in rows] == [js_bytes(i) for i in range(N)]
    gaps = np.diff([t for t, _ in rows]) / 1e6  # ms; recorded 10 ms apart
    assert abs(np.median(gaps) - 10.0) < 1.0, gaps


def test_live_conflicts_message():
    """No other publisher: no refusal; otherwise the topics, their nodes and the way out."""
    from nnftsmc_ros.nodes.player import live_conflicts, namespaced
    assert live_conflicts({'/joint_states': [], '/clock': []}) == ''
    text = live_conflicts({'/joint_states': ['/arm_sim'], '/clock': ['/arm_sim', '/arm_sim'],
                           '/reference': []})
    assert '/clock (published by /arm_sim), /joint_states (published by /arm_sim)' in text
    assert 'namespace:=/replay' in text and 'force:=true' in text and '/reference' not in text
    assert namespaced('/joint_states', '/replay/') == '/replay/joint_states'
    assert namespaced('joint_states', '') == '/joint_states'


def test_refuses_to_play_into_a_live_graph(ros, rosbags_bag):
    """
    A live publisher of /joint_states (a running arm_sim): the player refuses to start.

    Under a namespace it plays beside it (the live topic gets nothing), and force:=true plays
    over it with a warning (issue 25, item 1).
    """
    live = ros.add(Node('arm_sim', context=ros.context))
    live.create_publisher(JointState, '/joint_states', 10)
    live.create_publisher(Clock, '/clock', 10)
    with pytest.raises(bag.BagError, match=r'refusing to play: a live graph publishes on '
                       r'/clock \(published by /arm_sim\), /joint_states \(published by '
                       r'/arm_sim\)'):
        make_player(ros, rosbags_bag, clock=True, graph_wait=5.0)
    sink = Sink(ros, {'/joint_states': JointState, '/replay/joint_states': JointState,
                      '/replay/effort_controller/commands': Float64MultiArray})
    beside = make_player(ros, rosbags_bag, namespace='/replay', clock=True, graph_wait=0.5)
    assert sorted(beside.targets.values()) == ['/replay/effort_controller/commands',
                                               '/replay/joint_states']
    assert wait_for(lambda: matched(beside), 10.0)
    beside.start()
    assert beside.done.wait(10.0)
    assert wait_for(lambda: sink.count('/replay/joint_states') == N, 5.0)
    assert sink.count('/joint_states') == 0
    forced = make_player(ros, rosbags_bag, topics=['/joint_states'], force=True,
                         graph_wait=5.0)
    assert list(forced.targets.values()) == ['/joint_states']


def test_stops_playing_when_a_live_graph_appears(ros, rosbags_bag):
    """A graph discovered only after the start: the playback stops, exit code 1."""
    sink = Sink(ros, {'/late/joint_states': JointState})
    player = make_player(ros, rosbags_bag, topics=['/joint_states'], loop=True,
                         remap=['/joint_states:=/late/joint_states'], graph_wait=0.0)
    assert wait_for(lambda: matched(player), 10.0)
    player.start()
    assert wait_for(lambda: sink.count('/late/joint_states') >= 5, 10.0)
    assert not player.done.is_set()
    live = ros.add(Node('arm_sim', context=ros.context))
    live.create_publisher(JointState, '/late/joint_states', 10)
    assert player.done.wait(10.0)
    assert player.failure.startswith('BagError: stopped playing: a live graph publishes on '
                                     '/late/joint_states'), player.failure
    assert player.exit_code == 1


def test_headless_bag_plays_at_its_recorded_rate(ros, tmp_path, capsys):
    """
    A headless bag has a real run's times: 0.3 s at 1 kHz plays at that pace (item 8).

    Before, its log times were 1 us apart: 900 messages in a millisecond, which a live
    subscriber (echo) did not see.
    """
    from nnftsmc_ros.tools import headless_bag
    path = tmp_path / 'headless'
    assert headless_bag.main(['--law', 'nnftsmc', '--seconds', '0.3', '--output',
                              str(path)]) == 0
    capsys.readouterr()
    sink = Sink(ros, {'/joint_states': JointState,
                      '/effort_controller/commands': Float64MultiArray,
                      '/reference': JointState})
    # rate 0.2: the bag's 0.3 s take 1.5 s, far from the cost of publishing 900 messages
    # (0.27 s at load ~20 here), so the pace is the bag's, whatever the load
    player = make_player(ros, path, graph_wait=0.0, rate=0.2)
    assert wait_for(lambda: matched(player), 10.0)
    started = time.monotonic()
    player.start()
    assert player.done.wait(20.0)
    playing = time.monotonic() - started  # the player's own pace, not the sink's callbacks
    assert wait_for(lambda: sink.count('/joint_states') == 300, 5.0)
    assert 1.45 < playing < 10.0, playing
