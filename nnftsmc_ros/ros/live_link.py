"""
The controller's half of the live learning loop, as a helper any node can own.

::

    link = LiveLink(node, compensator, send_every=100, exploration_sigma=0.05)
    law.set_compensator(link.law_compensator)     # records a transition per tick
    ...                                           # each tick, after law.compute:
    link.after_tick()                             # sends a batch every send_every ticks
    link.ready()                                  # False until the first authenticated weights

- publishes ``/ddpg/transitions`` (std_msgs/Float64MultiArray, layout of
  :mod:`nnftsmc_ros.learning.live`), reliable, depth 100; every batch names its source
  (``layout.dim[2]`` = 'actor=<id>;session=<s>;seq=<n>'): the ``actor_id`` parameter (empty:
  the node's fully qualified name, e.g. ``/arm0/controller``), this link's session (its start
  time, ns) and the batch's sequence number 0, 1, 2, ... so that the trainer counts lost
  batches per actor and refuses replayed ones; with a key, every batch is signed
  (``layout.dim[3]``: the time of sending and HMAC-SHA256 under the key of
  ``weights_key_file``, :func:`nnftsmc_ros.learning.weights_auth.sign_transitions`), and a
  trainer with the key takes only signed batches;
- subscribes ``/ddpg/actor_weights`` (transient local) and swaps weights that pass the
  :class:`nnftsmc_ros.learning.weights_auth.WeightGate` into the compensator in the
  subscription callback, i.e. between two ticks of a single-threaded executor, with one
  reference assignment.  The gate takes only weights with a valid HMAC-SHA256 under the key of
  ``weights_key_file`` (or, with an empty ``weights_key_file`` and
  ``weights_allow_unsigned: true``, unsigned ones), a newer (epoch, version) than the last
  accepted, signed within ``weights_max_age`` [30 s] of this node's clock (the trainer
  re-signs its latched weights every few seconds, so an old genuine message, e.g. from a bag,
  cannot start a controller), the shape and at most the a_max of the compensator the node
  was configured with,
  no parameter above 1e4, and, once it runs authenticated weights, actions on the last
  ``weights_check_states`` observed states that are finite and, per joint, within
  ``weights_max_change`` (RMS, normalised) of the running actor's, or no further from the
  hindsight u* of those states than the running actor's (+0.05 RMS).  A refused message (reason in
  ``last_reason``, counted in ``rejected`` and per kind in ``counts``) leaves the actor in
  use in place; a re-delivered copy of the weights in use is ignored
  (``counts['duplicate']``).
- ``ready()`` is False until the first weights pass the gate: a controller must not answer
  states before (it would run the configured checkpoint, not the trainer's actor).

The parameters ``actor_id``, ``weights_key_file``, ``weights_allow_unsigned``,
``weights_trainer_id``, ``weights_max_change``, ``weights_max_age`` and
``weights_check_states`` are declared on
the node (if it has not declared them).  A key file that does not exist yet (the trainer
creates the default one) is looked for again on every weight message.  If the trainer dies
nothing happens here: no weights arrive, the actor in use stays.
"""

import math
import time

from nnftsmc_ros.learning.compensator import OBS_DIM
from nnftsmc_ros.learning.live import (pack_transitions, row_width, source_label,
                                       TransitionRecorder)
from nnftsmc_ros.learning.weights_auth import (AuthError, default_key_path, load_key,
                                               MAX_AGE_S, MAX_CHANGE, Verdict, WeightGate)
from nnftsmc_ros.names import TRANSITIONS_TOPIC, WEIGHTS_TOPIC
from nnftsmc_ros.ros.messages import msg_to_flat
from nnftsmc_ros.ros.qos import latched_qos
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

#: The link's node parameters: name -> (default, description).
PARAMETERS = {
    'actor_id': ('', "learn_online: this actor's id in the transition batches (no ';' or "
                 "'='); empty: the node's fully qualified name"),
    'weights_key_file': (default_key_path(), 'learn_online: HMAC key file shared with the '
                         'trainer; empty: no key (see weights_allow_unsigned)'),
    'weights_allow_unsigned': (False, 'learn_online: with no key file, take unsigned weights '
                               '(anyone on the DDS domain can then replace the actor)'),
    'weights_trainer_id': ('', 'learn_online: take weights only from this trainer id; '
                           'empty: any holder of the key'),
    'weights_max_change': (MAX_CHANGE, 'learn_online: largest RMS change (normalised action, '
                           'per joint) of a new actor on the recent states; inf: no check'),
    'weights_check_states': (200, 'learn_online: recent states the new actor is checked on'),
    'weights_max_age': (MAX_AGE_S, 'learn_online: take only weights signed within this many s '
                        "of this node's clock (the trainer re-signs them every few s)"),
}


