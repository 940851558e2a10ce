"""
The Foxglove bridge: channel bookkeeping, the shipped layout, and a live WebSocket client.

The live tests start the bridge (in-process with a private rclpy context, or as a process),
publish on the graph, connect a WebSocket client (``websockets``) to the bridge on loopback,
read ``serverInfo`` and ``advertise``, subscribe, and decode the binary message frames (opcode
1, subscription id u32, timestamp u64, CDR payload) with mcap-ros2-support's decoder built from
the schema the bridge advertised.
"""

import asyncio
import json
from pathlib import Path
import re
import signal
import socket
import struct
import time

from nnftsmc_ros.bags import SchemaError
from nnftsmc_ros.names import (COMMANDS_TOPIC, CONTROLLER_STATE_TOPIC, DONE_TOPIC, JOINT_NAMES,
                               JOINT_STATES_TOPIC, REFERENCE_TOPIC)
from nnftsmc_ros.ros.foxglove_channels import (build_layout, ChannelBook, check_endpoint,
                                               MESSAGE_ENCODING, PARAMETERS, parse_settings,
                                               SCHEMA_ENCODING)
import pytest

pytestmark = pytest.mark.processes

REPO = Path(__file__).resolve().parents[1]
LAYOUT = REPO / 'config' / 'foxglove' / 'nnftsmc_layout.json'
#: The subprotocols a client offers; the SDK (0.30.3) accepts only the second (see
#: test_legacy_subprotocol_alone_is_refused and doc/foxglove.md).
SUBPROTOCOLS = ['foxglove.websocket.v1', 'foxglove.sdk.v1']
BINARY_MESSAGE_DATA = 1  # opcode of a server message frame


def ROS_HARNESS():  # noqa: N802 - the name the ``ros`` fixture looks for
    """Return a private rclpy context spinning in a background thread (rclpy loaded here)."""
    from rosbag_test_utils import RosHarness
    return RosHarness()


# --------------------------------------------------------------------------------------------
# Pure parts
# --------------------------------------------------------------------------------------------

def test_channel_book_selects_resolves_and_counts_refusals():
    def resolve(type_name):
        if type_name == 'my_pkg/msg/Unknown':
            raise SchemaError('no Unknown.msg')
        return f'# {type_name}\nfloat64 x\n'

    book = ChannelBook(resolve=resolve)
    plan = book.plan('/joint_states', ['sensor_msgs/msg/JointState'])
    assert plan.type_name == 'sensor_msgs/msg/JointState' and 'float64 x' in plan.schema
    assert book.plan('/_hidden/x', ['std_msgs/msg/Bool']) is None
    assert book.plan('/odd', ['my_pkg/msg/Unknown']) is None
    assert book.plan('/odd', ['my_pkg/msg/Unknown']) is None  # refused once, counted once
    assert book.skipped == 1 and 'no Unknown.msg' in book.failed['/odd'][1]
    assert book.plan('/bad_type', ['not a type']) is None
    assert book.skipped == 2
    book.add(plan, 7)
    assert book.plan('/joint_states', ['sensor_msgs/msg/JointState']) is None  # known
    # the ROS subscription is needed from the first client on, until the last one leaves
    assert book.client_subscribed(7) == '/joint_states'
    assert book.client_subscribed(7) is None
    assert book.client_subscribed(99) is None  # not a channel of ours
    assert book.client_unsubscribed(7) is None
    assert book.client_unsubscribed(7) == '/joint_states'
    assert book.client_unsubscribed(7) is None  # never below zero
    book.count('/joint_states')
    stats = book.stats()
    assert stats['total'] == 1 and stats['skipped'] == 2 and set(stats['failed_topics']) == {
        '/odd', '/bad_type'}
    only = ChannelBook(topics=['joint_states'], resolve=resolve)
    assert only.plan('/reference', ['sensor_msgs/msg/JointState']) is None
    assert only.missing() == ['/joint_states']


def test_check_endpoint_rejects_bad_values():
    assert check_endpoint('127.0.0.1', 8765) == ('127.0.0.1', 8765)
    assert check_endpoint('localhost', 0) == ('localhost', 0)
    for host, port in (('127.0.0.1', 70000), ('127.0.0.1', -1), ('127.0.0.1', '8765'),
                       ('', 8765), ('bad host!', 8765), ('127.0.0.1', True)):
        with pytest.raises(ValueError):
            check_endpoint(host, port)


