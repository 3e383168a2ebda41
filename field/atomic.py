"""Atomic file writes: a result file is either complete or absent, never half-written.

Data goes to a temporary file in the destination folder, which is then renamed over the
destination (``os.replace`` is atomic on POSIX and Windows). The file gets the permissions a
plainly created file would (``0o666`` minus the umask), not ``mkstemp``'s ``0o600``.
"""

from __future__ import annotations

import contextlib
import os
import tempfile

__all__ = ["atomic_write", "atomic_path", "flock_exclusive"]


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path, suffix=""):
    """Context manager yielding a temporary path next to ``path``; renamed onto it on success.

    On an exception the temporary file is removed and ``path`` is left untouched.
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=suffix or ".tmp", dir=folder)
    os.close(fd)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def atomic_write(path, data):
    """Write ``data`` (bytes, or str as UTF-8) to ``path`` atomically."""
    if isinstance(data, str):
        data = data.encode("utf-8")
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)


def flock_exclusive(fd, timeout, poll=0.05):
    """Take an exclusive ``fcntl.flock`` on the open descriptor ``fd``, waiting at most ``timeout``
    seconds (polling every ``poll`` s). True when taken, False when the wait ran out (POSIX only;
    an ``OSError`` of the lock call itself propagates). Released by ``LOCK_UN`` or by closing ``fd``."""
    import fcntl
    import time

    deadline = time.monotonic() + timeout
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            if time.monotonic() >= deadline:
                return False
            time.sleep(poll)
