"""
The arm in 3D through the Foxglove bridge, tested as a client would (issue 23 §3).

The bridge runs in process (private rclpy context) with ``robot`` set; a talker publishes
``/joint_states`` and ``/reference``; a WebSocket client (``websockets``, subprotocol
``foxglove.sdk.v1``) subscribes to ``/robot_description``, ``/reference/robot_description`` and
``/tf``, decodes the URDF (mcap-ros2-support's CDR decoder from the advertised schema) and the
transforms (foxglove.FrameTransforms, protobuf: a small wire-format reader, checked against the
SDK's own encoder), and fetches meshes through the asset handler (``fetchAsset``).
"""

import asyncio
import json
import signal
import struct
import time
import xml.etree.ElementTree as ET

from nnftsmc_ros.arm.kinematics import GHOST_PREFIX, load_view
from nnftsmc_ros.names import JOINT_STATES_TOPIC, REFERENCE_TOPIC
from nnftsmc_ros.ros.foxglove_channels import (GHOST_DESCRIPTION_TOPIC, ROBOT_DESCRIPTION_TOPIC,
                                               TF_TOPIC)
import numpy as np
import pytest
from test_foxglove_bridge import decoder_for, ROS_HARNESS, SUBPROTOCOLS  # noqa: F401

pytestmark = pytest.mark.processes

TF_RATE = 50.0
FETCH_ASSET_RESPONSE = 4  # opcode of the server's binary fetchAsset response
DAE = 'package://example-robot-data/robots/ur_description/meshes/ur5/visual/base.dae'
STL = 'package://example-robot-data/robots/ur_description/meshes/ur5/collision/base.stl'
REFUSED = ('package://example-robot-data/../../../../../../etc/passwd',
           'package://example-robot-data/robots/ur_description/../../../../etc/hostname',
           'file:///etc/passwd', 'package://other_package/robots/x.stl',
           'package://example-robot-data/robots')


# --------------------------------------------------------------------------------------------
# foxglove.FrameTransforms on the wire (protobuf)
# --------------------------------------------------------------------------------------------

def _varint(buf, i):
    shift = value = 0
    while True:
        byte = buf[i]
        i += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if not byte & 0x80:
            return value, i


def _fields(buf):
    """Yield (field number, value) of a protobuf message (varint, fixed64 double, bytes)."""
    i = 0
    while i < len(buf):
        key, i = _varint(buf, i)
        number, kind = key >> 3, key & 7
        if kind == 0:
            value, i = _varint(buf, i)
        elif kind == 1:
            value = struct.unpack_from('<d', buf, i)[0]
            i += 8
        elif kind == 2:
            size, i = _varint(buf, i)
            value = bytes(buf[i:i + size])
            i += size
        else:
            raise AssertionError(f'wire type {kind} not expected in FrameTransforms')
        yield number, value


def _vector(buf, names):
    out = dict.fromkeys(names, 0.0)  # proto3: zeros are not sent
    for number, value in _fields(buf):
        out[names[number - 1]] = value
    return tuple(out[n] for n in names)


def decode_frame_transforms(buf):
    """Return [(parent, child, (x, y, z), (qx, qy, qz, qw))] of a FrameTransforms message."""
    out = []
    for number, item in _fields(buf):
        assert number == 1  # repeated FrameTransform transforms = 1
        parent = child = ''
        trans, rot = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0)
        for field, value in _fields(item):
            if field == 2:
                parent = value.decode()
            elif field == 3:
                child = value.decode()
            elif field == 4:
                trans = _vector(value, 'xyz')
            elif field == 5:
                rot = _vector(value, 'xyzw')
        out.append((parent, child, trans, rot))
    return out


def test_wire_reader_reads_what_the_sdk_encodes():
    from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Vector3
    msg = FrameTransforms(transforms=[
        FrameTransform(parent_frame_id='world', child_frame_id='ref/world',
                       translation=Vector3(x=1.5, y=0.0, z=-2.25),
                       rotation=Quaternion(x=0.0, y=0.6, z=0.0, w=0.8)),
        FrameTransform(parent_frame_id='a', child_frame_id='b',
                       translation=Vector3(x=0.0, y=3.0, z=0.0),
                       rotation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))])
    assert decode_frame_transforms(msg.encode()) == [
        ('world', 'ref/world', (1.5, 0.0, -2.25), (0.0, 0.6, 0.0, 0.8)),
        ('a', 'b', (0.0, 3.0, 0.0), (0.0, 0.0, 0.0, 1.0))]


