"""
ROS 2 interface schemas for bags (no rclpy).

Type names, ros2msg texts with their dependencies, RIHS01 type hashes, and offered QoS
profiles as rosbag2 writes them.
"""

import importlib.util
import json
import os
import re
import sys
from typing import Dict, List, Optional

import yaml

from .errors import SchemaError
from .limits import load_yaml, YAMLLimitError
from ..files import short_text

SEPARATOR = '=' * 80
# rmw's "infinite" duration as rosbag2 Jazzy writes it (RMW_DURATION_INFINITE).
INFINITE_SEC = 9223372036
INFINITE_NSEC = 854775807
PRIMITIVE_TYPES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'))
_TYPE_RE = re.compile(r'^([A-Za-z][A-Za-z0-9_]*)/(?:(msg|srv|action)/)?([A-Za-z][A-Za-z0-9_]*)$')


def normalize_type_name(type_name: str) -> str:
    """Return ``pkg/msg/Type`` for ``pkg/msg/Type`` or ``pkg/Type``; raise SchemaError."""
    match = _TYPE_RE.match(str(type_name).strip())
    if not match:
        raise SchemaError(
            f'message type {short_text(type_name)} is not of the form pkg/msg/Type')
    return f'{match.group(1)}/{match.group(2) or "msg"}/{match.group(3)}'


def _share_dirs(package: str) -> List[str]:
    """Return candidate ``share/<package>`` directories, most specific first."""
    prefixes = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    prefixes += [sys.prefix, sys.base_prefix]
    dirs = [os.path.join(p, 'share', package) for p in prefixes]
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.submodule_search_locations:
        # <prefix>/lib/pythonX.Y/site-packages/<package> -> <prefix>/share/<package>
        here = os.path.abspath(list(spec.submodule_search_locations)[0])
        for _ in range(5):
            here = os.path.dirname(here)
            dirs.append(os.path.join(here, 'share', package))
    seen = []
    for d in dirs:
        if d not in seen:
            seen.append(d)
    return seen


def find_interface_file(type_name: str, extension: str = '.msg') -> str:
    """
    Return the path of the interface file (``.msg`` or ``.json``) of a type.

    Looks under ``share/<pkg>/msg/`` of every AMENT_PREFIX_PATH entry, of this Python's
    prefix and of the prefix the package's Python module is installed in.
    Raises SchemaError naming the places searched if there is none.
    """
    full = normalize_type_name(type_name)
    package, namespace, name = full.split('/')
    tried = []
    for share in _share_dirs(package):
        path = os.path.join(share, namespace, name + extension)
        if os.path.isfile(path):
            return path
        tried.append(path)
    raise SchemaError(
        f'unknown message type {short_text(full)}: no {name}{extension} found (searched '
        f'{", ".join(tried[:4])}{" ..." if len(tried) > 4 else ""}); is the package installed '
        'and AMENT_PREFIX_PATH set?')


def _msg_dependencies(text: str, package: str) -> List[str]:
    """Return the non-primitive field types of a .msg text as ``pkg/Type``, sorted."""
    deps = set()
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) < 2:
            continue
        field_type = parts[0]
        if '=' in parts[1] or (len(parts) > 2 and parts[2].startswith('=')):
            continue  # a constant: always of a primitive type
        field_type = field_type.split('[', 1)[0].split('<=', 1)[0]
        if field_type in PRIMITIVE_TYPES:
            continue
        if field_type == 'Header':
            field_type = 'std_msgs/Header'
        if '/' not in field_type:
            field_type = f'{package}/{field_type}'
        deps.add(field_type)
    return sorted(deps)


