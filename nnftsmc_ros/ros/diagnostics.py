"""
/diagnostics messages, the ROS way (diagnostic_msgs/DiagnosticArray; rqt_robot_monitor, Foxglove).

Every node reports one DiagnosticStatus (its name, a level, a one-line message and key-value
pairs) on :data:`~nnftsmc_ros.names.DIAGNOSTICS_TOPIC`, about once a second::

    status = make_status('arm_sim', 'ERROR', 'fault: non-finite state', {'ticks': 12})
    pub.publish(make_array([status], stamp=node.get_clock().now().to_msg()))

This module imports diagnostic_msgs only (no rclpy); :func:`create_diagnostics_publisher`
takes the node.
"""

import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from ..names import DIAGNOSTICS_TOPIC

#: Level names -> DiagnosticStatus levels (bytes, as the message field holds them).
LEVELS = {'OK': DiagnosticStatus.OK, 'WARN': DiagnosticStatus.WARN,
          'ERROR': DiagnosticStatus.ERROR, 'STALE': DiagnosticStatus.STALE}
#: Characters of one value at most (a key-value pair stays readable in a monitor).
MAX_VALUE_CHARS = 200


def format_value(value):
    """Return a value as the text of a KeyValue: numbers in full, bools lower case."""
    if isinstance(value, bool):
        text = 'true' if value else 'false'
    elif isinstance(value, float):
        text = repr(value) if math.isfinite(value) else str(value)
    elif isinstance(value, (list, tuple)):
        text = '[' + ', '.join(format_value(v) for v in value) + ']'
    elif value is None:
        text = ''
    else:
        text = str(value)
    return text if len(text) <= MAX_VALUE_CHARS else text[:MAX_VALUE_CHARS - 3] + '...'


def key_values(values):
    """Return ``[(key, text)]`` of a dict (or pairs) of values, in their order."""
    items = values.items() if hasattr(values, 'items') else values
    return [(str(key), format_value(value)) for key, value in items]


def make_status(name, level, message, values=(), hardware_id=''):
    """
    Return a DiagnosticStatus: ``level`` 'OK' | 'WARN' | 'ERROR' | 'STALE', 0-3 or the byte.

    ``values`` is a dict (or pairs) turned into KeyValue strings by :func:`key_values`.
    """
    status = DiagnosticStatus()
    status.name = str(name)
    if isinstance(level, str):
        level = LEVELS[level]
    elif isinstance(level, int):
        level = bytes([level])  # 0 OK, 1 WARN, 2 ERROR, 3 STALE
    status.level = bytes(level)
    status.message = str(message)
    status.hardware_id = str(hardware_id)
    status.values = [KeyValue(key=k, value=v) for k, v in key_values(values)]
    return status


def make_array(statuses, stamp=None):
    """Return a DiagnosticArray of ``statuses``; ``stamp``: builtin_interfaces/Time, if given."""
    array = DiagnosticArray()
    if stamp is not None:
        array.header.stamp = stamp
    array.status = list(statuses)
    return array


def status_dict(status):
    """Return (level name, message, {key: value text}) of a DiagnosticStatus (for tests, tools)."""
    names = {v: k for k, v in LEVELS.items()}
    return names.get(bytes(status.level), repr(status.level)), status.message, {
        kv.key: kv.value for kv in status.values}


def create_diagnostics_publisher(node, depth=10):
    """Return ``node``'s publisher of /diagnostics (reliable, volatile, keep last ``depth``)."""
    from .qos import stream_qos
    return node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, stream_qos(depth))
