"""
Intra-process delivery between the nodes of one process (the composed graph).

rclpy has no intra-process communication (rclcpp's ``use_intra_process_comms``): two nodes of
one process talk through the middleware, and every message costs a serialisation, a
middleware hand-over, an executor wake-up and a deserialisation into a new Python object
(measured here, one process: about 108 us of CPU per lockstep tick over DDS against 33-41 us with
this module; deserialising one JointState alone takes 10-35 us).  This module gives the
composed graph what rclcpp's intra-process manager gives a C++ container:

- The process's DDS participant ignores its own endpoints (the Fast DDS participant property
  ``fastdds.ignore_local_endpoints``, set by a default XML profile before ``rclpy.init``,
  :func:`ignore_local_endpoints`): samples go over DDS only to other processes (a recorder,
  ``echo``, a trainer), never back into this one.  The graph (names, types, endpoint infos,
  ``count_subscribers``) still shows every local endpoint.
- :class:`IntraProcess` queues each message a local node publishes for every local
  subscription of the same topic and type with compatible QoS.  Over DDS it goes only when
  a reader in another process is matched (checked every :data:`REMOTE_CHECK_PERIOD` s) or
  the topic is latched, serialised once (``publish_raw``: the same CDR).  From the spin
  thread the queued message is the published object itself (zero copy, as rclcpp hands a
  shared message to its intra-process subscriptions): a local subscriber must not change it
  or keep it beyond its callback, and a publisher must not change it before the callbacks
  ran (the nodes here fill one preallocated message per topic once per tick, and the queue
  is drained before the next tick).  A serialised copy is queued instead for a publish from
  another thread (arm_sim's real-time loop thread), for latched (transient-local) topics
  (whose last ``depth`` samples are also kept for local subscriptions that come later) and
  for raw subscriptions (the recorder's, which get the CDR bytes).  The queue keeps each
  subscription's KEEP_LAST depth (older samples are dropped, as in a DDS reader history).
- The container calls :meth:`IntraProcess.drain` from its spin thread after each
  ``spin_once``: the callbacks run in publish order, one at a time, never inside another
  callback (a publish from a callback only queues), like callbacks of a single-threaded
  executor.  A publish from another thread sets :attr:`IntraProcess.arrived` (the
  EventsExecutor has no guard conditions, and its ``wake()`` does not end ``spin_once``).
- ``Publisher.get_subscription_count`` and ``Subscription.get_publisher_count`` count the
  local peers too (DDS alone would see none in this process).
- :func:`has_readers` tells a node whether a message would reach any reader (a local route,
  a latched topic, a reader in another process), so that it builds only those (the
  controller's ``/reference`` and ``~/state``, arm_sim's ``/clock``: doc/n_joints_ros.md).

Installed process-wide (the rclpy classes are patched) by the container program only, and
removed again by :meth:`IntraProcess.uninstall`.
"""

import collections
import math
import os
import tempfile
import threading
import time

from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, HistoryPolicy, qos_check_compatible, QoSCompatibility
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.subscription import Subscription

#: The environment variable Fast DDS 2.x reads its default XML profiles from.
PROFILES_ENV = 'FASTRTPS_DEFAULT_PROFILES_FILE'
_PROFILE_XML = """<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="nnftsmc_ros_composed" is_default_profile="true">
      <rtps>
        <propertiesPolicy>
          <properties>
            <property>
              <name>fastdds.ignore_local_endpoints</name>
              <value>true</value>
            </property>
          </properties>
        </propertiesPolicy>
      </rtps>
    </participant>
  </profiles>
</dds>
"""


def ignore_local_endpoints():
    """
    Make the DDS participant created next (by ``rclpy.init``) ignore its own endpoints.

    Writes a default Fast DDS XML profile with ``fastdds.ignore_local_endpoints`` and points
    :data:`PROFILES_ENV` at it; returns its path.  Raises RuntimeError when it cannot: another
    RMW than Fast DDS, or a profiles file of the user's own (it is not merged).
    """
    rmw = os.environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    if rmw not in ('rmw_fastrtps_cpp', 'rmw_fastrtps_dynamic_cpp'):
        raise RuntimeError(f'intra-process delivery needs Fast DDS, RMW_IMPLEMENTATION is {rmw}')
    for name in (PROFILES_ENV, 'FASTDDS_DEFAULT_PROFILES_FILE'):
        if os.environ.get(name):
            raise RuntimeError(f'intra-process delivery needs its own Fast DDS profile, but '
                               f'{name}={os.environ[name]} is set')
    fd, path = tempfile.mkstemp(prefix='nnftsmc_ros_composed_', suffix='.xml')
    with os.fdopen(fd, 'w', encoding='utf-8') as f:
        f.write(_PROFILE_XML)
    os.environ[PROFILES_ENV] = path
    return path


