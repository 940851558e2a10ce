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

from .errors import BagError, BagWriteError, SchemaError
from .metadata import METADATA_FILE, TopicInfo, write_metadata
from .reader import BagMessage, BagReader, ReadReport
from .repair import reindex, repair
from .schema import (default_qos, find_interface_file, normalize_type_name, qos_to_yaml,
                     resolve_schema, type_hash)
from .writer import BagWriter

__all__ = [
    'BagError', 'BagWriteError', 'SchemaError', 'BagWriter', 'BagReader', 'BagMessage',
    'TopicInfo',
    'ReadReport', 'resolve_schema', 'type_hash', 'find_interface_file', 'default_qos',
    'qos_to_yaml', 'reindex', 'repair', 'write_metadata', 'normalize_type_name',
    'METADATA_FILE',
]
