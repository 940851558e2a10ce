"""
arm_sim's start gate: wait for the subscriptions of ``start_requires_subscribers`` (no rclpy).

The node asks the ROS graph; this module decides.  An entry is ``TOPIC:N`` (at least N
subscriptions on TOPIC), ``TOPIC@NODE`` (a subscription of the node named NODE) or ``TOPIC``
(at least one).  Once every entry is met the gate waits ``settle`` s more (so that the other
nodes' publishers match the new subscriptions too) and opens; with ``timeout`` > 0 it opens
anyway after that long, with a warning, and is then gone for good.
"""


def parse_start_gate(entries):
    """
    Return the start gate ``[(text, topic, count, node)]`` of ``start_requires_subscribers``.

    Raises ValueError for a malformed entry.
    """
    gate = []
    for text in entries or []:
        text = str(text).strip()
        if not text:
            continue
        topic, node, count = text, None, 1
        if '@' in text:
            topic, node = (part.strip() for part in text.split('@', 1))
            if not node:
                raise ValueError(f'start_requires_subscribers: {text!r} names no node')
        elif ':' in text:
            topic, number = (part.strip() for part in text.rsplit(':', 1))
            try:
                count = int(number)
            except ValueError:
                raise ValueError(f'start_requires_subscribers: {text!r} is not TOPIC:N with '
                                 'N an integer') from None
            if count < 1:
                raise ValueError(f'start_requires_subscribers: {text!r}: N must be >= 1')
        if not topic.startswith('/') or len(topic) < 2:
            raise ValueError(f'start_requires_subscribers: {text!r}: the topic must be an '
                             'absolute name (/name)')
        gate.append((text, topic, count, node))
    return gate


class StartGate:
    """
    The gate's state machine; :meth:`update` is called from a periodic timer (steady time).

    ``log`` collects ``(level, text)`` lines for the node to log (level 'info' or 'warning').
    """

    #: s between two 'waiting for' lines.
    LOG_PERIOD = 5.0

    def __init__(self, entries, settle=0.25, timeout=0.0):
        """Parse ``entries``; ``settle`` and ``timeout`` in s (timeout 0: wait forever)."""
        self.entries = parse_start_gate(entries)
        self.settle = float(settle)
        self.timeout = float(timeout)
        self.log = []
        self._since = None  # when the gate was first met
        self._wait_start = None
        self._logged = None

    def take_log(self):
        """Return the ``(level, text, None)`` lines noted since the last call, and forget them."""
        lines, self.log = self.log, []
        return [(level, text, None) for level, text in lines]

    def __bool__(self):
        """Return whether there is a gate at all (entries left)."""
        return bool(self.entries)

    def missing(self, count_subscribers, subscriber_nodes):
        """
        Return the entries not met yet (as written).

        ``count_subscribers(topic)`` -> int and ``subscriber_nodes(topic)`` -> node names of
        the subscriptions on ``topic``: the node's graph queries.
        """
        out = []
        for text, topic, count, node in self.entries:
            if node is None:
                if count_subscribers(topic) < count:
                    out.append(text)
            elif not any(name == node for name in subscriber_nodes(topic)):
                out.append(text)
        return out

    def update(self, missing, now):
        """Return whether the gate is open at ``now`` (s) given the ``missing`` entries."""
        if not self.entries:
            return True
        if self._wait_start is None:
            self._wait_start = now
        if not missing:
            if self._since is None:
                self._since = now
                self.log.append(('info', f'start gate met ({", ".join(e[0] for e in self.entries)}'
                                 f'); starting in {self.settle:g} s'))
            return now - self._since >= self.settle
        self._since = None
        if self.timeout > 0.0 and now - self._wait_start >= self.timeout:
            self.log.append(('warning', f'start gate: still missing {", ".join(missing)} after '
                             f'{self.timeout:g} s; starting anyway'))
            self.entries = []
            return True
        if self._logged is None or now - self._logged >= self.LOG_PERIOD:
            self._logged = now
            self.log.append(('info', f'start gate: waiting for {", ".join(missing)}'))
        return False