def _parameter(node, name, given):
    if given is not None:
        return given
    if not node.has_parameter(name):
        default, text = PARAMETERS[name]
        node.declare_parameter(name, default, ParameterDescriptor(description=text,
                                                                  read_only=True))
    return node.get_parameter(name).value


class LiveLink:
    """
    Send transitions to the trainer and take its authenticated weights, for one compensator.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that owns the publisher and the subscription.
    compensator : nnftsmc_ros.learning.compensator.Compensator
        The tick-side compensator whose weights are replaced; its weights at construction
        fix the joint count (the arm's), the network shape and the a_max bound the trainer's
        must fit.
    send_every : int
        Transitions per message (0: do not record or send, only receive weights).
    exploration_sigma : float
        Std of the exploration noise of eq. 27 (normalised action); 0 at deployment.
    key_file, allow_unsigned, trainer_id, max_change, check_states, actor_id, max_age
        Override the node parameters ``weights_*`` and ``actor_id`` (None: use them).
    design : CompensatorDesign or None
        The needed compensation's gains of the transitions' u* (``kv``, ``a_max`` per
        joint; :func:`nnftsmc_ros.learning.arm_design.arm_design`); None: the paper arm's.

    """

    def __init__(self, node, compensator, send_every=100, exploration_sigma=0.0, seed=None,
                 transitions_topic=TRANSITIONS_TOPIC, weights_topic=WEIGHTS_TOPIC,
                 key_file=None, allow_unsigned=None, trainer_id=None, max_change=None,
                 check_states=None, actor_id=None, max_age=None, design=None):
        self.node = node
        self.compensator = compensator
        self.n_joints = compensator.n_joints
        compensator.set_exploration(exploration_sigma, seed)
        self.send_every = int(send_every)
        self.recorder = None
        if self.send_every > 0:
            self.recorder = (TransitionRecorder(compensator) if design is None
                             else TransitionRecorder(compensator, design))
        self.accepted = self.rejected = self.sent = self.errors = 0
        self.rows_sent = 0  # transition rows in the batches sent
        self.last_reason = ''
        self._ticks = 0
        self.actor_id = str(_parameter(node, 'actor_id', actor_id)) or \
            node.get_fully_qualified_name()
        self.session = str(time.time_ns())
        self.seq = 0  # sequence number of the next batch
        source_label(self.actor_id, 0, self.session)  # ValueError now on a bad id
        self.key_file = str(_parameter(node, 'weights_key_file', key_file))
        self.gate = WeightGate(
            compensator.weights, None, bool(_parameter(node, 'weights_allow_unsigned',
                                                       allow_unsigned)),
            str(_parameter(node, 'weights_trainer_id', trainer_id)),
            float(_parameter(node, 'weights_max_change', max_change)),
            max_age=float(_parameter(node, 'weights_max_age', max_age)))
        n = max(0, int(_parameter(node, 'weights_check_states', check_states)))
        self._recent = np.zeros((n, self.n_joints * OBS_DIM))
        self._n_recent = 0
        # the last transitions sent (features and u*)
        self._recent_rows = np.zeros((0, row_width(self.n_joints)))
        self._ready_callbacks = []
        self._load_key()
        self._last_warn = -math.inf
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                         reliability=ReliabilityPolicy.RELIABLE)
        self.pub = node.create_publisher(Float64MultiArray, transitions_topic, qos)
        self.sub = node.create_subscription(Float64MultiArray, weights_topic, self._on_weights,
                                            latched_qos())
        self._msg = Float64MultiArray()

    def _load_key(self):
        """Load the key file (if configured and not loaded yet); return the reason if it fails."""
        if self.gate.key is not None or not self.key_file:
            return ''
        try:
            self.gate.key = load_key(self.key_file)
        except AuthError as exc:
            self.last_reason = str(exc)
            return str(exc)
        return ''

    @property
    def law_compensator(self):
        """Return the object to hand to ``DDPGNNFTSMC.set_compensator``."""
        return self.recorder if self.recorder is not None else self.compensator

    @property
    def version(self):
        """Return the version of the weights in use."""
        return self.compensator.version

    @property
    def counts(self):
        """Return the gate's counters per kind (accepted are in ``accepted``)."""
        return dict(self.gate.counts)

    def ready(self):
        """Return whether weights from the trainer passed the gate (control may start)."""
        return self.gate.ready

    def on_ready(self, callback):
        """Call ``callback()`` once the first weights passed the gate (now, if they did)."""
        if self.gate.ready:
            callback()
        else:
            self._ready_callbacks.append(callback)

    def after_tick(self):
        """Count a tick and keep its features; every ``send_every`` ticks send transitions."""
        n = self._recent.shape[0]
        raw = self.compensator.last_raw
        if n and raw is not None:
            self._recent[self._n_recent % n] = raw
            self._n_recent += 1
        if self.recorder is None:
            return
        self._ticks += 1
        if self._ticks >= self.send_every:
            self.flush()

    def recent_states(self):
        """
        Return (raw features (m, 5 n), u* (m, n) or None) of the last m recent ticks.

        The last transitions sent (m <= ``weights_check_states``), which carry the hindsight
        u*; without transitions, the features of the last ticks (no u*).
        """
        rows = self._recent_rows
        if rows.shape[0]:
            n = self.n_joints
            return rows[:, :n * OBS_DIM], rows[:, -n:]
        return self._recent[:min(self._n_recent, self._recent.shape[0])], None

    def flush(self):
        """Publish the transitions recorded since the last message (signed with the key)."""
        self._ticks = 0
        if self.recorder is None:
            return
        rows = self.recorder.drain()
        if rows.shape[0] == 0:
            return
        n = self._recent.shape[0]
        self._recent_rows = np.concatenate((self._recent_rows, rows))[-n:] if n else rows[:0]
        data, dims = pack_transitions(rows, self.actor_id, self.seq, self.session,
                                      key=self.gate.key, n=self.n_joints)
        msg = self._msg
        msg.layout.dim = [MultiArrayDimension(label=a, size=b, stride=c) for a, b, c in dims]
        msg.data = data.tolist()
        self.pub.publish(msg)
        self.sent += 1
        self.rows_sent += rows.shape[0]
        self.seq += 1

    def offer(self, data, dims):
        """Run the gate on (data, dims) and swap accepted weights in; return the Verdict."""
        problem = self._load_key()
        if problem:  # configured, but not there (yet) or unusable: nothing can be verified
            self.gate.counts['no_key'] = self.gate.counts.get('no_key', 0) + 1
            self.rejected += 1
            self.last_reason = f'no usable weights key: {problem}'
            return Verdict(None, self.last_reason, 'no_key')
        recent, u_star = self.recent_states()
        verdict = self.gate.check(data, dims, recent, self.compensator.weights, u_star)
        self.last_reason = verdict.reason
        if verdict.weights is not None:
            self.compensator.set_weights(verdict.weights)
            self.accepted += 1
            callbacks, self._ready_callbacks = self._ready_callbacks, []
            for callback in callbacks:
                callback()
        elif verdict.kind != 'duplicate':
            self.rejected += 1
        return verdict

    def _on_weights(self, msg):
        try:
            data, dims = msg_to_flat(msg)
            verdict = self.offer(data, dims)
        except Exception as exc:  # noqa: B902 - a weight message never stops the controller
            self.errors += 1
            self.rejected += 1
            self._warn(f'weight message failed: {type(exc).__name__}: {exc}')
            return
        if verdict.weights is not None:
            self.node.get_logger().info(f'actor weights: {verdict.reason}')
        elif verdict.kind != 'duplicate':
            self._warn(f'rejected actor weights ({verdict.kind}): {verdict.reason}')

    def _warn(self, text):
        now = time.monotonic()
        if now - self._last_warn >= 1.0:
            self._last_warn = now
            self.node.get_logger().warning(f'{text} (counts {self.gate.counts})')

    def status(self):
        """Return the link's counters for diagnostics."""
        return {'ready': self.ready(), 'version': self.version, 'accepted': self.accepted,
                'actor_id': self.actor_id, 'seq': self.seq,
                'rejected': self.rejected, 'sent': self.sent, 'rows_sent': self.rows_sent,
                'errors': self.errors,
                'trainer': self.gate.trainer or '', 'last_reason': self.last_reason,
                **{f'refused_{k}': v for k, v in self.gate.counts.items()}}