def test_parse_settings_defaults_and_bad_values():
    defaults = parse_settings({name: default for name, (default, _) in PARAMETERS.items()})
    assert defaults.topics == () and (defaults.host, defaults.port) == ('127.0.0.1', 8765)
    assert defaults.qos_depth == 10 and defaults.discovery_period == 0.5
    one = parse_settings({'topics': 'joint_states', 'discovery_period': 1})
    assert one.topics == ('/joint_states',) and one.discovery_period == 1.0
    for bad in ({'qos_depth': 0}, {'qos_depth': 2.5}, {'discovery_period': 0.0},
                {'report_period': float('nan')}, {'report_period': -1.0},
                {'include_hidden': 'yes'}, {'topics': [1, 2]}, {'executor': 'events'},
                {'port': 'abc'}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            parse_settings(bad)


def _path_value(path, samples):
    """Evaluate a Foxglove message path ``/topic.field[i]`` on a sample message."""
    match = re.fullmatch(r'(/[\w/]+)\.(\w+)\[(\d+)\]', path)
    assert match, f'{path} is not of the form /topic.field[i]'
    topic, field, index = match.group(1), match.group(2), int(match.group(3))
    assert topic in samples, f'{path}: {topic} is not a topic of the graph'
    return getattr(samples[topic], field)[index]


def test_shipped_layout_is_the_built_one_and_its_paths_exist():
    from foxglove import layouts
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from nnftsmc_ros.nodes.controller import STATE_LAYOUT

    layout = json.loads(LAYOUT.read_text(encoding='utf-8'))
    assert layout == build_layout()

    def leaves(node):
        if isinstance(node, str):
            return [node]
        assert set(node) == {'first', 'second', 'direction', 'splitPercentage'}
        assert node['direction'] in ('row', 'column') and 0 < node['splitPercentage'] < 100
        return leaves(node['first']) + leaves(node['second'])

    panels = layout['configById']
    assert sorted(leaves(layout['layout'])) == sorted(panels)
    # Plot configs use only keys of the SDK's layout model of the Plot panel (plus title).
    plot_keys = set(layouts.PlotConfig()._to_dict()) | {'title'}
    series_keys = set(layouts.PlotSeries()._to_dict())
    state = Float64MultiArray(data=[float(i) for i in range(len(STATE_LAYOUT))])
    samples = {JOINT_STATES_TOPIC: JointState(position=[0.1, 0.2]),
               REFERENCE_TOPIC: JointState(position=[0.3, 0.4]),
               COMMANDS_TOPIC: Float64MultiArray(data=[5.0, 6.0]),
               CONTROLLER_STATE_TOPIC: state}
    plotted = {}
    for panel_id, config in panels.items():
        if panel_id.startswith('3D!'):
            continue  # test/test_foxglove_3d.py
        assert panel_id.startswith('Plot!')
        assert set(config) <= plot_keys, set(config) - plot_keys
        assert config['xAxisVal'] == 'timestamp'
        for series in config['paths']:
            assert set(series) <= series_keys, set(series) - series_keys
            assert series['timestampMethod'] == 'receiveTime'  # one time base for all
            plotted[series['value']] = _path_value(series['value'], samples)
    for j in range(len(JOINT_NAMES)):
        assert plotted[f'{JOINT_STATES_TOPIC}.position[{j}]'] == [0.1, 0.2][j]
        assert plotted[f'{REFERENCE_TOPIC}.position[{j}]'] == [0.3, 0.4][j]
        assert plotted[f'{COMMANDS_TOPIC}.data[{j}]'] == [5.0, 6.0][j]
    by_name = {STATE_LAYOUT[int(v)]: p for p, v in plotted.items()
               if p.startswith(CONTROLLER_STATE_TOPIC)}
    assert set(by_name) == {'e1_1', 'e1_2', 'a1', 'a2', 'compensator_version'}


# --------------------------------------------------------------------------------------------
# A WebSocket client of the Foxglove protocol
# --------------------------------------------------------------------------------------------

def decoder_for(channel):
    """Return a CDR decoder built from an advertised channel (mcap-ros2-support)."""
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory
    schema = Schema(id=int(channel['id']), name=channel['schemaName'],
                    encoding=channel['schemaEncoding'],
                    data=channel['schema'].encode('utf-8'))
    decoder = DecoderFactory().decoder_for(channel['encoding'], schema)
    assert decoder is not None, channel
    return decoder


async def watch(url, topic, count, timeout=20.0):
    """
    Connect, wait for ``topic``'s channel, subscribe, return what came.

    Returns (subprotocol, serverInfo, channel, [(subscription id, timestamp, payload)]).
    """
    import websockets
    deadline = time.monotonic() + timeout
    async with websockets.connect(url, subprotocols=SUBPROTOCOLS, open_timeout=timeout) as ws:
        info = json.loads(await asyncio.wait_for(ws.recv(), timeout))
        assert info['op'] == 'serverInfo', info
        channel = None
        while channel is None:
            frame = await asyncio.wait_for(ws.recv(), max(0.1, deadline - time.monotonic()))
            if isinstance(frame, str) and json.loads(frame)['op'] == 'advertise':
                found = [c for c in json.loads(frame)['channels'] if c['topic'] == topic]
                channel = found[0] if found else None
        subscribe = json.dumps({'op': 'subscribe',
                                'subscriptions': [{'id': 42, 'channelId': channel['id']}]})
        await ws.send(subscribe)
        messages, retries = [], 0
        while len(messages) < count:
            frame = await asyncio.wait_for(ws.recv(), max(0.1, deadline - time.monotonic()))
            if isinstance(frame, bytes):
                opcode, sub_id, stamp = struct.unpack_from('<BIQ', frame, 0)
                assert opcode == BINARY_MESSAGE_DATA
                messages.append((sub_id, stamp, frame[13:]))
            elif json.loads(frame).get('op') == 'status':
                # The SDK (0.30.3) may refuse a subscription sent within ~1 ms of the
                # advertise of a new channel ("Unknown channel ID"): subscribe again.
                assert 'Unknown channel' in json.loads(frame)['message'], frame
                retries += 1
                assert retries <= 5, frame
                await asyncio.sleep(0.05)
                await ws.send(subscribe)
        return ws.subprotocol, info, channel, messages


async def connect_and_drop(url):
    """Connect, subscribe to every advertised channel, then drop the TCP connection."""
    import websockets
    ws = await websockets.connect(url, subprotocols=SUBPROTOCOLS)
    await ws.recv()
    frame = json.loads(await asyncio.wait_for(ws.recv(), 10.0))
    subs = [{'id': i, 'channelId': c['id']} for i, c in enumerate(frame['channels'])]
    await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))
    await asyncio.sleep(0.2)
    ws.transport.abort()  # no close frame: as a crashed app would go


