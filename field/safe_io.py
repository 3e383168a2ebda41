"""Bounded reads of untrusted files: a regular file of a known size, checked before it is opened.

Every reader of a user's file (landmarks, meshes, COLMAP models, point clouds, result folders,
tiled-store chunks and metadata) goes through :func:`check_regular_file` or :func:`read_bounded`:
a FIFO, a device (``/dev/zero``, also behind a symlink), a socket or a folder is refused by
``os.stat`` before anything is opened, so a read can neither hang nor run without end; a file
over its byte budget is refused before it is read. The file is then opened with ``O_NONBLOCK``
(a FIFO swapped in between the check and the open cannot block) and checked again on the open
descriptor (``fstat``), which closes the race.
"""

from __future__ import annotations

import os
import stat

__all__ = ["check_regular_file", "read_bounded", "open_regular"]


def _kind(mode):
    for test, name in ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"), (stat.S_ISDIR, "a folder")):
        if test(mode):
            return name
    return "not a regular file"


def check_regular_file(path, what, max_bytes=None):
    """Size in bytes of the regular file ``path``; ``ValueError`` naming ``what`` (the scenario key
    or the file's role, e.g. ``"landmarks.file"``) when it is missing, not a regular file (a
    FIFO, a device, a socket, a folder; symlinks are followed) or larger than ``max_bytes``."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise ValueError(f"{what}: no such file: {path}") from None
    except OSError as exc:
        raise ValueError(f"{what}: cannot read {path}: {exc.strerror or type(exc).__name__}") from None
    if not stat.S_ISREG(st.st_mode):
        raise ValueError(f"{what}: {path} is {_kind(st.st_mode)}, not a regular file")
    if max_bytes is not None and st.st_size > max_bytes:
        raise ValueError(f"{what}: {path} is {st.st_size} bytes, more than the limit {int(max_bytes)}")
    return int(st.st_size)


def open_regular(path, what, max_bytes=None):
    """Open the regular file ``path`` for binary reading after :func:`check_regular_file`; the open
    descriptor is checked again (``fstat``), so a file swapped for a FIFO or a device in between is
    refused too. Returns ``(file object, size in bytes)``."""
    check_regular_file(path, what, max_bytes)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise ValueError(f"{what}: cannot read {path}: {exc.strerror or type(exc).__name__}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ValueError(f"{what}: {path} is {_kind(st.st_mode)}, not a regular file")
        if max_bytes is not None and st.st_size > max_bytes:
            raise ValueError(f"{what}: {path} is {st.st_size} bytes, more than the limit {int(max_bytes)}")
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        fh = os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise
    return fh, int(st.st_size)


def read_bounded(path, what, max_bytes):
    """The bytes of the regular file ``path``, at most ``max_bytes`` of them (else ``ValueError``
    naming ``what``); never more than the size ``fstat`` reported is read, so a file that grows
    while it is read cannot make the read unbounded."""
    fh, size = open_regular(path, what, max_bytes)
    with fh:
        data = fh.read(size + 1)
    if len(data) > size:
        raise ValueError(f"{what}: {path} grew while it was read (more than {size} bytes)")
    return data
