"""
``/diagnostics`` messages (diagnostic_msgs/DiagnosticArray), what rqt_robot_monitor shows.

Minimal API shared by the nodes::

    status = make_status('trainer', OK, {'version': 12, 'rejected': 0}, 'training')
    pub.publish(make_array(node.get_clock().now().to_msg(), [status]))

Values are written as strings (floats with ``repr``, so NaN shows as ``nan``).
"""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

#: Levels of diagnostic_msgs/DiagnosticStatus.
OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE


def _text(value):
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return ' '.join(_text(v) for v in value)
    return str(value)


def make_status(name, level, values, message='', hardware_id=''):
    """Return a DiagnosticStatus ``name`` with ``level`` (0-3) and key/value pairs ``values``."""
    status = DiagnosticStatus()
    status.level = bytes([int(level)])
    status.name = str(name)
    status.message = str(message)[:1000]
    status.hardware_id = str(hardware_id)
    status.values = [KeyValue(key=str(k), value=_text(v)) for k, v in values.items()]
    return status


def make_array(stamp, statuses):
    """Return a DiagnosticArray stamped ``stamp`` (builtin_interfaces/Time) with ``statuses``."""
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    msg.status = list(statuses)
    return msg
