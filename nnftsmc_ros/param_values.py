"""
Parameter values from outside the node: cut long texts, file paths, ``-p`` overrides (no rclpy).

What every node does with a value a peer or a command line hands it, before its own schema:

- :func:`cut` bounds a text echoed in a reply or a log line (:data:`MAX_ECHO` characters,
  then ``...``), so a 1 MB value is not sent back whole;
- :func:`check_regular_file` refuses a file parameter naming anything but a regular file
  (a FIFO such as ``/dev/stdin``, a device, a directory): reading one blocks or never ends;
- :func:`check_overrides` checks the ``-p name:=value`` overrides of a ``--ros-args``
  section as rcl will parse them (YAML), so a malformed one ends the program with one line
  before ``rclpy.init`` prints its own error and a traceback.
"""

import os
import stat

import yaml

from .files import file_kind

#: Characters of a value or reason echoed in a reply or a log line; longer ones are cut.
MAX_ECHO = 200


def cut(text, limit=MAX_ECHO):
    """Return ``str(text)`` on one line (whitespace runs as one space), cut to ``limit``."""
    text = ' '.join(str(text).split())
    return text if len(text) <= limit else text[:max(0, limit - 3)] + '...'


def short_repr(value, limit=80):
    """Return ``repr(value)`` cut to ``limit`` characters (see :func:`cut`)."""
    try:
        text = repr(value)
    except (ValueError, RecursionError):  # e.g. an int of more digits than repr allows
        text = f'<{type(value).__name__}>'
    return text if len(text) <= limit else text[:max(0, limit - 3)] + '...'


def check_regular_file(name, path, folder_ok=False):
    """
    Return ``path`` unless it names something that exists and is not a regular file.

    ``folder_ok``: a directory passes too (a bag is a folder or an ``.mcap`` file).
    ValueError names the parameter and what the path is (``/dev/stdin``: a FIFO or a
    character device, never read: ``np.load`` or a YAML reader would wait on it forever; a
    FIFO to write into blocks until a reader comes).  Symlinks are followed; ``os.stat``
    never blocks on a FIFO.  An empty path, or one that does not exist (yet), passes: the
    reader says it is missing, a writer creates it.
    """
    if not path:
        return path
    try:
        mode = os.stat(path).st_mode
    except (OSError, ValueError):  # missing, unreadable, a NUL byte: the reader says so
        return path
    if not (stat.S_ISREG(mode) or (folder_ok and stat.S_ISDIR(mode))):
        raise ValueError(f'{name}: {short_repr(path)} is {file_kind(mode)}, not a regular file')
    return path


def ros_args_overrides(argv):
    """
    Return the ``(flag, text)`` of every ``-p`` / ``--param`` override in ``argv``'s ROS args.

    Only what is inside ``--ros-args`` ... (``--`` or the next ``--ros-args`` ends a section).
    A flag without a value gives ``(flag, None)``.
    """
    found, inside, items = [], False, list(argv or [])
    i = 0
    while i < len(items):
        arg = items[i]
        if arg == '--ros-args':
            inside = True
        elif arg == '--':
            inside = False
        elif inside and arg in ('-p', '--param'):
            found.append((arg, items[i + 1] if i + 1 < len(items) else None))
            i += 1
        i += 1
    return found


def check_overrides(argv):
    """
    Return None if every ``-p name:=value`` of ``argv`` parses, else the one-line reason.

    rcl parses the value as YAML (as a params file's); a value it cannot parse (``[1,``, an
    unclosed quote), a missing ``:=`` or a missing value after ``-p`` are named here.
    """
    for flag, text in ros_args_overrides(argv):
        if text is None:
            return f'{flag} needs name:=value'
        name, sep, value = text.partition(':=')
        if not sep or not name.strip():
            return f'bad parameter override {short_repr(text)}: expected name:=value'
        try:
            parsed = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            problem = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
            return (f'bad parameter override {short_repr(text)}: the value is not valid '
                    f'YAML ({problem})')
        problem = _override_problem(parsed)
        if problem:
            return f'bad parameter override {short_repr(text)}: {problem}'
    return None


def override_value(text):
    """
    Return the value of a ``-p name:=TEXT`` override as rcl reads it (YAML, then numbers).

    As YAML (``true`` a bool, ``[1, 2]`` a list), and an unquoted scalar that YAML 1.1 leaves
    as text but rcl reads as a number (``1e6``, ``.5e-3``) as that number.  Raises
    yaml.YAMLError for text that is not YAML.
    """
    value = yaml.safe_load(text)
    if isinstance(value, list):
        return [_number_or_text(v) for v in value]
    if isinstance(value, str) and not text.strip().startswith(('"', "'")):
        return _number_or_text(value)
    return value


def _number_or_text(value):
    if not isinstance(value, str):
        return value
    for kind in (int, float):
        try:
            return kind(value)
        except ValueError:
            pass
    return value


def _override_problem(value):
    """Say why rcl refuses a parsed override value (a mapping, a mixed list), else ''."""
    if isinstance(value, dict):
        return 'a mapping is not a parameter value (a number, a string, a bool or a list)'
    if isinstance(value, list):
        kinds = {type(v).__name__ for v in value if not isinstance(v, (list, dict))}
        if any(isinstance(v, dict) for v in value) or len(kinds) > 1:
            return ('a list must hold values of one type (all integers, all floats such as '
                    '1.0, all strings or all bools)')
    return ''