#: s; how long a publisher's count of DDS readers (other processes) is trusted.
REMOTE_CHECK_PERIOD = 0.05
_monotonic = time.monotonic
_get_ident = threading.get_ident


def _keep_last(qos):
    return int(qos.depth) if qos.history != HistoryPolicy.KEEP_ALL else 0


def _latched(qos):
    return qos.durability == DurabilityPolicy.TRANSIENT_LOCAL


class _PublisherState:
    """What the router keeps per publisher."""

    __slots__ = ('latched', 'remote', 'checked', 'sequence', 'readers', 'readers_at',
                 'readers_version')

    def __init__(self, latched):
        self.latched = latched  # deque of (bytes, source ns) for transient local, else None
        self.remote, self.checked, self.sequence = False, -math.inf, 0
        # The last has_readers verdict, when (monotonic s) and at which routing version.
        self.readers, self.readers_at, self.readers_version = True, -math.inf, -1


#: One queued delivery is a list [subscription, message (or bytes), source stamp ns,
#: publication sequence number, alive] (a list: a tenth of the cost of an object per message).
_SUB, _DATA, _STAMP, _SEQ, _ALIVE = range(5)


def _info(item):
    """Return the message info of a delivery (rclpy's dict), received now."""
    return {'source_timestamp': item[_STAMP], 'received_timestamp': time.time_ns(),
            'publication_sequence_number': item[_SEQ], 'reception_sequence_number': None}


#: The router of this process while installed (:func:`has_readers`).
_ACTIVE = None


def has_readers(pub):
    """
    Return whether a message published on ``pub`` now would reach any reader.

    Without an installed router (separate processes) always True: the node publishes as
    before and DDS decides.  With one (:class:`IntraProcess`), True when a local
    subscription is routed, the topic is latched, or a reader in another process is matched
    (the count the router itself sends by, checked every :data:`REMOTE_CHECK_PERIOD` s).  A
    node skips building a message nobody would get (``/reference``, ``~/state``, ``/clock``
    in a composed lockstep run without a recorder or an ``echo``).
    """
    router = _ACTIVE
    if router is None:
        return True
    state = router._pubs.get(pub)
    if (state is not None and state.readers_version == router._version
            and _monotonic() - state.readers_at <= REMOTE_CHECK_PERIOD):
        return state.readers  # the verdict of the last REMOTE_CHECK_PERIOD s, same routes
    return router.has_readers(pub)


