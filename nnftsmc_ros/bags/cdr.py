"""
Column decoding of the learning data's two message types from CDR (numpy only, no rclpy).

``sensor_msgs/msg/JointState`` and ``std_msgs/msg/Float64MultiArray`` as the rosbag2 bags
hold them (CDR, XCDR1 plain, little- or big-endian: a 4-byte encapsulation header, then
every primitive aligned to its size from the header's end).  :func:`joint_states` and
:func:`float_arrays` decode a whole block of messages (one chunk's messages of one topic) at
once: the messages of one byte length whose bytes outside the values (the encapsulation,
string and sequence lengths, the names, the padding) equal those of a first message parsed
in full are read as columns of one ``uint8`` matrix; the others are parsed one by one.  A
message that does not parse (a length past its end, a non-UTF-8 name, an unknown
encapsulation) is bad, counted by the caller, never an exception.

Why not the generic decoder (``mcap_ros2``'s, as the bag tools use): it costs about 60 us
per message here and builds a Python object per message; these take about 1 us per
message in the column path and 5 us in the one-by-one path (measured on the 10 MB crafted
file of ``doc/bags.md``), which is what keeps the training path of issue 24 within 30 s.
"""

import struct

import numpy as np

#: Encapsulation kinds: CDR_BE, CDR_LE (plain CDR, the only ones rosbag2 writes here).
_ENCAPSULATION = {b'\x00\x00': '>', b'\x00\x01': '<'}
#: Parsed layouts kept per block before the rest of a length group is parsed one by one.
MAX_TEMPLATES = 4
#: Most joint names of a JointState (more is not an arm: the message is bad).
MAX_NAMES = 256


class CdrError(ValueError):
    """A message that does not parse as the expected type (one line)."""


def _u32(data, pos, end, order):
    if pos + 4 > end:
        raise CdrError(f'cut at byte {pos}')
    return struct.unpack_from(order + 'I', data, pos)[0]


def _align(pos, size):
    """Return pos aligned to ``size`` from the end of the encapsulation header (byte 4)."""
    return pos + (-(pos - 4)) % size


def _string(data, pos, end, order):
    """Return (bytes without the NUL, position after) of a CDR string."""
    pos = _align(pos, 4)
    length = _u32(data, pos, end, order)
    pos += 4
    if length > end - pos:
        raise CdrError(f'string of {length} bytes past the end')
    return bytes(data[pos:pos + max(0, length - 1)]), pos + length


def _doubles(data, pos, end, order):
    """Return (offset, count, position after) of a CDR sequence of float64."""
    pos = _align(pos, 4)
    count = _u32(data, pos, end, order)
    pos += 4
    if count:
        pos = _align(pos, 8)
    if count > (end - pos) // 8:
        raise CdrError(f'sequence of {count} doubles past the end')
    return pos, count, pos + 8 * count


def _header(data):
    end = len(data)
    if end < 4 or bytes(data[:2]) not in _ENCAPSULATION:
        raise CdrError('not plain CDR (encapsulation header)')
    return _ENCAPSULATION[bytes(data[:2])], end


