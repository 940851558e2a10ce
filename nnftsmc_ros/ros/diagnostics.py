"""
/diagnostics messages, the ROS way (diagnostic_msgs/DiagnosticArray; rqt_robot_monitor, Foxglove).

Every node reports one DiagnosticStatus (its name, a level, a one-line message and key-value
pairs) on :data:`~nnftsmc_ros.names.DIAGNOSTICS_TOPIC`, about once a second::

    status = make_status('arm_sim', 'ERROR', 'fault: non-finite state', {'ticks': 12})
    pub.publish(make_array([status], stamp=node.get_clock().now().to_msg()))

This module imports diagnostic_msgs only (no rclpy); :func:`create_diagnostics_publisher`
takes the node.  Per-joint values are named by the model's joints (:func:`joint_values`:
``panda_joint3 position (rad)``), for any number of joints.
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


def joint_values(joint_names, series):
    """
    Return ``{'<joint> <label> (<unit>)': value}`` of per-joint series, joint by joint.

    ``series`` holds (label, unit, values) with one value per joint of ``joint_names`` (the
    model's names, URDF order); values None (not known yet) is left out; another length is a
    ValueError naming the series.  Joint by joint, so a monitor lists each joint's values
    together: ``panda_joint1 position (rad)``, ``panda_joint1 velocity (rad/s)``, ...
    """
    names = [str(name) for name in joint_names]
    rows = []
    for label, unit, values in series:
        if values is None:
            continue
        values = list(values)
        if len(values) != len(names):
            raise ValueError(f'{label}: {len(values)} values for {len(names)} joints')
        rows.append((f' {label} ({unit})' if unit else f' {label}', values))
    return {joint + key: values[j] for j, joint in enumerate(names) for key, values in rows}


def arm_sim_joint_values(core):
    """
    Return arm_sim's per-joint /diagnostics values (:func:`joint_values`).

    ``core`` is an :class:`nnftsmc_ros.arm.sim_loop.ArmSimCore`: the plant's q (rad), dq
    (rad/s), the torque applied on the last tick (N m, clamped) and the torque limit (N m;
    left out when there is none).
    """
    q, dq, applied = core.state()
    return joint_values(core.joint_names, (
        ('position', 'rad', [float(v) for v in q]),
        ('velocity', 'rad/s', [float(v) for v in dq]),
        ('effort', 'N m', [float(v) for v in applied]),
        ('torque limit', 'N m', core.torque_limit)))


def controller_joint_values(step):
    """
    Return the controller's per-joint /diagnostics values (:func:`joint_values`).

    ``step`` is a :class:`nnftsmc_ros.control.step.ControllerStep`; of the last answered tick:
    e1 = q - q_d (rad), e2 = dq - dq_d (rad/s), the law's s, the torque sent tau (N m) and,
    for the laws with one, the compensation a (N m, eq. 22).  Before the first tick: none.
    """
    measured, reference = getattr(step, 'measured', None), getattr(step, 'reference', None)
    if measured is None or reference is None:
        return {}
    (q, dq), (qd, dqd) = measured, reference
    law = step.law
    compensation = getattr(law, 'compensation', None)
    return joint_values(step.joint_names, (
        ('e1', 'rad', [float(a) - float(b) for a, b in zip(q, qd)]),
        ('e2', 'rad/s', [float(a) - float(b) for a, b in zip(dq, dqd)]),
        ('s', '', [float(v) for v in law.s]),
        ('tau', 'N m', step.last_command),
        ('a', 'N m', None if compensation is None else [float(v) for v in compensation])))
