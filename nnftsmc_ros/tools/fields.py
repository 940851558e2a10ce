"""
Field paths into messages: parse ``a.b[2]``, extract values, list fields, format as YAML.

Pure Python (no rclpy): works on any object whose fields are attributes, i.e. ROS 2 message
instances (``get_fields_and_field_types()`` / ``__slots__``), plain objects, mappings,
sequences, ``array.array`` and numpy arrays.  Used by the ``echo`` and ``plot`` tools.

Path syntax: field names separated by ``.`` (or ``/``), each optionally followed by one or
more ``[INDEX]`` (negative indices count from the end), e.g. ``position[0]``,
``header.stamp.sec``, ``data[-1]``, ``layout.dim[0].size``.  The empty path selects the
whole message.
"""

import math
import re
from typing import Iterable, List, Optional, Sequence, Tuple, Union

__all__ = [
    'FieldError', 'parse_path', 'format_path', 'field_names', 'extract', 'to_plain',
    'to_yaml', 'split_topic_field', 'numeric_values', 'stamp_seconds',
]

PathToken = Union[str, int]
_NAME_RE = re.compile(r'[A-Za-z_][A-Za-z0-9_]*')
_INDEX_RE = re.compile(r'\[\s*(-?\d+)\s*\]')


class FieldError(ValueError):
    """A field path is malformed or does not match the message (the message says why)."""


def parse_path(text: str) -> List[PathToken]:
    """
    Return the tokens of a field path: field names (str) and indices (int).

    ``'header.stamp.sec'`` -> ``['header', 'stamp', 'sec']``,
    ``'position[0]'`` -> ``['position', 0]``, ``'/a/b[1][2]'`` -> ``['a', 'b', 1, 2]``.
    Raises FieldError naming the position of a syntax error.
    """
    text = '' if text is None else str(text).strip()
    tokens: List[PathToken] = []
    pos = 0
    size = len(text)
    expect_name = True
    while pos < size:
        char = text[pos]
        if char in './':
            if pos == 0 or not expect_name:
                pos += 1
                expect_name = True
                continue
            raise FieldError(f'field path {text!r}: empty field name at position {pos}')
        if char == '[':
            match = _INDEX_RE.match(text, pos)
            if not match:
                raise FieldError(
                    f'field path {text!r}: bad index at position {pos} (expected [N])')
            if not tokens:
                raise FieldError(f'field path {text!r}: an index needs a field before it')
            tokens.append(int(match.group(1)))
            pos = match.end()
            expect_name = False
            continue
        if not expect_name:
            raise FieldError(
                f'field path {text!r}: unexpected {char!r} at position {pos} '
                '(expected ".", "/" or "[")')
        match = _NAME_RE.match(text, pos)
        if not match:
            raise FieldError(f'field path {text!r}: unexpected {char!r} at position {pos}')
        tokens.append(match.group(0))
        pos = match.end()
        expect_name = False
    if tokens and expect_name and text and text[-1] in './' and size > 1:
        raise FieldError(f'field path {text!r}: ends with a separator')
    return tokens


def format_path(tokens: Sequence[PathToken]) -> str:
    """Return the text of a token list, e.g. ``['position', 0]`` -> ``'position[0]'``."""
    out = ''
    for token in tokens:
        if isinstance(token, int):
            out += f'[{token}]'
        else:
            out += ('.' if out else '') + token
    return out


def _is_sequence(value) -> bool:
    if isinstance(value, (str, bytes, bytearray)):
        return False
    if hasattr(value, 'tolist') and hasattr(value, 'shape'):  # numpy array or scalar
        return getattr(value, 'ndim', 0) > 0
    return isinstance(value, (list, tuple)) or (
        hasattr(value, 'typecode') and hasattr(value, '__len__'))  # array.array


def field_names(obj) -> List[str]:
    """
    Return the field names of a message-like object, in declaration order.

    ROS messages: ``get_fields_and_field_types()``; else ``__slots__`` (leading ``_``
    stripped, as rosidl's generated classes store ``_position`` behind ``position``);
    mappings: their keys; other objects: their public attributes.  Scalars have none.
    """
    getter = getattr(type(obj), 'get_fields_and_field_types', None)
    if callable(getter):
        return list(getter().keys())
    if isinstance(obj, dict):
        return [str(k) for k in obj.keys()]
    if obj is None or isinstance(obj, (bool, int, float, complex, str, bytes, bytearray)) \
            or _is_sequence(obj):
        return []
    slots = []
    for klass in type(obj).__mro__:
        names = getattr(klass, '__slots__', ())
        if isinstance(names, str):
            names = (names,)
        for name in names:
            name = name[1:] if name.startswith('_') and not name.startswith('__') else name
            if name and not name.startswith('_') and name not in slots:
                slots.append(name)
    if slots:
        return slots
    attributes = getattr(obj, '__dict__', None)
    if isinstance(attributes, dict):
        return [k for k in attributes if not k.startswith('_')]
    return []


