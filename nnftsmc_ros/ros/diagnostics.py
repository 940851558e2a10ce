"""
/diagnostics messages (diagnostic_msgs/DiagnosticArray), what rqt_robot_monitor and Foxglove show.

::

    status = make_status('controller: loop', OK, {'ticks': 1000, 'law': 'nnftsmc'}, 'running')
    pub.publish(make_array(node.get_clock().now().to_msg(), [status]))

Levels follow diagnostic_msgs/DiagnosticStatus: :data:`OK` 0, :data:`WARN` 1, :data:`ERROR` 2,
:data:`STALE` 3.  Values become KeyValue strings (floats with ``repr``, so nothing is lost).
"""

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

OK, WARN, ERROR, STALE = 0, 1, 2, 3


def make_status(name, level, values, message='', hardware_id=''):
    """Return a DiagnosticStatus: ``level`` 0-3, ``values`` {key: value} as KeyValue strings."""
    status = DiagnosticStatus()
    status.level = bytes([int(level)])
    status.name = str(name)
    status.message = str(message)
    status.hardware_id = str(hardware_id)
    status.values = [KeyValue(key=str(key), value=_text(value)) for key, value in values.items()]
    return status


def make_array(stamp, statuses):
    """Return a DiagnosticArray stamped ``stamp`` (builtin_interfaces/Time) with ``statuses``."""
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    msg.status = list(statuses)
    return msg


def _text(value):
    if isinstance(value, float):
        return repr(value)
    return str(value)