def check_joint_states(channel, messages, published):
    """Assert the advertised channel and the decoded JointState messages."""
    assert channel['schemaName'] == 'sensor_msgs/msg/JointState'
    assert channel['schemaEncoding'] == SCHEMA_ENCODING == 'ros2msg'
    assert channel['encoding'] == MESSAGE_ENCODING == 'cdr'
    assert 'MSG: std_msgs/Header' in channel['schema']
    decode = decoder_for(channel)
    now = time.time_ns()
    for sub_id, stamp, payload in messages:
        assert sub_id == 42
        assert abs(now - stamp) < 60e9  # the reception time, ns since the epoch
        msg = decode(payload)
        assert list(msg.name) == list(JOINT_NAMES)
        assert tuple(msg.position) in published, msg.position
        assert list(msg.velocity) == [0.0, 0.0]


def joint_state(k):
    """Return the JointState of test sample k (positions 0.001 k and -0.5 k)."""
    from sensor_msgs.msg import JointState
    msg = JointState(name=list(JOINT_NAMES), position=[0.001 * k, -0.5 * k],
                     velocity=[0.0, 0.0], effort=[0.0, 0.0])
    msg.header.stamp.sec = k
    return msg


# --------------------------------------------------------------------------------------------
# In process: the node with a private context
# --------------------------------------------------------------------------------------------

