"""
Conversions between ROS messages and the core's arrays (no node state).

Sim time is kept as an integer tick index k; the stamp of sample k is exactly
``k * dt_ns`` nanoseconds with ``dt_ns = round(dt * 1e9)``, and a receiver recovers k by
rounding ``stamp_ns / dt_ns``.  Both nodes then compute t_k = k * dt from the same float dt,
as the headless loop does, so lockstep over DDS reproduces it bit for bit.
"""

import importlib

import numpy as np
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from ..bags import normalize_type_name, SchemaError


def dt_to_ns(dt):
    """Return the tick period dt (s) as whole nanoseconds (at least 1)."""
    return max(1, int(round(dt * 1e9)))


def tick_to_stamp(k, dt_ns, stamp):
    """Write the stamp of tick k (``k * dt_ns`` ns) into a builtin_interfaces/Time in place."""
    t_ns = k * dt_ns
    stamp.sec = t_ns // 1_000_000_000
    stamp.nanosec = t_ns % 1_000_000_000


def stamp_to_tick(stamp, dt_ns):
    """Return the tick index k nearest to a builtin_interfaces/Time."""
    return ns_to_tick(stamp.sec * 1_000_000_000 + stamp.nanosec, dt_ns)


def ns_to_tick(t_ns, dt_ns):
    """Return the tick index k nearest to ``t_ns`` ns (a stamp already read as nanoseconds)."""
    return (t_ns + dt_ns // 2) // dt_ns


def weights_to_msg(weights, msg=None, key=None, trainer_id='trainer', epoch=0):
    """
    Return (or fill) a Float64MultiArray carrying :class:`ActorWeights`.

    With a ``key`` the layout ends with the auth dim of
    :func:`nnftsmc_ros.learning.weights_auth.sign_layout` (HMAC-SHA256 over the vector, its
    layout, ``trainer_id`` and ``epoch``); without one the weights go unsigned.
    """
    msg = msg or Float64MultiArray()
    data, dims = weights.to_flat()
    if key is not None:
        from ..learning.weights_auth import sign_layout
        dims = sign_layout(key, data, dims, trainer_id, epoch)
    msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=stride)
                      for label, size, stride in dims]
    msg.layout.data_offset = 0
    msg.data = data.tolist()
    return msg


def msg_to_flat(msg):
    """Return (data, dims) of a Float64MultiArray for the core's validators."""
    dims = [(d.label, d.size, d.stride) for d in msg.layout.dim]
    return np.asarray(msg.data, dtype=np.float64), dims


def import_message_class(type_name: str):
    """
    Return the Python message class of ``pkg/msg/Type`` (or ``pkg/Type``).

    Raises ImportError with a clear message when the package or the type is missing.
    """
    try:
        full = normalize_type_name(type_name)
    except SchemaError as err:
        raise ImportError(str(err)) from None
    package, namespace, name = full.split('/')
    try:
        module = importlib.import_module(f'{package}.{namespace}')
    except ImportError as err:
        raise ImportError(f'message package {package!r} of {full} is not importable: '
                          f'{err}') from None
    try:
        cls = getattr(module, name)
    except AttributeError:
        raise ImportError(f'{package}.{namespace} has no message type {name!r}') from None
    if not hasattr(cls, 'get_fields_and_field_types'):
        raise ImportError(f'{full} is not a ROS message class')
    return cls


def string_list(value) -> list:
    """Return a string-array parameter value as a list of non-empty strings."""
    if value is None:
        return []
    if isinstance(value, str):
        value = [value]
    return [str(v) for v in value if str(v).strip()]