def parse_joint_state(data):
    """
    Return the layout of one JointState: (order, sec, nanosec, names, sequences).

    ``names``: tuple of str; ``sequences``: ((offset, count) of position, velocity, effort).
    Raises :class:`CdrError`.
    """
    order, end = _header(data)
    if end < 16:
        raise CdrError('cut in the header')
    sec, nanosec = struct.unpack_from(order + 'iI', data, 4)
    _, pos = _string(data, 12, end, order)
    pos = _align(pos, 4)
    count = _u32(data, pos, end, order)
    pos += 4
    if count > min(MAX_NAMES, (end - pos) // 4):
        raise CdrError(f'{count} names (at most {MAX_NAMES}, within the message)')
    names = []
    for _ in range(count):
        raw, pos = _string(data, pos, end, order)
        try:
            names.append(raw.decode('utf-8'))
        except UnicodeDecodeError:
            raise CdrError('a joint name is not UTF-8') from None
    seqs = []
    for _ in range(3):
        offset, n, pos = _doubles(data, pos, end, order)
        seqs.append((offset, n))
    return order, sec, nanosec, tuple(names), tuple(seqs)


def parse_float_array(data):
    """
    Return the layout of one Float64MultiArray: (order, dims, data_offset, (offset, count)).

    ``dims``: [(label, size, stride)].  Raises :class:`CdrError`.
    """
    order, end = _header(data)
    pos = 4
    count = _u32(data, pos, end, order)
    pos += 4
    if count > min(MAX_NAMES, (end - pos) // 12):
        raise CdrError(f'{count} dimensions (at most {MAX_NAMES}, within the message)')
    dims = []
    for _ in range(count):
        raw, pos = _string(data, pos, end, order)
        pos = _align(pos, 4)
        if pos + 8 > end:
            raise CdrError('cut in a dimension')
        size, stride = struct.unpack_from(order + 'II', data, pos)
        pos += 8
        dims.append((raw.decode('utf-8', errors='replace'), size, stride))
    pos = _align(pos, 4)
    data_offset = _u32(data, pos, end, order)
    offset, n, _ = _doubles(data, pos + 4, end, order)
    return order, dims, data_offset, (offset, n)


def _values(data, order, offset, count):
    return np.frombuffer(data, dtype=order + 'f8', count=count, offset=offset)


def _rows(raw, starts, length):
    """Return the (m, length) uint8 matrix of the messages starting at ``starts``."""
    joined = b''.join(raw[s:s + length] for s in starts.tolist())
    return np.frombuffer(joined, dtype=np.uint8).reshape(starts.size, length)


def _column(matrix, order, offset, count):
    if count == 0:
        return np.zeros((matrix.shape[0], 0))
    block = np.ascontiguousarray(matrix[:, offset:offset + 8 * count])
    return block.view(order + 'f8').astype(np.float64).reshape(-1, count)


def _groups(starts, ends):
    """Yield (length, indices) of the messages of each byte length."""
    lengths = ends - starts
    for length in np.unique(lengths):
        yield int(length), np.flatnonzero(lengths == length)


class _Template:
    """The parsed layout of one message and the mask of its bytes that are not values."""

    def __init__(self, row, values):
        self.row = row
        self.fixed = np.ones(row.size, dtype=bool)
        for offset, size in values:
            self.fixed[offset:offset + size] = False

    def matches(self, matrix):
        """Return the rows of ``matrix`` whose fixed bytes are the template's."""
        return np.all(matrix[:, self.fixed] == self.row[self.fixed], axis=1)


def _decode_block(raw, starts, ends, parse, values_of, columns, one):
    """
    Decode a block by length groups and templates; ``one`` decodes a single message.

    ``parse(bytes)`` gives a layout, ``values_of(layout)`` its [(offset, size)] value bytes,
    ``columns(matrix, layout, rows)`` stores the matched rows, ``one(index, bytes)`` one
    message (counting it bad on CdrError).
    """
    for length, idx in _groups(starts, ends):
        matrix = _rows(raw, starts[idx], length)
        left = np.ones(idx.size, dtype=bool)
        for _ in range(MAX_TEMPLATES):
            first = np.flatnonzero(left)
            if not first.size:
                break
            data = matrix[first[0]].tobytes()
            try:
                layout = parse(data)
            except CdrError:
                one(idx[first[0]], data)
                left[first[0]] = False
                continue
            template = _Template(matrix[first[0]].copy(), values_of(layout))
            hit = left.copy()
            hit[left] = template.matches(matrix[left])
            columns(matrix[hit], layout, idx[hit])
            left &= ~hit
        for i in np.flatnonzero(left):
            one(idx[i], matrix[i].tobytes())


def joint_states(raw, starts, ends):
    """
    Decode JointState messages ``raw[starts[i]:ends[i]]``; return a list of groups.

    Each group: (rows (indices into the block), names (tuple), stamp_ns (int64), position,
    velocity, effort (arrays (m, count) of each sequence)); messages that do not parse are
    in ``bad`` (a list of block indices) of the returned (groups, bad).
    """
    groups, bad = [], []

    def values_of(layout):
        _, _, _, _, seqs = layout
        return [(4, 8)] + [(offset, 8 * n) for offset, n in seqs]

    def columns(matrix, layout, rows):
        order, _, _, names, seqs = layout
        sec = np.ascontiguousarray(matrix[:, 4:8]).view(order + 'i4').astype(np.int64)
        nsec = np.ascontiguousarray(matrix[:, 8:12]).view(order + 'u4').astype(np.int64)
        groups.append((rows, names, (sec * 1_000_000_000 + nsec).ravel(),
                       *(_column(matrix, order, offset, n) for offset, n in seqs)))

    def one(index, data):
        try:
            order, sec, nsec, names, seqs = parse_joint_state(data)
        except CdrError:
            bad.append(index)
            return
        groups.append((np.array([index]), names,
                       np.array([sec * 1_000_000_000 + nsec], dtype=np.int64),
                       *(_values(data, order, offset, n).reshape(1, n) for offset, n in seqs)))

    _decode_block(raw, np.asarray(starts, dtype=np.int64), np.asarray(ends, dtype=np.int64),
                  parse_joint_state, values_of, columns, one)
    return groups, bad


def float_arrays(raw, starts, ends):
    """
    Decode Float64MultiArray messages; return (groups, bad) as :func:`joint_states`.

    Each group: (rows, dims (tuple of (label, size, stride)), data (m, count)).
    """
    groups, bad = [], []

    def values_of(layout):
        offset, n = layout[3]
        return [(offset, 8 * n)]

    def columns(matrix, layout, rows):
        order, dims, _, (offset, n) = layout
        groups.append((rows, tuple(dims), _column(matrix, order, offset, n)))

    def one(index, data):
        try:
            order, dims, _, (offset, n) = parse_float_array(data)
        except CdrError:
            bad.append(index)
            return
        groups.append((np.array([index]), tuple(dims),
                       _values(data, order, offset, n).reshape(1, n)))

    _decode_block(raw, np.asarray(starts, dtype=np.int64), np.asarray(ends, dtype=np.int64),
                  parse_float_array, values_of, columns, one)
    return groups, bad
