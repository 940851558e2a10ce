"""
The ``foxglove_bridge`` node: serve the live ROS topics to Foxglove over its WebSocket protocol.

Built on the official Foxglove SDK (``foxglove-sdk``).  Each selected topic of the graph is
advertised as one Foxglove channel with its ros2msg schema (the .msg text and its
dependencies, as a rosbag2 MCAP schema holds it) and ``cdr`` message encoding.  The bridge
subscribes to a ROS topic (raw: the CDR bytes as received) only while at least one Foxglove
client is subscribed to its channel, and logs each message it takes to the channel with its
reception time (ns) as the timestamp.  See ``doc/foxglove.md``.

Parameters (all optional):

- ``topics`` (string[], default []): topics to serve; empty = every visible topic, also those
  that appear later (the graph is polled every ``discovery_period`` s).
- ``host`` (string, default ``127.0.0.1``), ``port`` (int, default 8765; 0: any free port):
  where the WebSocket server listens.  A port in use ends the node with one error line, exit 1.
- ``include_hidden`` (bool, default false): with ``topics`` empty, also hidden topics.
- ``qos_depth`` (int, messages, default 10): depth of the ROS subscriptions (KEEP_LAST;
  reliability and durability adapt to the publishers, as rosbag2 does).
- ``discovery_period`` (float, s, default 0.5), ``report_period`` (float, s, default 0 = only
  at the end): graph polling and counter logging periods.

A topic whose type cannot be resolved (no .msg definition, no Python class) is skipped with
one warning and counted; a client that disconnects only ends its subscriptions.

Capabilities (:data:`~nnftsmc_ros.ros.foxglove_channels.CAPABILITIES`): ``connectionGraph``:
while a client subscribes to it (Foxglove's Topic Graph panel), the graph's publishers,
subscribers and services per node are sent, and again whenever they change (polled every
``discovery_period`` s).

The 3D view (issue 23 §3; parameter ``robot``: ``paper_arm``, ``ur5``, ``panda``, ``kinova``
or a URDF path; ``tf_rate`` Hz, default 50; ``reference_ghost``, default true): the channels
``/robot_description`` (std_msgs/String: the URDF, sent to each client that subscribes, as a
latched topic is), ``/tf`` (foxglove.FrameTransforms: one transform per URDF joint, parent link
-> child link, from forward kinematics of the latest ``/joint_states`` at every tick of
``tf_rate``, plus the ghost's ``ref/...`` tree from the latest ``/reference``) and
``/reference/robot_description`` (the ghost's URDF); the ``assets`` capability serves
``package://example-robot-data/...`` meshes from the installed share folder.  The math is
:mod:`nnftsmc_ros.arm.kinematics`; a JointState it cannot use (a missing joint, NaN) is counted
(``tf errors``) and warned about once per reason.
"""

import queue
import threading
import time

import foxglove
from foxglove.websocket import Capability, ConnectionGraph, ServerListener
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from ..arm.kinematics import AssetResolver, joint_vector, load_view
from ..bags.schema import resolve_schema
from ..files import FileRefused
from ..names import FOXGLOVE_NODE, JOINT_STATES_TOPIC, REFERENCE_TOPIC
from ..ros.foxglove_channels import (CAPABILITIES, ChannelBook, GHOST_DESCRIPTION_TOPIC,
                                     graph_view, MESSAGE_ENCODING, PARAMETERS, parse_settings,
                                     ROBOT_DESCRIPTION_TOPIC, SCHEMA_ENCODING, TF_TOPIC,
                                     VIEW_TOPICS)
from ..ros.messages import import_message_class
from ..ros.qos import subscription_qos
from ..ros.runtime import run_main

#: s; how often the clients' (un)subscriptions are applied to the ROS subscriptions.
CLIENT_EVENT_PERIOD = 0.05


class _Listener(ServerListener):
    """Queue the clients' (un)subscriptions (SDK thread) for the executor thread."""

    def __init__(self, events, graph_wanted):
        self.events = events
        self.graph_wanted = graph_wanted

    def on_connection_graph_subscribe(self):
        self.graph_wanted.set()

    def on_connection_graph_unsubscribe(self):
        self.graph_wanted.clear()

    def on_subscribe(self, client, channel):
        self.events.put((int(channel.id), int(client.id), 1))

    def on_unsubscribe(self, client, channel):
        self.events.put((int(channel.id), int(client.id), -1))


