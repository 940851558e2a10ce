"""rosbag2 ``metadata.yaml`` (version 9): the topic list and the bag information."""

import os
from typing import Dict, List, NamedTuple, Optional, Tuple

import yaml

from .errors import BagError

METADATA_FILE = 'metadata.yaml'
METADATA_VERSION = 9


class TopicInfo(NamedTuple):
    """One topic of a bag: name, type, format, offered QoS (list of dicts), hash, count."""

    name: str
    msgtype: str
    serialization_format: str
    offered_qos_profiles: List[Dict]
    type_description_hash: str
    message_count: int


def _topic_entry(info: TopicInfo) -> Dict:
    return {
        'topic_metadata': {
            'name': info.name,
            'type': info.msgtype,
            'serialization_format': info.serialization_format,
            'offered_qos_profiles': list(info.offered_qos_profiles),
            'type_description_hash': info.type_description_hash,
        },
        'message_count': int(info.message_count),
    }


def bag_information(topics: List[TopicInfo], files: List[Dict], compression: str,
                    ros_distro: str, custom_data: Optional[Dict[str, str]]) -> Dict:
    """Return the ``rosbag2_bagfile_information`` mapping (version 9)."""
    starts = [f['starting_time']['nanoseconds_since_epoch'] for f in files
              if f['message_count']]
    ends = [f['starting_time']['nanoseconds_since_epoch'] + f['duration']['nanoseconds']
            for f in files if f['message_count']]
    start = min(starts) if starts else 0
    return {
        'version': METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': (max(ends) - start) if ends else 0},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': sum(int(f['message_count']) for f in files),
        'topics_with_message_count': [_topic_entry(t) for t in topics],
        # Chunk compression lives inside the MCAP files; rosbag2 then leaves these empty.
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [f['path'] for f in files],
        'files': files,
        'custom_data': dict(custom_data or {}),
        'ros_distro': ros_distro,
    }


class _NoAliasDumper(yaml.SafeDumper):
    """A safe dumper that writes a repeated object in full, never as an anchor and alias."""

    def ignore_aliases(self, data):  # noqa: D102 - PyYAML's hook
        return True


def dump_yaml(data, stream=None):
    """
    Return (or write to ``stream``) ``data`` as block YAML in insertion order, without aliases.

    The bag's readers refuse YAML aliases (:mod:`.limits`), and repeated QoS dictionaries
    (the same ``deadline`` for every topic) would otherwise be written as ``&id001`` /
    ``*id001``: a bag written here must read back here, and in readers without alias support.
    """
    return yaml.dump(data, stream, Dumper=_NoAliasDumper, default_flow_style=False,
                     sort_keys=False)


def write_metadata(bag_dir: str, information: Dict) -> str:
    """Write ``metadata.yaml`` atomically (temp file + rename); return its path."""
    path = os.path.join(bag_dir, METADATA_FILE)
    tmp = path + '.tmp'
    try:
        with open(tmp, 'w', encoding='utf-8') as handle:
            dump_yaml({'rosbag2_bagfile_information': information}, handle)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except OSError:
        try:
            os.remove(tmp)
        except OSError:
            pass
        raise
    return path


class MetadataError(BagError):
    """A ``metadata.yaml`` is not a rosbag2 bag information mapping."""


def _int_at(mapping, key, inner):
    value = mapping.get(key)
    if isinstance(value, dict) and isinstance(value.get(inner), int) and not isinstance(
            value.get(inner), bool):
        return value[inner]
    return None


def check_information(raw) -> Tuple[Dict, List[str]]:
    """
    Check a parsed ``metadata.yaml``; return (usable information, problems found).

    Raises MetadataError when it is not a ``rosbag2_bagfile_information`` mapping at all.
    Entries of the wrong shape are dropped (each named in the problems), so that a reader
    falls back to what the .mcap files say: a topic entry without a name and a type, a file
    path that is not a string, times and counts that are not integers.
    """
    if not isinstance(raw, dict) or not isinstance(
            raw.get('rosbag2_bagfile_information'), dict):
        raise MetadataError('no rosbag2_bagfile_information mapping')
    info = dict(raw['rosbag2_bagfile_information'])
    problems = []
    paths = info.get('relative_file_paths', [])
    if not isinstance(paths, list) or not all(isinstance(p, str) for p in paths):
        problems.append('relative_file_paths is not a list of strings; ignored')
        info['relative_file_paths'] = []
    topics = info.get('topics_with_message_count')
    if topics is not None:
        good = []
        for item in topics if isinstance(topics, list) else []:
            meta = item.get('topic_metadata') if isinstance(item, dict) else None
            if (isinstance(meta, dict) and isinstance(meta.get('name'), str)
                    and isinstance(meta.get('type'), str)):
                good.append(item)
        if not isinstance(topics, list) or len(good) != len(topics):
            problems.append('topics_with_message_count has malformed entries; the topics '
                            'are read from the .mcap files')
            info['topics_with_message_count'] = None
    start = _int_at(info, 'starting_time', 'nanoseconds_since_epoch')
    count = info.get('message_count')
    if start is None or not isinstance(count, int) or isinstance(count, bool):
        if 'starting_time' in info or 'message_count' in info:
            problems.append('starting_time / message_count malformed; read from the files')
        info.pop('starting_time', None)
        info.pop('message_count', None)
    if info.get('custom_data') is None:  # rosbags writes ``custom_data: null``
        info['custom_data'] = {}
    elif not isinstance(info['custom_data'], dict):
        problems.append('custom_data is not a mapping; ignored')
        info['custom_data'] = {}
    if 'ros_distro' in info and not isinstance(info['ros_distro'], str):
        info.pop('ros_distro')
    return info, problems


def bag_file_paths(bag_dir: str, information: Dict) -> Tuple[List[str], List[str]]:
    """
    Return (paths inside ``bag_dir``, entries that leave it) of ``relative_file_paths``.

    An entry that is absolute or climbs out with ``..`` (or a link) is never opened.
    """
    root = os.path.realpath(bag_dir)
    inside, outside = [], []
    for entry in information.get('relative_file_paths') or []:
        path = os.path.realpath(os.path.join(root, entry))
        if os.path.isabs(entry) or os.path.commonpath([root, path]) != root:
            outside.append(entry)
        else:
            inside.append(path)
    return inside, outside
