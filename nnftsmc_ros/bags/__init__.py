"""
rosbag2-compatible MCAP bags (no rclpy).

A bag is a directory holding ``metadata.yaml`` (``rosbag2_bagfile_information``, version 9,
``storage_identifier: mcap``) and one or more ``<dir>_<i>.mcap`` files, laid out as the
rosbag2 MCAP storage plugin of ROS 2 Jazzy writes them: profile ``ros2``, one ``ros2msg``
schema per type (the type's .msg text followed by its dependencies), one ``cdr`` channel per
topic with the metadata ``offered_qos_profiles`` and ``topic_type_hash``, chunked and
compressed data, and a ``rosbag2`` metadata record (key ``serialized_metadata``) at close.

All times are integer nanoseconds (log time = receive time, publish time = send time), all
sizes bytes, all durations given as float arguments seconds.

Modules: ``schema`` (type names, ros2msg texts, type hashes, QoS), ``metadata``
(metadata.yaml), ``writer``, ``reader`` (tolerant), ``repair`` (reindex, repair),
``dataset`` (bags as learning data).
"""

import importlib
import sys
import types

#: Where each public name lives: a name is imported from its module when first asked for
#: (PEP 562), so a node that needs only ``schema`` (every node, through ``ros.messages``)
#: does not load the reader, writer and repair (mcap) it never uses.
_MODULE_OF = {
    'BagError': 'errors', 'BagWriteError': 'errors', 'SchemaError': 'errors',
    'METADATA_FILE': 'metadata', 'TopicInfo': 'metadata', 'write_metadata': 'metadata',
    'BagMessage': 'reader', 'BagReader': 'reader', 'ReadReport': 'reader',
    'reindex': 'repair', 'repair': 'repair',
    'default_qos': 'schema', 'find_interface_file': 'schema', 'normalize_type_name': 'schema',
    'qos_to_yaml': 'schema', 'resolve_schema': 'schema', 'type_hash': 'schema',
    'BagWriter': 'writer',
}

__all__ = sorted(_MODULE_OF)


def __getattr__(name):
    """Return the public ``name`` from its module (imported on first use), as a PEP 562 hook."""
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    value = getattr(importlib.import_module(f'.{module}', __name__), name)
    globals()[name] = value
    return value


def __dir__():
    """List the module's names and the lazy public ones."""
    return sorted(set(globals()) | set(_MODULE_OF))


class _Package(types.ModuleType):
    """This package: ``bags.repair`` stays the function when its module ``repair`` loads."""

    def __setattr__(self, name, value):
        """Bind a submodule named as one of its public names (the import system) to that name."""
        if isinstance(value, types.ModuleType) and _MODULE_OF.get(name) == name:
            value = getattr(value, name)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
