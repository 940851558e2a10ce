"""rosbag2 ``metadata.yaml`` (version 9): the topic list and the bag information."""

import os
from typing import Dict, List, NamedTuple, Optional

import yaml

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


def write_metadata(bag_dir: str, information: Dict) -> str:
    """Write ``metadata.yaml`` atomically (temp file + rename); return its path."""
    path = os.path.join(bag_dir, METADATA_FILE)
    tmp = path + '.tmp'
    with open(tmp, 'w', encoding='utf-8') as handle:
        yaml.safe_dump({'rosbag2_bagfile_information': information}, handle,
                       default_flow_style=False, sort_keys=False)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)
    return path