class FoxgloveBridge(Node):
    """Serve graph topics as Foxglove channels; see the module docstring for parameters."""

    NODE_NAME = FOXGLOVE_NODE

    def __init__(self, **kwargs):
        """Declare the parameters and start the WebSocket server (OSError if it cannot)."""
        super().__init__(self.NODE_NAME, **kwargs)
        for name, (default, text) in PARAMETERS.items():
            # dynamic typing: a bad value gets parse_settings' one-line error, not rclpy's
            self.declare_parameter(name, default, ParameterDescriptor(
                description=text, dynamic_typing=True))
        settings = parse_settings({name: self.get_parameter(name).value
                                   for name in PARAMETERS})
        host, port = settings.host, settings.port
        # the 3D view's robot first: a bad robot ends the node before a port is taken
        self.view = load_view(settings.robot) if settings.robot else None
        self.assets = AssetResolver() if self.view is not None else None
        self.book = ChannelBook(settings.topics, settings.include_hidden,
                                reserved=VIEW_TOPICS if self.view is not None else ())
        self._depth = settings.qos_depth
        self._channels = {}   # topic -> foxglove.Channel
        self._classes = {}    # topic -> message class
        self._ros_subs = {}   # topic -> raw subscription (while watched)
        self._events = queue.SimpleQueue()
        self._graph_wanted = threading.Event()  # a client watches the connection graph
        self._graph_sent = None                 # the GraphView last sent
        self._closed = False
        self._fox = foxglove.Context()
        self._latched = {}  # channel id -> CDR bytes sent to each new subscriber
        self._view_channels = []
        self.view_stats = {'tf_messages': 0, 'tf_errors': 0, 'assets_served': 0,
                           'assets_refused': 0}
        self._warned = set()
        capabilities = list(CAPABILITIES)
        try:
            self.server = foxglove.start_server(
                name=self.get_fully_qualified_name(), host=host, port=port, context=self._fox,
                server_listener=_Listener(self._events, self._graph_wanted),
                capabilities=[getattr(Capability, name) for name in CAPABILITIES],
                asset_handler=self._fetch_asset if self.assets is not None else None)
        except (RuntimeError, OverflowError, ValueError) as err:
            raise OSError(f'cannot serve the Foxglove WebSocket on {host}:{port}: {err}') \
                from None
        self.url = f'ws://{host}:{self.server.port}'
        if self.view is not None:
            self._start_view(settings)
            capabilities.append('Assets')
        wanted = ', '.join(self.book.wanted) or 'all topics'
        self.get_logger().info(f'serving {wanted} on {self.url} (Foxglove: Open connection > '
                               'Foxglove WebSocket; subprotocol foxglove.sdk.v1; capabilities: '
                               f'{", ".join(capabilities)})')
        self.create_timer(max(0.05, settings.discovery_period), self.discover)
        # (guard conditions would wake sooner, but the EventsExecutor does not support them)
        self.create_timer(CLIENT_EVENT_PERIOD, self._apply_client_events)
        if settings.report_period > 0:
            self.create_timer(settings.report_period, self.report)
        self.discover()

    # -- the 3D view -----------------------------------------------------------------------

    def _start_view(self, settings):
        """Advertise the URDF, ghost and /tf channels; follow /joint_states and /reference."""
        from foxglove.channels import FrameTransformsChannel
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rclpy.serialization import serialize_message
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        schema = foxglove.Schema(name='std_msgs/msg/String', encoding=SCHEMA_ENCODING,
                                 data=resolve_schema('std_msgs/msg/String').encode('utf-8'))
        texts = {ROBOT_DESCRIPTION_TOPIC: self.view.description}
        if settings.reference_ghost:
            texts[GHOST_DESCRIPTION_TOPIC] = self.view.ghost_description
        self._view_channels = []
        for topic, text in texts.items():
            channel = foxglove.Channel(topic, schema=schema, context=self._fox,
                                       message_encoding=MESSAGE_ENCODING)
            self._latched[channel.id()] = serialize_message(String(data=text))
            self._view_channels.append(channel)
        self._tf = FrameTransformsChannel(TF_TOPIC, context=self._fox)
        self._view_channels.append(self._tf)
        self._latest = {}  # topic -> latest raw JointState bytes
        self._joint_state_class = JointState
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        for topic in (JOINT_STATES_TOPIC,) + ((REFERENCE_TOPIC,) if settings.reference_ghost
                                              else ()):
            self.create_subscription(JointState, topic, self._keeper(topic), qos, raw=True)
        self.create_timer(1.0 / settings.tf_rate, self._publish_transforms)
        self.get_logger().info(
            f'3D view of {self.view.model.name} ({self.view.model.n} joints, '
            f'{len(self.view.joints)} transforms) at {settings.tf_rate:g} Hz: '
            f'{", ".join(texts)}, {TF_TOPIC}' + (' (ghost: ref/...)' if settings.reference_ghost
                                                 else ''))

    def _keeper(self, topic):
        latest = self._latest

        def keep(data):
            latest[topic] = data

        return keep

    def _warn_once(self, reason):
        if reason not in self._warned and len(self._warned) < 100:
            self._warned.add(reason)
            self.get_logger().warning(reason)

    def _pose(self, topic):
        """Return q of the latest JointState on ``topic`` (model order), or None."""
        from rclpy.serialization import deserialize_message
        data = self._latest.get(topic)
        if data is None:
            return None
        try:
            msg = deserialize_message(data, self._joint_state_class)
            return joint_vector(msg.name, msg.position, self.view.joint_names)
        except Exception as err:  # noqa: B902 - a peer's bad message: count, keep serving
            self.view_stats['tf_errors'] += 1
            self._warn_once(f'3D view: {topic} not used: {err}')
            self._latest.pop(topic, None)
            return None

    def _publish_transforms(self):
        """Log the transforms of the latest /joint_states (and the ghost of /reference)."""
        from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Timestamp, \
            Vector3
        if self._closed or not self._tf.has_sinks():
            return  # nobody watches /tf: no forward kinematics
        q, q_d = self._pose(JOINT_STATES_TOPIC), self._pose(REFERENCE_TOPIC)
        if q is None and q_d is None:
            return
        now = time.time_ns()
        stamp = Timestamp(sec=now // 1_000_000_000, nsec=now % 1_000_000_000)
        items = (self.view.transforms(q) if q is not None else []) + (
            self.view.ghost_transforms(q_d) if q_d is not None else [])
        msg = FrameTransforms(transforms=[
            FrameTransform(timestamp=stamp, parent_frame_id=t.parent, child_frame_id=t.child,
                           translation=Vector3(x=t.translation[0], y=t.translation[1],
                                               z=t.translation[2]),
                           rotation=Quaternion(x=t.rotation[0], y=t.rotation[1],
                                               z=t.rotation[2], w=t.rotation[3]))
            for t in items])
        try:
            self._tf.log(msg, log_time=now)
        except Exception:  # noqa: B902 - the SDK's errors: count, keep serving
            self.book.log_errors += 1
            return
        self.view_stats['tf_messages'] += 1

    def _fetch_asset(self, uri):
        """Return a ``package://example-robot-data/...`` asset's bytes or None (SDK thread)."""
        try:
            data = self.assets.fetch(uri)
        except FileRefused as err:
            self.view_stats['assets_refused'] += 1
            self._warn_once(f'asset refused: {err}')
            return None
        except Exception as err:  # noqa: B902 - never raise into the SDK's thread
            self.view_stats['assets_refused'] += 1
            self._warn_once(f'asset refused: {err!r}')
            return None
        self.view_stats['assets_served'] += 1
        return data

    # -- channels --------------------------------------------------------------------------

    def discover(self):
        """Advertise a channel for every selected topic of the graph not yet served."""
        if self._closed:
            return
        for name, types in self.get_topic_names_and_types():
            skipped = self.book.skipped
            plan = self.book.plan(name, types)
            if plan is None:
                self._warn_skipped(name, skipped)
                continue
            try:
                cls = import_message_class(plan.type_name)
                schema = foxglove.Schema(name=plan.type_name, encoding=SCHEMA_ENCODING,
                                         data=plan.schema.encode('utf-8'))
                channel = foxglove.Channel(name, schema=schema, context=self._fox,
                                           message_encoding=MESSAGE_ENCODING)
            except (ImportError, RuntimeError, ValueError, TypeError) as err:
                self.book.fail(name, tuple(types), str(err))
                self._warn_skipped(name, skipped)
                continue
            self._channels[name], self._classes[name] = channel, cls
            self.book.add(plan, channel.id())
            self.get_logger().info(f'advertising {name} ({plan.type_name})')
        self._send_graph()

    def _send_graph(self):
        """Send the connection graph when a client watches it and it changed."""
        if not self._graph_wanted.is_set():
            self._graph_sent = None  # the next subscriber gets it at once
            return

        def names(infos):
            return [f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos]

        def services():
            for node, namespace in self.get_node_names_and_namespaces():
                full = f"{namespace.rstrip('/')}/{node}"
                for service, _types in self.get_service_names_and_types_by_node(node,
                                                                                namespace):
                    yield service, full

        try:
            view = graph_view([n for n, _t in self.get_topic_names_and_types()],
                              lambda t: names(self.get_publishers_info_by_topic(t)),
                              lambda t: names(self.get_subscriptions_info_by_topic(t)),
                              services())
        except Exception as err:  # noqa: B902 - rclpy's graph errors: count, keep serving
            self.book.log_errors += 1
            self.get_logger().warning(f'cannot read the connection graph: {err!r}')
            return
        if view == self._graph_sent:
            return
        graph = ConnectionGraph()
        for topic, nodes in view.published.items():
            graph.set_published_topic(topic, list(nodes))
        for topic, nodes in view.subscribed.items():
            graph.set_subscribed_topic(topic, list(nodes))
        for service, nodes in view.services.items():
            graph.set_advertised_service(service, list(nodes))
        self.server.publish_connection_graph(graph)
        self._graph_sent = view

    def _warn_skipped(self, topic, skipped_before):
        if self.book.skipped != skipped_before:
            self.get_logger().warning(f'not serving {topic} (skipped, the other topics are '
                                      f'served): {self.book.failed[topic][1]}')

    def _apply_client_events(self):
        """Start / stop ROS subscriptions as the first client comes / the last one leaves."""
        while not self._closed:
            try:
                channel_id, client_id, delta = self._events.get_nowait()
            except queue.Empty:
                return
            if delta > 0 and channel_id in self._latched:
                # the URDF channels: every new subscriber gets the text (a latched topic)
                try:
                    self._fox_channel(channel_id).log(self._latched[channel_id])
                except Exception:  # noqa: B902 - the SDK's errors: count, keep serving
                    self.book.log_errors += 1
                continue
            if delta > 0:
                topic = self.book.client_subscribed(channel_id)
                if topic is not None:
                    self._subscribe(topic)
            else:
                topic = self.book.client_unsubscribed(channel_id)
                if topic is not None and topic in self._ros_subs:
                    self.destroy_subscription(self._ros_subs.pop(topic))
            if topic is not None:
                what = 'watching' if delta > 0 else 'no client left on'
                self.get_logger().info(f'client {client_id}: {what} {topic}')

    def _fox_channel(self, channel_id):
        return next(c for c in self._view_channels if c.id() == channel_id)

    def _subscribe(self, topic):
        try:
            offered = [p.qos_profile for p in self.get_publishers_info_by_topic(topic)]
            self._ros_subs[topic] = self.create_subscription(
                self._classes[topic], topic, self._forwarder(topic),
                subscription_qos(offered, self._depth), raw=True)
        except Exception as err:  # noqa: B902 - rclpy's errors: count, keep serving the rest
            self.book.log_errors += 1
            self.get_logger().warning(f'cannot subscribe to {topic}: {err!r}')

    def _forwarder(self, topic):
        channel = self._channels[topic]
        book = self.book

        def forward(data, info):
            stamp = info.get('received_timestamp') or time.time_ns()
            try:
                channel.log(data, log_time=int(stamp))
            except Exception:  # noqa: B902 - the SDK's errors: count, keep serving
                book.log_errors += 1
                return
            book.count(topic)

        return forward

    # -- reporting and shutdown ------------------------------------------------------------

    def stats(self):
        """Return the bridge's counters (see :meth:`ChannelBook.stats`) and its URL."""
        return dict(self.book.stats(), url=self.url, **self.view_stats)

    def report(self):
        """Log the counters."""
        view = ''
        if self.view is not None:
            s = self.view_stats
            view = (f'; 3D view: {s["tf_messages"]} transform messages, {s["tf_errors"]} tf '
                    f'errors, {s["assets_served"]} assets served, {s["assets_refused"]} '
                    'refused')
        self.get_logger().info(self.book.summary() + view)

    def close(self):
        """Stop the server and close the channels; idempotent."""
        if self._closed:
            return
        self._closed = True
        self.server.stop()
        for channel in list(self._channels.values()) + getattr(self, '_view_channels', []):
            channel.close()

    def on_exit(self):
        """Log the counters, then stop serving."""
        if not self._closed and self.context.ok():
            self.report()
        self.close()

    def destroy_node(self):
        """Stop serving, then destroy the node."""
        self.close()
        return super().destroy_node()


def main(args=None):
    """Run the bridge (``ros2 run nnftsmc_ros foxglove_bridge``) until SIGINT / SIGTERM."""
    return run_main(FoxgloveBridge, args)


if __name__ == '__main__':
    main()