def resolve_schema(type_name: str) -> str:
    """
    Return the ros2msg schema text of a type with all its dependencies.

    The text is the type's .msg file, then for every dependency (depth first, each once) a
    line of 80 ``=``, a line ``MSG: pkg/Type`` (the name as the .msg files write it, which is
    what rosbag2's MCAP plugin writes) and that type's .msg text.
    Raises SchemaError with the missing type if any definition cannot be found.
    """
    root = normalize_type_name(type_name)
    seen = set()

    def load(full_name: str, depth: int) -> str:
        if depth > 50:
            raise SchemaError(f'type {short_text(root)}: dependencies nest deeper than 50 levels')
        try:
            path = find_interface_file(full_name, '.msg')
        except SchemaError as err:
            if full_name == root:
                raise
            raise SchemaError(
                f'type {short_text(root)} depends on {short_text(full_name)}, which cannot be '
                f'resolved: {err}') from None
        with open(path, encoding='utf-8') as handle:
            text = handle.read()
        package = full_name.split('/')[0]
        result = text
        for dep in _msg_dependencies(text, package):
            dep_full = normalize_type_name(dep)
            if dep_full in seen:
                continue
            seen.add(dep_full)
            if not result.endswith('\n'):
                result += '\n'
            result += f'{SEPARATOR}\nMSG: {dep}\n' + load(dep_full, depth + 1)
        return result

    seen.add(root)
    return load(root, 0)


def type_hash(type_name: str) -> str:
    """
    Return the type's ``RIHS01_...`` hash from its generated type description (.json).

    Returns '' when the description file is absent (rosbag2 also writes '' then).
    """
    full = normalize_type_name(type_name)
    try:
        path = find_interface_file(full, '.json')
    except SchemaError:
        return ''
    try:
        with open(path, encoding='utf-8') as handle:
            description = json.load(handle)
        for entry in description.get('type_hashes', []):
            if entry.get('type_name') == full:
                return str(entry.get('hash_string', ''))
    except (OSError, ValueError, AttributeError):
        pass
    return ''


# --------------------------------------------------------------------------------------------
# QoS profiles as rosbag2 (metadata version 9) serialises them
# --------------------------------------------------------------------------------------------

def default_qos(reliability: str = 'reliable', durability: str = 'volatile',
                depth: int = 10, history: str = 'keep_last') -> Dict:
    """Return one offered QoS profile dict in rosbag2 v9 form (policy names as strings)."""
    infinite = {'sec': INFINITE_SEC, 'nsec': INFINITE_NSEC}
    return {
        'history': history, 'depth': int(depth), 'reliability': reliability,
        'durability': durability, 'deadline': dict(infinite), 'lifespan': dict(infinite),
        'liveliness': 'automatic', 'liveliness_lease_duration': dict(infinite),
        'avoid_ros_namespace_conventions': False,
    }


def qos_to_yaml(profiles: Optional[List[Dict]]) -> str:
    """Return the YAML text of a list of offered QoS profiles ('' for none)."""
    if not profiles:
        return ''
    return yaml.safe_dump(list(profiles), default_flow_style=False, sort_keys=False)


# rmw enum values, as bags before metadata version 9 (Humble, Iron) store the policies.
_POLICY_NAMES = {
    'history': {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'},
    'reliability': {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown',
                    4: 'best_available'},
    'durability': {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
                   4: 'best_available'},
    'liveliness': {0: 'system_default', 1: 'automatic', 3: 'manual_by_topic', 4: 'unknown',
                   5: 'best_available'},
}


def parse_qos(value) -> List[Dict]:
    """
    Return a list of QoS dicts from channel metadata or metadata.yaml (str or list).

    Policies stored as rmw enum integers (metadata version < 9) become the v9 names.
    """
    if not value:
        return []
    if isinstance(value, str):
        try:
            value = load_yaml(value)
        except YAMLLimitError:
            return []
    if not isinstance(value, list):
        return []
    result = []
    for item in value:
        if not isinstance(item, dict):
            continue
        item = dict(item)
        for key, names in _POLICY_NAMES.items():
            if isinstance(item.get(key), int) and not isinstance(item.get(key), bool):
                item[key] = names.get(item[key], 'unknown')
        result.append(item)
    return result