def test_bridge_serves_decodable_joint_states_and_survives_bad_input(ros):
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Bool, String
    from nnftsmc_ros.nodes.foxglove_bridge import FoxgloveBridge
    from nnftsmc_ros.ros.qos import latched_qos
    from rclpy.parameter import Parameter

    bridge = FoxgloveBridge(context=ros.context, parameter_overrides=[
        Parameter('port', value=0), Parameter('discovery_period', value=0.1)])
    try:
        # a type without a schema: skipped and counted, everything else is served
        real_resolve = bridge.book.resolve

        def resolve(type_name):
            if type_name == 'std_msgs/msg/String':
                raise SchemaError('std_msgs/msg/String: no .msg here (test)')
            return real_resolve(type_name)

        bridge.book.resolve = resolve
        talker = Node('talker', context=ros.context)
        ros.add(bridge)
        ros.add(talker)
        pub = talker.create_publisher(JointState, JOINT_STATES_TOPIC, 10)
        talker.create_publisher(String, '/unresolvable', 10)
        talker.create_publisher(Bool, DONE_TOPIC, latched_qos()).publish(Bool(data=True))
        published = {}

        def publish():
            k = len(published)
            msg = joint_state(k)
            published[tuple(msg.position)] = k
            pub.publish(msg)

        talker.create_timer(0.02, publish)
        url = f'ws://127.0.0.1:{bridge.server.port}'
        assert url == bridge.url
        # a client that vanishes mid-stream does not take the bridge down
        asyncio.run(asyncio.wait_for(connect_and_drop(url), 20.0))
        subprotocol, info, channel, messages = asyncio.run(
            watch(url, JOINT_STATES_TOPIC, count=5))
        assert subprotocol == 'foxglove.sdk.v1'
        assert info['name'] == '/foxglove_bridge'
        check_joint_states(channel, messages, published)
        stats = bridge.stats()
        assert stats['forwarded'][JOINT_STATES_TOPIC] >= 5
        assert stats['skipped'] == 1 and '/unresolvable' in stats['failed_topics']
        assert '/unresolvable' not in stats['channels']
        assert stats['log_errors'] == 0
        # after the client left, nobody watches: the ROS subscription goes
        deadline = time.monotonic() + 10.0
        while bridge.stats()['watched'] and time.monotonic() < deadline:
            time.sleep(0.05)
        assert bridge.stats()['watched'] == []
        assert JOINT_STATES_TOPIC not in bridge._ros_subs
        # a latched topic published long before the client came still arrives
        _, _, channel, messages = asyncio.run(watch(url, DONE_TOPIC, count=1))
        assert decoder_for(channel)(messages[0][2]).data is True
    finally:
        bridge.close()


def test_bad_port_parameter_is_refused(ros):
    from rclpy.parameter import Parameter
    from nnftsmc_ros.nodes.foxglove_bridge import FoxgloveBridge
    with pytest.raises(ValueError, match='port'):
        FoxgloveBridge(context=ros.context, parameter_overrides=[Parameter('port', value=99999)])


# --------------------------------------------------------------------------------------------
# As a process (as `ros2 run nnftsmc_ros foxglove_bridge` would start it)
# --------------------------------------------------------------------------------------------

def _start_bridge(tmp_path, name, **params):
    from rosbag_test_utils import start_node_process
    return start_node_process('nnftsmc_ros.nodes.foxglove_bridge', params,
                              tmp_path / f'{name}.log')


def test_bridge_process_serves_a_client_and_stops_on_sigint(tmp_path):
    from rosbag_test_utils import RosHarness, stop_process, wait_for
    from sensor_msgs.msg import JointState

    proc, log = _start_bridge(tmp_path, 'bridge', port=0, topics=f'[{JOINT_STATES_TOPIC}]')
    ros = RosHarness()
    try:
        log_file = tmp_path / 'bridge.log'
        url_re = re.compile(r'on (ws://127\.0\.0\.1:\d+)')
        assert wait_for(lambda: url_re.search(log_file.read_text(errors='replace')), 30.0), \
            log_file.read_text(errors='replace')
        url = url_re.search(log_file.read_text()).group(1)
        from rclpy.node import Node
        talker = ros.add(Node('talker', context=ros.context))
        pub = talker.create_publisher(JointState, JOINT_STATES_TOPIC, 10)
        published = {}

        def publish():
            msg = joint_state(len(published))
            published[tuple(msg.position)] = len(published)
            pub.publish(msg)

        talker.create_timer(0.02, publish)
        _, _, channel, messages = asyncio.run(watch(url, JOINT_STATES_TOPIC, count=3,
                                                    timeout=30.0))
        check_joint_states(channel, messages, published)
        assert stop_process(proc, signal.SIGINT) == 0
        text = log_file.read_text(errors='replace')
        assert 'Traceback' not in text
        assert re.search(r'(\d+) messages forwarded \(/joint_states: (\d+)\)', text), text
    finally:
        stop_process(proc, signal.SIGKILL)
        log.close()
        ros.close()


