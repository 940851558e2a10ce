"""
Take every message waiting in a subscription's reader, not one per executor cycle.

rclpy's executors take at most one message per ready subscription per wait cycle, and every
cycle also runs the ready timers.  A node whose timer callback is long (the trainer's
training burst) therefore ingests about one message per burst whatever arrives; with many
publishers its reader history fills and KEEP_LAST drops the oldest samples (doc/fleet.md,
*Scaling*: 253 batches lost at N = 8 before the trainer drained).  :func:`take_pending`
takes the next waiting message the way the executor does (``take_message`` on the
subscription's handle), so a callback can drain the reader.
"""

from rclpy.exceptions import InvalidHandle


def take_pending(subscription):
    """Return the next message waiting in ``subscription``'s reader, None if there is none."""
    try:
        with subscription.handle:
            info = subscription.handle.take_message(subscription.msg_type, subscription.raw)
    except InvalidHandle:  # destroyed meanwhile (shutdown)
        return None
    return None if info is None else info[0]


def drain(subscription, handle, limit=1000):
    """Call ``handle(msg)`` for up to ``limit`` waiting messages; return how many were taken."""
    n = 0
    while n < int(limit):
        msg = take_pending(subscription)
        if msg is None:
            break
        handle(msg)
        n += 1
    return n
