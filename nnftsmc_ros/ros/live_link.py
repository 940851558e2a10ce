"""
The controller's half of the live learning loop, as a helper any node can own.

::

    link = LiveLink(node, compensator, send_every=100, exploration_sigma=0.05)
    law.set_compensator(link.law_compensator)     # records a transition per tick
    ...                                           # each tick, after law.compute:
    link.after_tick()                             # sends a batch every send_every ticks

- publishes ``/ddpg/transitions`` (std_msgs/Float64MultiArray, layout of
  :mod:`nnftsmc_ros.learning.live`), reliable, depth 100;
- subscribes ``/ddpg/actor_weights`` (transient local) and swaps validated weights into the
  compensator in the subscription callback, i.e. between two ticks of a single-threaded
  executor, with one reference assignment; a rejected message (reason in ``last_reason``,
  counted in ``rejected``) leaves the last good actor in place.  Weights older than the ones in
  use are refused (a restarted, untrained trainer cannot overwrite a trained actor).

If the trainer dies nothing happens here: no weights arrive, the actor in use stays.
"""

from nnftsmc_ros.learning.live import pack_transitions, TransitionRecorder
from nnftsmc_ros.names import TRANSITIONS_TOPIC, WEIGHTS_TOPIC
from nnftsmc_ros.ros.messages import msg_to_flat
from nnftsmc_ros.ros.qos import latched_qos
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension


class LiveLink:
    """
    Send transitions to the trainer and take its weights, for one compensator.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that owns the publisher and the subscription.
    compensator : nnftsmc_ros.learning.compensator.Compensator
        The tick-side compensator whose weights are replaced.
    send_every : int
        Transitions per message (0: do not record or send, only receive weights).
    exploration_sigma : float
        Std of the exploration noise of eq. 27 (normalised action); 0 at deployment.

    """

    def __init__(self, node, compensator, send_every=100, exploration_sigma=0.0, seed=None,
                 transitions_topic=TRANSITIONS_TOPIC, weights_topic=WEIGHTS_TOPIC):
        self.node = node
        self.compensator = compensator
        compensator.set_exploration(exploration_sigma, seed)
        self.send_every = int(send_every)
        self.recorder = TransitionRecorder(compensator) if self.send_every > 0 else None
        self.accepted = self.rejected = self.sent = 0
        self.last_reason = ''
        self._ticks = 0
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                         reliability=ReliabilityPolicy.RELIABLE)
        self.pub = node.create_publisher(Float64MultiArray, transitions_topic, qos)
        self.sub = node.create_subscription(Float64MultiArray, weights_topic, self._on_weights,
                                            latched_qos())
        self._msg = Float64MultiArray()

    @property
    def law_compensator(self):
        """Return the object to hand to ``DDPGNNFTSMC.set_compensator``."""
        return self.recorder if self.recorder is not None else self.compensator

    @property
    def version(self):
        """Return the version of the weights in use."""
        return self.compensator.version

    def after_tick(self):
        """Count a tick; every ``send_every`` ticks publish the recorded transitions."""
        if self.recorder is None:
            return
        self._ticks += 1
        if self._ticks >= self.send_every:
            self.flush()

    def flush(self):
        """Publish the transitions recorded since the last message (if any)."""
        self._ticks = 0
        if self.recorder is None:
            return
        rows = self.recorder.drain()
        if rows.shape[0] == 0:
            return
        data, dims = pack_transitions(rows)
        msg = self._msg
        msg.layout.dim = [MultiArrayDimension(label=a, size=b, stride=c) for a, b, c in dims]
        msg.data = data.tolist()
        self.pub.publish(msg)
        self.sent += 1

    def _on_weights(self, msg):
        data, dims = msg_to_flat(msg)
        ok, reason = self.compensator.try_set_flat(data, dims,
                                                   min_version=self.compensator.version)
        self.last_reason = reason
        if ok:
            self.accepted += 1
        else:
            self.rejected += 1
            self.node.get_logger().warning(f'rejected actor weights: {reason}')