def test_port_in_use_is_one_error_line_and_exit_1(tmp_path):
    from rosbag_test_utils import stop_process
    blocker = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    blocker.bind(('127.0.0.1', 0))
    blocker.listen(1)
    port = blocker.getsockname()[1]
    proc, log = _start_bridge(tmp_path, 'busy', port=port)
    try:
        assert proc.wait(timeout=60.0) == 1
        text = (tmp_path / 'busy.log').read_text(errors='replace')
        errors = [line for line in text.splitlines() if 'ERROR' in line]
        assert len(errors) == 1, text
        assert f'127.0.0.1:{port}' in errors[0] and 'in use' in errors[0], text
        assert 'Traceback' not in text
    finally:
        stop_process(proc, signal.SIGKILL)
        log.close()
        blocker.close()


def test_legacy_subprotocol_alone_is_refused():
    """The SDK speaks ``foxglove.sdk.v1``: a client offering only the old name gets HTTP 400."""
    import foxglove
    import websockets
    context = foxglove.Context()
    server = foxglove.start_server(host='127.0.0.1', port=0, context=context)
    try:
        async def connect(subprotocols):
            async with websockets.connect(f'ws://127.0.0.1:{server.port}',
                                          subprotocols=subprotocols) as ws:
                return ws.subprotocol

        with pytest.raises(websockets.exceptions.InvalidStatus, match='400'):
            asyncio.run(connect(['foxglove.websocket.v1']))
        assert asyncio.run(connect(SUBPROTOCOLS)) == 'foxglove.sdk.v1'
    finally:
        server.stop()


async def watch_graph(url, wanted, timeout=20.0):
    """
    Connect, subscribe to the connection graph, merge its updates until ``wanted`` holds.

    Returns (serverInfo, {topic: publisher ids}, {topic: subscriber ids}, {service: ids}).
    """
    import websockets
    deadline = time.monotonic() + timeout
    published, subscribed, services = {}, {}, {}
    async with websockets.connect(url, subprotocols=SUBPROTOCOLS, open_timeout=timeout) as ws:
        info = json.loads(await asyncio.wait_for(ws.recv(), timeout))
        await ws.send(json.dumps({'op': 'subscribeConnectionGraph'}))
        while not wanted(published, subscribed, services):
            frame = await asyncio.wait_for(ws.recv(), max(0.1, deadline - time.monotonic()))
            if isinstance(frame, bytes) or json.loads(frame)['op'] != 'connectionGraphUpdate':
                continue
            update = json.loads(frame)
            published.update({t['name']: t['publisherIds'] for t in update['publishedTopics']})
            subscribed.update({t['name']: t['subscriberIds']
                               for t in update['subscribedTopics']})
            services.update({s['name']: s['providerIds'] for s in update['advertisedServices']})
            for name in update.get('removedTopics', []):
                published.pop(name, None)
                subscribed.pop(name, None)
    return info, published, subscribed, services


def test_bridge_advertises_and_serves_the_connection_graph(ros):
    """The serverInfo names connectionGraph; the graph has publishers, subscribers, services."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger
    from nnftsmc_ros.nodes.foxglove_bridge import FoxgloveBridge

    bridge = FoxgloveBridge(context=ros.context, parameter_overrides=[
        Parameter('port', value=0), Parameter('discovery_period', value=0.1)])
    try:
        talker = Node('arm_sim', context=ros.context)
        listener = Node('controller', context=ros.context)
        ros.add(bridge)
        ros.add(talker)
        ros.add(listener)
        talker.create_publisher(JointState, JOINT_STATES_TOPIC, 10)
        listener.create_subscription(JointState, JOINT_STATES_TOPIC, lambda _m: None, 10)
        listener.create_service(Trigger, '/controller/reset', lambda _q, r: r)

        def wanted(published, subscribed, services):
            return ('/arm_sim' in published.get(JOINT_STATES_TOPIC, [])
                    and '/controller' in subscribed.get(JOINT_STATES_TOPIC, [])
                    and '/controller' in services.get('/controller/reset', []))

        info, published, subscribed, services = asyncio.run(
            watch_graph(bridge.url, wanted))
        assert 'connectionGraph' in info['capabilities'], info
        assert wanted(published, subscribed, services)
    finally:
        bridge.close()
