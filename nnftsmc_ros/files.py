"""
Open regular files only: never a FIFO, a device or a socket, never a link out of a folder.

Every reader of a file that a user, a parameter or a peer names (bag files and their
``metadata.yaml``, checkpoints) opens it here, so that a FIFO named ``*.mcap`` or
``checkpoint:=/dev/stdin`` is refused with one line instead of blocking a tool or a node
(issue 24, "Files").  No rclpy.

The file is checked with ``os.stat`` before it is opened (a device is never opened), then
opened with ``O_NONBLOCK`` (opening a FIFO that appeared in between returns at once) and
checked again with ``fstat`` on the open descriptor, which is what is read.  With ``root``
the resolved path must stay inside ``root`` (a symlink leaving the bag folder is refused)
and the final component is opened with ``O_NOFOLLOW``.
"""

import errno
import os
import stat

#: Longest path or value quoted in a message, characters.
QUOTE_LIMIT = 120


class FileRefused(OSError):
    """A path is not a regular file, leaves its folder or is too large (one-line reason)."""


def short_text(value, limit: int = QUOTE_LIMIT) -> str:
    """Return ``repr(value)`` cut to ``limit`` characters, saying how long it was."""
    text = repr(value)
    if len(text) <= limit:
        return text
    return f'{text[:limit]}... ({len(text)} characters)'


def file_kind(mode: int) -> str:
    """Name the kind of a file from its ``st_mode`` (``'a FIFO (pipe)'``, ``'a socket'``)."""
    for test, name in ((stat.S_ISFIFO, 'a FIFO (pipe)'), (stat.S_ISCHR, 'a character device'),
                       (stat.S_ISBLK, 'a block device'), (stat.S_ISSOCK, 'a socket'),
                       (stat.S_ISDIR, 'a directory')):
        if test(mode):
            return name
    return 'not a regular file'


def _refusal(path: str, mode: int) -> OSError:
    """Return the error for a path of this mode (a directory: IsADirectoryError, as open's)."""
    text = f'{short_text(path)} is {file_kind(mode)}: only regular files are read'
    if stat.S_ISDIR(mode):
        return IsADirectoryError(errno.EISDIR, text)
    return FileRefused(text)


def inside(path: str, root: str) -> str:
    """
    Return the resolved ``path`` if it stays inside the folder ``root``; else FileRefused.

    Links are resolved: a link inside ``root`` to a file inside ``root`` is fine, one that
    points out of it (or ``..``) is refused.
    """
    base = os.path.realpath(root)
    real = os.path.realpath(path)
    if os.path.commonpath([base, real]) != base:
        raise FileRefused(f'{short_text(path)} leaves the folder {short_text(root)} (a link to '
                          f'{short_text(real)}); not read')
    return real


def check_regular(path: str) -> os.stat_result:
    """Return the ``stat`` of ``path`` if it is a regular file; else FileRefused or OSError."""
    info = os.stat(path)
    if not stat.S_ISREG(info.st_mode):
        raise _refusal(path, info.st_mode)
    return info


def open_regular(path: str, root: str = None, max_bytes: int = None):
    """
    Open a regular file for binary reading; return the file object.

    ``root``: the folder the file must stay in (links resolved).  ``max_bytes``: refuse a
    larger file.  Raises :class:`FileRefused` (an OSError) with a one-line reason, or the
    OSError of ``stat`` / ``open`` (missing, no permission).
    """
    real = inside(path, root) if root is not None else path
    check_regular(real)
    flags = os.O_RDONLY | os.O_NONBLOCK | getattr(os, 'O_CLOEXEC', 0)
    if root is not None:
        flags |= getattr(os, 'O_NOFOLLOW', 0)
    fd = os.open(real, flags)
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise _refusal(path, info.st_mode)
        if max_bytes is not None and info.st_size > max_bytes:
            raise FileRefused(f'{short_text(path)} is {info.st_size} bytes, more than the '
                              f'{max_bytes} read')
        os.set_blocking(fd, True)
        return os.fdopen(fd, 'rb')
    except BaseException:
        os.close(fd)
        raise


def read_regular(path: str, root: str = None, max_bytes: int = None) -> bytes:
    """Return the bytes of a regular file (see :func:`open_regular`), at most ``max_bytes``."""
    with open_regular(path, root, max_bytes) as handle:
        data = handle.read() if max_bytes is None else handle.read(max_bytes + 1)
    if max_bytes is not None and len(data) > max_bytes:
        raise FileRefused(f'{short_text(path)} grew past the {max_bytes} bytes read')
    return data