# --------------------------------------------------------------------------------------------
# The client
# --------------------------------------------------------------------------------------------

async def view_client(url, seconds, uris, timeout=30.0):
    """
    Subscribe to the 3D channels for ``seconds`` after the first transform, fetch ``uris``.

    Returns (serverInfo, {topic: channel}, {topic: [payload]}, [(receive s, payload) of /tf],
    {uri: (status, error, data)}).
    """
    import websockets
    topics = (ROBOT_DESCRIPTION_TOPIC, GHOST_DESCRIPTION_TOPIC, TF_TOPIC)
    deadline = time.monotonic() + timeout
    async with websockets.connect(url, subprotocols=SUBPROTOCOLS, open_timeout=timeout,
                                  max_size=None) as ws:
        assert ws.subprotocol == 'foxglove.sdk.v1'
        info = json.loads(await asyncio.wait_for(ws.recv(), timeout))
        assert info['op'] == 'serverInfo', info
        channels = {}
        while set(channels) != set(topics):
            frame = json.loads(await asyncio.wait_for(ws.recv(), deadline - time.monotonic()))
            if frame['op'] == 'advertise':
                channels.update({c['topic']: c for c in frame['channels']
                                 if c['topic'] in topics})
        sub_of = {i + 1: t for i, t in enumerate(topics)}
        await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
            {'id': i, 'channelId': channels[t]['id']} for i, t in sub_of.items()]}))
        for i, uri in enumerate(uris):
            await ws.send(json.dumps({'op': 'fetchAsset', 'uri': uri, 'requestId': 100 + i}))
        payloads = {t: [] for t in topics}
        tf, assets, first_tf = [], {}, None
        while (first_tf is None or time.monotonic() < first_tf + seconds
               or len(assets) < len(uris) or not payloads[ROBOT_DESCRIPTION_TOPIC]):
            frame = await asyncio.wait_for(ws.recv(), max(0.1, deadline - time.monotonic()))
            if isinstance(frame, str):
                frame = json.loads(frame)
                assert frame.get('op') != 'status' or frame.get('level', 0) < 2, frame
                continue
            if frame[0] == FETCH_ASSET_RESPONSE:
                request, status, size = struct.unpack_from('<IBI', frame, 1)
                error = frame[10:10 + size].decode()
                assets[uris[request - 100]] = (status, error, bytes(frame[10 + size:]))
                continue
            _, sub_id, _stamp = struct.unpack_from('<BIQ', frame, 0)
            payloads[sub_of[sub_id]].append(frame[13:])
            if sub_of[sub_id] == TF_TOPIC:
                now = time.monotonic()
                first_tf = now if first_tf is None else first_tf
                if now <= first_tf + seconds:
                    tf.append((now - first_tf, frame[13:]))
        return info, channels, payloads, tf, assets