def _get_field(obj, name: str, done: str):
    names = field_names(obj)
    if isinstance(obj, dict):
        if name in obj:
            return obj[name]
    elif name in names:
        return getattr(obj, name)
    where = f'{done!r}' if done else 'the message'
    if names:
        raise FieldError(f'{where} has no field {name!r}; available: {", ".join(names)}')
    kind = 'an array' if _is_sequence(obj) else f'a {type(obj).__name__}'
    raise FieldError(f'{where} is {kind} with no fields; cannot select {name!r}')


def _get_index(obj, index: int, done: str):
    if not _is_sequence(obj) and not isinstance(obj, (str, bytes, bytearray)):
        names = field_names(obj)
        hint = f'; its fields: {", ".join(names)}' if names else ''
        raise FieldError(f'{done!r} is not an array (it is a {type(obj).__name__}){hint}; '
                         f'cannot index it with [{index}]')
    length = len(obj)
    if not -length <= index < length:
        raise FieldError(f'index [{index}] out of range: {done!r} has {length} element(s)'
                         + (f' (valid: 0..{length - 1})' if length else ''))
    return obj[index]


def extract(obj, path: Union[str, Sequence[PathToken]]):
    """
    Return the value a field path selects in ``obj`` (``obj`` itself for the empty path).

    Raises FieldError with the available field names (or the array length) when the path
    does not match.
    """
    tokens = parse_path(path) if isinstance(path, str) else list(path)
    value = obj
    done: List[PathToken] = []
    for token in tokens:
        if isinstance(token, int):
            value = _get_index(value, token, format_path(done))
        else:
            value = _get_field(value, token, format_path(done))
        done.append(token)
    return value


def to_plain(value, no_arrays: bool = False, max_length: Optional[int] = None):
    """
    Return a value as plain Python data: dicts for messages, lists for arrays, scalars.

    ``no_arrays``: arrays become the text ``'<array type: N elements>'`` (like
    ``ros2 topic echo --no-arr``); ``max_length``: arrays and strings longer than it are
    cut with a trailing ``'...'``.
    """
    if value is None or isinstance(value, (bool, str)):
        if isinstance(value, str) and max_length is not None and len(value) > max_length:
            return value[:max_length] + '...'
        return value
    if isinstance(value, (bytes, bytearray)):
        return bytes(value)
    if _is_sequence(value):
        items = value.tolist() if hasattr(value, 'tolist') else list(value)
        if no_arrays:
            return f'<array type: {len(items)} elements>'
        cut = max_length is not None and len(items) > max_length
        if cut:
            items = items[:max_length]
        plain = [to_plain(v, no_arrays, max_length) for v in items]
        if cut:
            plain.append('...')
        return plain
    if hasattr(value, 'item') and hasattr(value, 'dtype'):  # numpy scalar
        return value.item()
    if isinstance(value, (int, float)):
        return value
    names = field_names(value)
    if not names and not isinstance(value, dict):
        return value
    return {name: to_plain(extract(value, [name]), no_arrays, max_length) for name in names}


def _scalar_text(value) -> str:
    if value is None:
        return 'null'
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return '.nan'
        if math.isinf(value):
            return '.inf' if value > 0 else '-.inf'
        return repr(value)
    if isinstance(value, bytes):
        return repr(value)
    text = str(value)
    return _quote(text)


_PLAIN_SAFE = re.compile(r'^[A-Za-z_/][A-Za-z0-9_ ./:+-]*$')
_YAML_WORDS = {'true', 'false', 'yes', 'no', 'on', 'off', 'null', 'y', 'n', '~'}


def _quote(text: str) -> str:
    """Return a string as YAML: plain when unambiguous, else single-quoted."""
    if text and _PLAIN_SAFE.match(text) and text.lower() not in _YAML_WORDS \
            and not text.endswith(' ') and ': ' not in text and ' #' not in text:
        return text
    if '\n' in text or any(ord(c) < 32 for c in text):
        return '"' + text.encode('unicode_escape').decode('ascii').replace('"', '\\"') + '"'
    return "'" + text.replace("'", "''") + "'"