class IntraProcess:
    """Deliver the messages of the local nodes to the local subscriptions (module docstring)."""

    def __init__(self):
        """Make an empty router; :meth:`install` it before the nodes are made."""
        self.nodes = []
        self.counters = {'delivered': 0, 'dropped_depth': 0, 'latched_replayed': 0}
        self._queue = collections.deque()
        self._pending = {}  # subscription -> deque of its live items (KEEP_LAST depth)
        self._routes = {}  # publisher -> [subscriptions]
        self._peers = {}  # subscription -> number of local publishers
        self._sub_info = {}  # subscription -> (KEEP_LAST depth, callback takes the info)
        self._raw_routes = set()  # publishers with a raw local subscription
        self._direct = {}  # publisher -> its subscriptions, for the direct path of _publish
        self._seen_pairs = set()
        self._pubs = {}  # publisher -> _PublisherState
        self._version = 0
        self._built = -1
        self._spin_thread = threading.get_ident()
        self._wake = None
        #: Set by a publish from another thread than the spin thread (which then waits on
        #: it: ``executor.wake()`` does not end the EventsExecutor's ``spin_once``).
        self.arrived = threading.Event()
        self.cross_thread = False
        self._lock = threading.RLock()  # queue and routes, against a publish from another thread
        self._originals = None

    # ------------------------------------------------------------------ set-up
    def install(self):
        """Patch the rclpy classes (process-wide); the calling thread is the spin thread."""
        if self._originals is not None:
            return self
        global _ACTIVE
        self._spin_thread = threading.get_ident()
        router = _ACTIVE = self
        orig = {
            'publish': Publisher.publish,
            'get_subscription_count': Publisher.get_subscription_count,
            'get_publisher_count': Subscription.get_publisher_count,
            'create_publisher': Node.create_publisher,
            'create_subscription': Node.create_subscription,
            'destroy_publisher': Node.destroy_publisher,
            'destroy_subscription': Node.destroy_subscription,
        }
        self._originals = orig

        def publish(pub, msg):
            router._publish(pub, msg, orig['publish'], orig['get_subscription_count'])

        def get_subscription_count(pub):
            return orig['get_subscription_count'](pub) + len(router._routes_of(pub))

        def get_publisher_count(sub):
            router._routes_of(None)
            return orig['get_publisher_count'](sub) + router._peers.get(sub, 0)

        def changed(name):
            def wrapper(node, *args, **kwargs):
                try:
                    return orig[name](node, *args, **kwargs)
                finally:
                    router._version += 1
            return wrapper

        Publisher.publish = publish
        Publisher.get_subscription_count = get_subscription_count
        Subscription.get_publisher_count = get_publisher_count
        for name in ('create_publisher', 'create_subscription', 'destroy_publisher',
                     'destroy_subscription'):
            setattr(Node, name, changed(name))
        return self

    def uninstall(self):
        """Restore the rclpy classes."""
        if self._originals is None:
            return
        global _ACTIVE
        orig, self._originals = self._originals, None
        if _ACTIVE is self:
            _ACTIVE = None
        Publisher.publish = orig['publish']
        Publisher.get_subscription_count = orig['get_subscription_count']
        Subscription.get_publisher_count = orig['get_publisher_count']
        for name in ('create_publisher', 'create_subscription', 'destroy_publisher',
                     'destroy_subscription'):
            setattr(Node, name, orig[name])

    def add_node(self, node):
        """Route ``node``'s publishers and subscriptions (call once it is constructed)."""
        self.nodes.append(node)
        self._version += 1

    def remove_node(self, node):
        """Stop routing ``node`` (before it is destroyed)."""
        if node in self.nodes:
            self.nodes.remove(node)
            self._version += 1

    def wake_with(self, executor):
        """Make a publish from another thread wake ``executor`` (``executor.wake()``)."""
        self._wake = executor.wake

    # ------------------------------------------------------------------ routing
    def _routes_of(self, pub):
        if self._built != self._version:
            self._rebuild()
        return self._routes.get(pub, ()) if pub is not None else ()

    def _rebuild(self):
        with self._lock:
            self._rebuild_locked()

    def _rebuild_locked(self):
        version = self._version
        pubs = [p for n in self.nodes for p in n.publishers]
        subs = [s for n in self.nodes for s in n.subscriptions]
        by_topic = collections.defaultdict(list)
        for sub in subs:
            by_topic[sub.topic_name].append(sub)
        routes, peers, replay, raw = {}, collections.Counter(), [], set()
        for pub in pubs:
            matched = []
            for sub in by_topic.get(pub.topic_name, ()):
                if sub.msg_type is not pub.msg_type:
                    continue
                compatible, _reason = qos_check_compatible(pub.qos_profile, sub.qos_profile)
                if compatible == QoSCompatibility.ERROR:
                    continue
                matched.append(sub)
                peers[sub] += 1
                pair = (id(pub), id(sub))
                if pair not in self._seen_pairs:
                    self._seen_pairs.add(pair)
                    if _latched(sub.qos_profile) and pub in self._pubs:
                        replay.append((pub, sub))
            if matched:
                routes[pub] = matched
                if any(sub.raw for sub in matched):
                    raw.add(pub)
        live = set(subs)
        self._routes, self._peers, self._raw_routes = routes, dict(peers), raw
        # The common case, once per rebuild: a stream topic (not latched) whose local
        # subscriptions all take the message object (none raw): see _publish.
        self._direct = {pub: tuple(subs) for pub, subs in routes.items()
                        if pub not in raw and not _latched(pub.qos_profile)}
        # Per subscription, once: its KEEP_LAST depth (0: keep all) and whether its callback
        # takes the message info (rclpy's QoS and enum properties cost a few us per call).
        self._sub_info = {sub: (_keep_last(sub.qos_profile), sub._callback_type
                                == Subscription.CallbackType.WithMessageInfo) for sub in subs}
        self._pending = {s: q for s, q in self._pending.items() if s in live}
        self._built = version
        for pub, sub in replay:  # latched samples for a subscription that came later
            state = self._pubs[pub]
            for data, stamp in state.latched or ():
                self._enqueue(sub, data, stamp, state.sequence)
                self.counters['latched_replayed'] += 1

    def _state_of(self, pub):
        state = self._pubs.get(pub)
        if state is None:
            qos = pub.qos_profile
            depth = max(1, _keep_last(qos) or 1)
            keep = collections.deque(maxlen=depth) if _latched(qos) else None
            state = self._pubs[pub] = _PublisherState(keep)
        return state

    def _remote(self, pub, state, dds_count):
        """Return whether a reader in another process is matched (checked once a period)."""
        now = _monotonic()
        if now - state.checked > REMOTE_CHECK_PERIOD:
            state.remote = dds_count(pub) > 0  # DDS matches: other processes only
            state.checked = now
        return state.remote

    def has_readers(self, pub):
        """Return whether a publish on ``pub`` would reach a reader (see :func:`has_readers`)."""
        if self._built != self._version:
            self._rebuild()
        state = self._pubs.get(pub) or self._state_of(pub)
        if pub in self._routes or state.latched is not None:
            readers, at = True, _monotonic()  # holds until the routes change
        else:
            readers = self._remote(pub, state, self._originals['get_subscription_count'])
            at = state.checked  # the DDS count's time: trusted as long as before
        # Kept for the module function's next calls (this routing version only).
        state.readers, state.readers_at, state.readers_version = readers, at, self._built
        return readers

    def _publish(self, pub, msg, publish, dds_count):
        state = self._pubs.get(pub) or self._state_of(pub)
        if self._built != self._version:
            self._rebuild()
        subs = self._direct.get(pub)
        if (subs is not None and type(msg) is pub.msg_type
                and _get_ident() == self._spin_thread):
            # The direct path (a lockstep tick's state and command): what the general path
            # below does for a message object from the spin thread on a stream topic whose
            # local subscriptions all take it: DDS only for a reader in another process,
            # then the object itself queued for each subscription.
            if self._remote(pub, state, dds_count):
                publish(pub, serialize_message(msg))
            state.sequence += 1
            item_of = (msg, time.time_ns(), state.sequence, True)
            with self._lock:
                for sub in subs:
                    self._enqueue_item([sub, *item_of])
            return
        subs = self._routes.get(pub, ())
        remote = self._remote(pub, state, dds_count)
        latched = state.latched
        if not subs and latched is None:  # the common case of a diagnostic topic
            if remote or not isinstance(msg, pub.msg_type):
                publish(pub, msg)  # to another process (or rclpy's TypeError)
            state.sequence += 1
            return
        is_bytes = isinstance(msg, bytes)
        if not is_bytes and not isinstance(msg, pub.msg_type):
            publish(pub, msg)  # rclpy's TypeError
            return
        other_thread = _get_ident() != self._spin_thread
        data = msg if is_bytes else None
        if data is None and (latched is not None or remote or other_thread
                             or pub in self._raw_routes):
            data = serialize_message(msg)  # once, for DDS and every copy
        if latched is not None or remote:
            publish(pub, data)  # no reader elsewhere: nothing to send (as rclcpp does)
        state.sequence += 1
        stamp = time.time_ns()
        if latched is not None:
            latched.append((data, stamp))
        if not subs:
            return
        # Zero copy from the spin thread: the message object itself (see the module
        # docstring); bytes (a copy) for raw subscriptions, latched topics and other threads.
        copy = latched is not None or other_thread
        seq = state.sequence
        with self._lock:
            for sub in subs:
                self._enqueue(sub, data if (copy or sub.raw) else msg, stamp, seq)
        if other_thread:
            self.cross_thread = True
            self.arrived.set()
            if self._wake is not None:
                self._wake()

    def _enqueue(self, sub, data, stamp, seq):
        self._enqueue_item([sub, data, stamp, seq, True])

    def _enqueue_item(self, item):
        sub = item[_SUB]
        pending = self._pending.get(sub)
        if pending is None:
            pending = self._pending[sub] = collections.deque()
        depth = self._sub_info[sub][0]
        if depth and len(pending) >= depth:
            pending.popleft()[_ALIVE] = False  # KEEP_LAST: the oldest sample is replaced
            self.counters['dropped_depth'] += 1
        pending.append(item)
        self._queue.append(item)

    # ------------------------------------------------------------------ delivery
    @property
    def pending(self):
        """Return whether deliveries are queued."""
        return bool(self._queue)

    def flush(self):
        """Run the deliveries queued now (not those they queue in turn); return how many."""
        return self.drain(limit=len(self._queue))

    def drain(self, limit=256):
        """Run up to ``limit`` queued deliveries (from the spin thread); return how many."""
        done = 0
        queue, lock, counters = self._queue, self._lock, self.counters
        while queue and done < limit:
            with lock:
                item = queue.popleft()
                if not item[_ALIVE]:
                    continue
                item[_ALIVE] = False
                sub = item[_SUB]
                pending = self._pending.get(sub)
                if pending:
                    pending.popleft()
            if self._built != self._version:
                self._rebuild()
            if sub not in self._peers:
                continue  # destroyed meanwhile
            data = item[_DATA]
            if not sub.raw and isinstance(data, bytes):
                data = deserialize_message(data, sub.msg_type)
            done += 1
            counters['delivered'] += 1
            if self._sub_info[sub][1]:
                sub.callback(data, _info(item))
            else:
                sub.callback(data)
        return done