def _run_view(ros, robot, q, q_d, names_order=None, seconds=2.0):
    """Start the bridge for ``robot``, publish q / q_d, run the client; return its results."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState
    from nnftsmc_ros.nodes.foxglove_bridge import FoxgloveBridge
    bridge = FoxgloveBridge(context=ros.context, parameter_overrides=[
        Parameter('port', value=0), Parameter('robot', value=robot),
        Parameter('tf_rate', value=TF_RATE), Parameter('topics', value=['/none'])])
    view = bridge.view
    try:
        talker = Node('arm_talker', context=ros.context)
        ros.add(bridge)
        ros.add(talker)
        order = names_order or list(range(view.model.n))
        names = [view.joint_names[j] for j in order]
        pubs = {t: talker.create_publisher(JointState, t, 10)
                for t in (JOINT_STATES_TOPIC, REFERENCE_TOPIC)}

        def publish():
            for topic, values in ((JOINT_STATES_TOPIC, q), (REFERENCE_TOPIC, q_d)):
                pubs[topic].publish(JointState(name=names + ['other_joint'],
                                               position=[float(values[j]) for j in order]
                                               + [9.0]))

        talker.create_timer(0.002, publish)  # 500 Hz: the bridge decimates to TF_RATE
        result = asyncio.run(view_client(bridge.url, seconds, (DAE, STL) + REFUSED))
        stats = bridge.stats()
        # the client left: nobody watches /tf, no forward kinematics any more
        time.sleep(0.5)
        idle = bridge.stats()['tf_messages']
        time.sleep(0.5)
        assert bridge.stats()['tf_messages'] == idle > 0
        return view, stats, result
    finally:
        bridge.close()


def _check(view, stats, result, q, q_d, seconds=2.0):
    info, channels, payloads, tf, assets = result
    # the capabilities: assets (the mesh handler)
    assert 'assets' in info['capabilities'], info['capabilities']
    # the URDF, as a client decodes it, is the robot's file
    channel = channels[ROBOT_DESCRIPTION_TOPIC]
    assert channel['schemaName'] == 'std_msgs/msg/String' and channel['encoding'] == 'cdr'
    urdf = decoder_for(channel)(payloads[ROBOT_DESCRIPTION_TOPIC][0]).data
    with open(view.urdf_path, encoding='utf-8') as handle:
        assert urdf == handle.read()
    root = ET.fromstring(urdf)
    links = {link.get('name') for link in root.findall('link')}
    ghost = ET.fromstring(decoder_for(channels[GHOST_DESCRIPTION_TOPIC])(
        payloads[GHOST_DESCRIPTION_TOPIC][0]).data)
    ghost_links = {link.get('name') for link in ghost.findall('link')}
    assert ghost_links == {GHOST_PREFIX + n for n in links}
    # /tf: every message names every link once (real and ghost), values from FK of q / q_d
    assert channels[TF_TOPIC]['schemaName'] == 'foxglove.FrameTransforms'
    expected = {(t.parent, t.child): t for t in view.transforms(q) + view.ghost_transforms(q_d)}
    children = {c for _, c in expected}
    assert children == (links - {view.root_link}) | {GHOST_PREFIX + n for n in links}
    for _t, payload in tf:
        decoded = decode_frame_transforms(payload)
        assert {(p, c) for p, c, _, _ in decoded} == set(expected)
        assert len(decoded) == len(expected)
        for parent, child, trans, rot in decoded:
            want = expected[(parent, child)]
            assert np.allclose(trans, want.translation, atol=1e-12)
            assert np.allclose(rot, want.rotation, atol=1e-12)
    # the rate: 50 Hz asked; loosely (a loaded machine), at least 10 Hz and at most 75 Hz
    rate = len(tf) / seconds
    assert 10.0 <= rate <= 1.5 * TF_RATE, rate
    # meshes through fetchAsset: the files' bytes; refusals outside example-robot-data
    from nnftsmc_ros.arm.kinematics import AssetResolver
    resolver = AssetResolver()
    for uri in (DAE, STL):
        status, error, data = assets[uri]
        assert status == 0, error
        with open(resolver.path(uri), 'rb') as handle:
            assert data == handle.read()
    assert b'<COLLADA' in assets[DAE][2][:2000]
    (triangles,) = struct.unpack_from('<I', assets[STL][2], 80)  # binary STL
    assert len(assets[STL][2]) == 84 + 50 * triangles and triangles > 100
    for uri in REFUSED:
        status, error, data = assets[uri]
        assert status == 1 and data == b'', (uri, status, error)
    assert stats['assets_served'] == 2 and stats['assets_refused'] == len(REFUSED)
    assert stats['tf_errors'] == 0 and stats['tf_messages'] >= len(tf)
    return rate


def test_paper_arm_in_3d(ros):
    q, q_d = np.array([0.4, -1.1]), np.array([0.5, -1.0])
    view, stats, result = _run_view(ros, 'paper_arm', q, q_d)
    _check(view, stats, result, q, q_d)
    # the paper's kinematics: link2's frame at l1 (cos q1, sin q1) in the arm's plane
    tf = {c: (p, t) for p, c, t, _ in decode_frame_transforms(result[3][-1][1])}
    assert tf['link2'][0] == 'link1' and np.allclose(tf['link2'][1], (1.0, 0.0, 0.0))
    assert tf['link1'][0] == 'base_link' and np.allclose(tf['link1'][1], 0.0)


@pytest.mark.parametrize('robot', ('ur5', 'panda'))
def test_urdf_arm_in_3d_joints_matched_by_name(ros, robot):
    view = load_view(robot)
    rng = np.random.default_rng(3)
    q = rng.uniform(-1.5, 1.5, view.model.n)
    q_d = q + 0.2
    order = list(rng.permutation(view.model.n))  # a driver's own order
    view, stats, result = _run_view(ros, robot, q, q_d, names_order=order)
    assert view.model.n == {'ur5': 6, 'panda': 7}[robot]
    _check(view, stats, result, q, q_d)


def test_bad_robot_is_refused_before_the_port(ros):
    from rclpy.parameter import Parameter
    from nnftsmc_ros.nodes.foxglove_bridge import FoxgloveBridge
    with pytest.raises(ValueError, match='unknown robot'):
        FoxgloveBridge(context=ros.context, parameter_overrides=[
            Parameter('port', value=0), Parameter('robot', value='no_such_arm')])


def test_bridge_process_with_a_bad_robot_is_one_error_line_and_exit_1(tmp_path):
    from rosbag_test_utils import start_node_process, stop_process
    proc, log = start_node_process('nnftsmc_ros.nodes.foxglove_bridge',
                                   {'port': 0, 'robot': 'no_such_arm'}, tmp_path / 'bad.log')
    try:
        assert proc.wait(timeout=60.0) == 1
        text = (tmp_path / 'bad.log').read_text(errors='replace')
        errors = [line for line in text.splitlines() if 'ERROR' in line]
        assert len(errors) == 1 and "unknown robot 'no_such_arm'" in errors[0], text
        assert 'Traceback' not in text and 'serving' not in text
    finally:
        stop_process(proc, signal.SIGKILL)
        log.close()


async def _watch_tf_for(url, seconds, timeout=30.0):
    """Subscribe to /tf for ``seconds``; return the /tf payloads that came."""
    import websockets
    async with websockets.connect(url, subprotocols=SUBPROTOCOLS, open_timeout=timeout) as ws:
        await ws.recv()
        channels = {}
        while TF_TOPIC not in channels:
            frame = json.loads(await asyncio.wait_for(ws.recv(), timeout))
            if frame['op'] == 'advertise':
                channels.update({c['topic']: c for c in frame['channels']})
        await ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
            {'id': 1, 'channelId': channels[TF_TOPIC]['id']}]}))
        payloads, end = [], time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                frame = await asyncio.wait_for(ws.recv(), max(0.05, end - time.monotonic()))
            except asyncio.TimeoutError:
                break
            if isinstance(frame, bytes):
                payloads.append(frame[13:])
        return payloads


def test_joint_states_of_other_joints_are_counted_not_drawn(ros):
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState
    from nnftsmc_ros.nodes.foxglove_bridge import FoxgloveBridge
    bridge = FoxgloveBridge(context=ros.context, parameter_overrides=[
        Parameter('port', value=0), Parameter('robot', value='paper_arm'),
        Parameter('topics', value=['/none'])])
    try:
        talker = Node('bad_driver', context=ros.context)
        ros.add(bridge)
        ros.add(talker)
        pub = talker.create_publisher(JointState, JOINT_STATES_TOPIC, 10)
        talker.create_timer(0.01, lambda: pub.publish(JointState(
            name=['shoulder', 'elbow'], position=[0.1, 0.2])))
        payloads = asyncio.run(_watch_tf_for(bridge.url, 1.5))
        stats = bridge.stats()
        assert payloads == [] and stats['tf_messages'] == 0
        assert stats['tf_errors'] >= 5, stats  # one per 50 Hz tick that saw a new bad state
        assert len(bridge._warned) == 1 and "['joint1', 'joint2'] missing" in next(
            iter(bridge._warned))
    finally:
        bridge.close()