def _yaml_lines(value, indent: str, out: List[str], flow: bool):
    """Append the YAML lines of a plain value (dict, list, scalar) at ``indent``."""
    if isinstance(value, dict):
        if not value:
            out.append(indent + '{}')
        for key, item in value.items():
            if isinstance(item, dict) and item and not flow:
                out.append(f'{indent}{key}:')
                _yaml_lines(item, indent + '  ', out, flow)
            elif isinstance(item, list) and item and not flow:
                out.append(f'{indent}{key}:')
                _yaml_list(item, indent, out, flow)
            else:
                out.append(f'{indent}{key}: {_inline(item)}')
    elif isinstance(value, list):
        if value:
            _yaml_list(value, indent, out, flow)
        else:
            out.append(indent + '[]')
    else:
        out.append(indent + _scalar_text(value))


def _yaml_list(items: list, indent: str, out: List[str], flow: bool):
    # As ros2 topic echo (PyYAML block style): list items at the key's indentation.
    for item in items:
        if isinstance(item, dict) and item:
            sub: List[str] = []
            _yaml_lines(item, indent + '  ', sub, flow)
            sub[0] = indent + '- ' + sub[0][len(indent) + 2:]
            out.extend(sub)
        elif isinstance(item, list) and item:
            out.append(indent + '- ' + _inline(item))
        else:
            out.append(f'{indent}- {_inline(item)}')


def _inline(value) -> str:
    """Return a value in YAML flow style (one line)."""
    if isinstance(value, dict):
        return '{' + ', '.join(f'{k}: {_inline(v)}' for k, v in value.items()) + '}'
    if isinstance(value, list):
        return '[' + ', '.join(_inline(v) for v in value) + ']'
    return _scalar_text(value)


def to_yaml(value, no_arrays: bool = False, max_length: Optional[int] = None,
            flow: bool = False) -> str:
    """
    Return a message (or any field of one) as YAML text, laid out like ``ros2 topic echo``.

    Nested messages are indented mappings, arrays block lists (``- x``, empty ``[]``);
    ``flow``: nested values on one line each.  A scalar gives its bare value.
    """
    plain = to_plain(value, no_arrays, max_length)
    if not isinstance(plain, (dict, list)):
        return _scalar_text(plain)
    out: List[str] = []
    if flow:
        return _inline(plain)
    _yaml_lines(plain, '', out, flow)
    return '\n'.join(out)


def split_topic_field(spec: str, topics: Iterable[str]) -> Tuple[str, str]:
    """
    Split ``/topic/name/field.path[i]`` into (topic, field path) given the known topics.

    The longest known topic that ``spec`` starts with (followed by ``/``, ``.``, ``[`` or
    nothing) wins, so ``/controller/state/data[0]`` gives ``('/controller/state',
    'data[0]')`` when ``/controller/state`` exists.  Raises FieldError listing the known
    topics when none matches.
    """
    spec = str(spec).strip()
    if not spec.startswith('/'):
        spec = '/' + spec
    known = sorted(set(topics), key=len, reverse=True)
    for topic in known:
        name = topic.rstrip('/')
        if spec == name:
            return name, ''
        if spec.startswith(name) and spec[len(name)] in '/.[':
            return name, spec[len(name):].lstrip('/.')
    listed = ', '.join(sorted(set(topics))) or 'none'
    raise FieldError(f'{spec!r} does not start with a known topic; topics: {listed}')


def numeric_values(value, label: str) -> List[Tuple[str, float]]:
    """
    Return (label, float) pairs for a numeric value or an array of numbers.

    A scalar gives one pair labelled ``label``; an array one pair per element labelled
    ``label[i]``; bools count as 0/1.  Raises FieldError for anything else (a message, a
    string), naming its fields when it has some.
    """
    plain = value.tolist() if hasattr(value, 'tolist') else value
    if isinstance(plain, (bool, int, float)):
        return [(label, float(plain))]
    if _is_sequence(value) or isinstance(plain, list):
        items = list(plain)
        if all(isinstance(v, (bool, int, float)) for v in items):
            return [(f'{label}[{i}]', float(v)) for i, v in enumerate(items)]
        kinds = sorted({type(v).__name__ for v in items if not isinstance(
            v, (bool, int, float))})
        raise FieldError(f'{label!r} is an array of {", ".join(kinds)}, not of numbers')
    names = field_names(value)
    if names:
        raise FieldError(f'{label!r} is a message, not a number; choose one of its fields: '
                         f'{", ".join(names)}')
    raise FieldError(f'{label!r} is a {type(value).__name__}, not a number')


def stamp_seconds(msg) -> Optional[float]:
    """Return ``msg.header.stamp`` in seconds, or None when the message has no header."""
    if 'header' not in field_names(msg):
        return None
    header = getattr(msg, 'header', None)
    stamp = getattr(header, 'stamp', None)
    if stamp is None or not hasattr(stamp, 'sec'):
        return None
    return float(stamp.sec) + float(getattr(stamp, 'nanosec', 0)) * 1e-9
