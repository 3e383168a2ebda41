"""Result folders (``--out``): which folders a run may be written into, the writers' lock, and
the one-run-at-a-time write (:func:`write_run_folder`, used by :meth:`planner.PlanResult.save` and
:meth:`planner.trajectory.result.TrajectoryResult.save`).

A run goes into a new (or empty) folder, or into a result folder of ours -- recognized by its run
record, a ``result.json`` with our ``run_id`` and ``files`` -- whose every file one of our
commands wrote. Replacing an earlier run needs ``force=True`` (``--force``); a file that no run
wrote is never deleted, even then. Writers into folders of one parent take turns under an
``flock`` on that parent (:func:`folder_lock`; ``planner evaluate`` takes it too).
"""

from __future__ import annotations

import contextlib
import json
import logging
from dataclasses import dataclass
from pathlib import Path

from field.atomic import atomic_write

__all__ = ["JOURNAL_FILE", "OutFolderState", "check_out_folder", "folder_lock", "out_folder", "read_json_record",
           "write_run_folder"]


def _umask():
    import os

    mask = os.umask(0)
    os.umask(mask)
    return mask


#: The journal a writer puts into an existing result folder before it changes anything there: the
#: names of every file of ours the folder may hold until the new run's ``result.json`` is in place
#: (a writer killed midway leaves it, and the next writer recognizes the folder by it).
JOURNAL_FILE = ".planner-write.json"


def _temp_pattern(name):
    """Regex of the temporary names ``tempfile.mkdtemp``/``mkstemp`` give next to ``name``
    (``.NAME.XXXXXXXX.tmp``; our run folders and atomic file writes)."""
    import re

    return re.compile(rf"^\.{re.escape(name)}\.[a-z0-9_]{{8}}\.tmp$")


def out_folder(directory):
    """The ``--out`` folder as a :class:`pathlib.Path`, after the checks that need no file system
    state: refuses ``None``, an empty string (an unset shell variable: it would name the current
    folder) and the current folder itself (``ValueError`` naming ``--out``)."""
    import os

    if directory is None or (isinstance(directory, (str, bytes)) and not os.fsdecode(directory)):
        raise ValueError(f"--out: must name a folder for the run, got {directory!r} "
                         "(an empty name would write into the current folder)")  # fmt: skip
    d = Path(os.fsdecode(directory))
    try:
        here = os.path.samefile(d, os.getcwd()) if d.exists() else False
    except OSError:
        here = False
    if here:
        raise ValueError(f"--out: {directory} is the current folder; give a new folder for the run")
    return d


def read_json_record(path, max_bytes):
    """The JSON object in the regular file ``path`` (at most ``max_bytes``), or None when it is
    missing, not a regular file, too large, not UTF-8 JSON or not an object."""
    from field.safe_io import read_bounded

    try:
        data = json.loads(read_bounded(path, "--out", max_bytes).decode("utf-8"))
    except (OSError, ValueError, RecursionError):  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        return None
    return data if isinstance(data, dict) else None


def _record_names(meta):
    """Names of the run files a ``result.json`` (or journal) record lists, or None when ``meta``
    is not a run record of ours (a string ``run_id`` and a ``files`` mapping)."""
    from ..limits import RUN_FILES

    if not isinstance(meta, dict) or not isinstance(meta.get("run_id"), str) or not isinstance(meta.get("files"), dict):
        return None
    return {n for n in meta["files"] if n in RUN_FILES} | {"result.json"}


def _is_companion(path):
    """``path`` is a file a later command of ours added to the folder: a ``localization.json`` of
    ``planner evaluate`` (its first key ``result_dir``), the TUM trajectories of ``planner
    evaluate --localizer colmap`` (:func:`is_localization_tum`) or a ``view.html`` of ``planner
    view`` (its ``<title>...: 3D view</title>``)."""
    import os
    import stat

    try:
        if not stat.S_ISREG(os.lstat(path).st_mode):
            return False
        with open(path, "rb") as fh:
            head = fh.read(4096)
    except OSError:
        return False
    if path.name == "localization.json":
        return head.startswith(b'{\n  "result_dir": ')
    if path.name == "view.html":
        return b": 3D view</title>" in head and b"<html" in head.lower()
    if path.name in _localization_tum_names():
        return is_localization_tum(path)
    return _is_export(path)


def _localization_tum_names():
    from ..evaluation.colmap_localizer import TUM_FILES

    return set(TUM_FILES.values())


def is_localization_tum(path):
    """``path`` is a regular file (not a symlink) whose first line is the marker line of the TUM
    trajectories of ``planner evaluate --localizer colmap``
    (:data:`planner.evaluation.colmap_localizer.TUM_MARKER`)."""
    import os
    import stat

    from ..evaluation.colmap_localizer import TUM_MARKER

    try:
        if not stat.S_ISREG(os.lstat(path).st_mode):
            return False
        with open(path, "rb") as fh:
            head = fh.read(len(TUM_MARKER) + 2)
    except OSError:
        return False
    return head.startswith(TUM_MARKER.encode() + b":")


def _is_export(path):
    """``path`` is an export of ours at its default place in the folder (``planner export``:
    ``export_tum.txt`` / ``export_euroc.csv`` with the export's marker line, or an
    ``export_rosbag2`` bag folder whose metadata carries it)."""
    from .export import DEFAULT_OUT, _is_our_bag, _is_our_file

    if path.name not in DEFAULT_OUT.values() or path.is_symlink():
        return False
    try:
        return _is_our_bag(path) if path.is_dir() else _is_our_file(path)
    except (OSError, ValueError):
        return False


@dataclass(frozen=True)
class OutFolderState:
    """What :func:`check_out_folder` found at an ``--out`` folder.

    ``exists``: the folder exists. ``run_id``: the run whose complete set it holds (None: none).
    ``ours``: names of the files in it that our writers wrote (removable when replaced),
    ``temporaries``: stale temporary files of ours in it (``.NAME.XXXXXXXX.tmp``, the journal).
    """

    exists: bool
    run_id: str | None = None
    ours: frozenset = frozenset()
    temporaries: frozenset = frozenset()


def check_out_folder(directory, force=False):
    """Check that a run may be written into ``directory`` (the ``--out`` of ``run``/``optimize``).

    Allowed: a new folder; an empty folder; a result folder of ours -- recognized by its run
    record (a ``result.json`` with our ``run_id`` and ``files``, or the journal of a writer that
    was killed midway) -- whose every file is ours (the record's files, ``result.json``, the
    ``localization.json``/``view.html`` of later commands, stale temporaries). A folder that holds
    a complete earlier run is replaced only with ``force=True`` (``--force``). Refused
    (``ValueError`` naming ``--out``): an empty name, the current folder, a file, a folder that
    is not a result folder of ours, and a result folder that also holds files no run wrote --
    these are never deleted, even with ``force``.

    Returns an :class:`OutFolderState`.
    """
    import os

    from ..limits import MAX_RESULT_FILE_BYTES, RUN_FILES

    d = out_folder(directory)
    if not os.path.lexists(d):
        return OutFolderState(exists=False)
    if not d.is_dir():
        raise NotADirectoryError(f"--out: {d} exists and is not a folder")
    has_record = os.path.lexists(d / "result.json")
    meta = read_json_record(d / "result.json", MAX_RESULT_FILE_BYTES) if has_record else None
    names = _record_names(meta)
    journal = None
    if os.path.lexists(d / JOURNAL_FILE):  # a writer was killed while it replaced a run here
        journal = _record_names(read_json_record(d / JOURNAL_FILE, MAX_RESULT_FILE_BYTES))
    try:
        if names is None and journal is None:  # not ours: only whether it is empty (a home folder is large)
            with os.scandir(d) as it:
                if next(it, None) is None:
                    return OutFolderState(exists=True)
            why = "its result.json is not a run record of the planner" if has_record else "no result.json"
            raise ValueError(f"--out: {d} is a folder that is not a result folder of the planner ({why}); "
                             "give a new folder for the run")  # fmt: skip
        entries = sorted(p.name for p in d.iterdir())
    except OSError as exc:
        raise ValueError(f"--out: cannot list {d}: {exc.strerror or type(exc).__name__}") from None
    names = (names or set()) | (journal or set())
    ours, temporaries, foreign = set(), set(), []
    temp = [_temp_pattern(n) for n in (*RUN_FILES, JOURNAL_FILE)]
    for name in entries:
        p = d / name
        regular = p.is_file() and not p.is_symlink()
        if name == JOURNAL_FILE or (regular and any(t.match(name) for t in temp)):
            temporaries.add(name)
        elif (regular and (name in names or _is_companion(p))) or (p.is_dir() and _is_export(p)):
            ours.add(name)
        else:
            foreign.append(name)
    if foreign:
        shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5 else "")
        raise ValueError(f"--out: {d} is a result folder that also holds files no run wrote ({shown}); they are "
                         "never deleted: give a new folder for the run")  # fmt: skip
    run_id = meta["run_id"] if _record_names(meta) is not None else None
    if run_id is not None and not force:
        raise ValueError(f"--out: {d} already holds run {run_id}; pass --force (force=True) to replace it, "
                         "or give a new folder")  # fmt: skip
    return OutFolderState(exists=True, run_id=run_id, ours=frozenset(ours), temporaries=frozenset(temporaries))


@contextlib.contextmanager
def folder_lock(directory, timeout=None):
    """Hold the writers' lock of the result folder ``directory`` (a context manager).

    The lock is an exclusive ``fcntl.flock`` on the folder's parent folder (which exists before
    the result folder does, and where its temporary folders live; no lock file is left behind):
    writers into folders of one parent -- ``run``/``optimize`` and the ``localization.json`` of
    ``evaluate`` -- take turns. Waits up to ``timeout`` s (default
    :data:`planner.limits.OUT_LOCK_TIMEOUT_S`), then raises ``TimeoutError`` (one line naming
    ``--out``). Yields the parent folder (an absolute :class:`pathlib.Path`).
    """
    import fcntl
    import os

    from field.atomic import flock_exclusive

    from ..limits import OUT_LOCK_TIMEOUT_S

    parent = Path(os.path.realpath(directory)).parent
    parent.mkdir(parents=True, exist_ok=True)
    wait = OUT_LOCK_TIMEOUT_S if timeout is None else float(timeout)
    fd = os.open(parent, os.O_RDONLY | os.O_DIRECTORY)
    try:
        if not flock_exclusive(fd, wait):
            raise TimeoutError(f"--out: {directory} is being written by another process (its lock on "
                               f"{parent} was held for more than {wait:g} s); try again later")
        try:
            yield parent
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def _clean_stale_temporaries(d, state):
    """Remove what killed writers left (call with :func:`folder_lock` held: every writer creates
    its temporaries under the lock, so each one found is stale): temporary run folders
    ``.NAME.XXXXXXXX.tmp`` next to ``d`` that hold only run files, and the stale temporary files
    of ours inside ``d`` (``state.temporaries`` but the journal, which the next write replaces)."""
    import os
    import shutil

    from ..limits import RUN_FILES

    log = logging.getLogger(__name__)
    pattern = _temp_pattern(d.name)
    for p in d.parent.iterdir():
        if not pattern.match(p.name) or p.is_symlink() or not p.is_dir():
            continue
        try:
            inside = list(p.iterdir())
        except OSError:
            continue
        if all(q.name in RUN_FILES and q.is_file() and not q.is_symlink() for q in inside):
            shutil.rmtree(p, ignore_errors=True)
            log.info("--out: removed %s, a temporary folder left by an interrupted writer", p)
    for name in state.temporaries - {JOURNAL_FILE}:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(d / name)


def write_run_folder(directory, files, meta, run_id=None, force=False, extra=None):
    """Write one run's ``files`` (``{name: bytes}``) and its ``result.json`` into ``directory``.

    ``directory`` must be a new (or empty) folder or a result folder of ours
    (:func:`check_out_folder`; one holding a complete earlier run only with ``force=True``).
    ``result.json`` is ``meta`` plus the run id (a new UUID unless given) and the SHA-256 of each
    file. Everything happens under the folder's writers' lock (:func:`folder_lock`), after the
    temporary folders of killed writers were removed. The files are written into a temporary
    folder next to ``directory`` first; ``extra`` (a callable ``f(folder) -> names``) may then add
    files there (the 3D view, which reads the run's files), and they join the record. A new
    ``directory`` is that folder renamed into place (all files or none). Into an existing one: a
    journal of every file name of ours is written first, then ``result.json`` and the files of
    ours that this run does not write are removed (never a file no run wrote), the new files moved
    in, ``result.json`` last, and the journal removed: at every moment the folder holds no
    ``result.json`` or one run's complete set. Used by :meth:`PlanResult.save` and
    :meth:`planner.trajectory.result.TrajectoryResult.save`.

    Returns the directory as a :class:`pathlib.Path`.
    """
    import hashlib
    import os
    import shutil
    import tempfile
    import uuid

    d = out_folder(directory)
    check_out_folder(d, force=force)  # fail before the lock wait on what needs no lock
    meta = dict(meta)
    meta["run_id"] = uuid.uuid4().hex if run_id is None else str(run_id)
    meta["files"] = {name: hashlib.sha256(data).hexdigest() for name, data in files.items()}
    files = dict(files)

    def record(folder):
        with open(folder / "result.json", "wb") as fh:
            fh.write((json.dumps(meta, indent=2) + "\n").encode())
            fh.flush()
            os.fsync(fh.fileno())

    real = Path(os.path.realpath(d))
    with folder_lock(real):
        state = check_out_folder(d, force=force)  # again, now that no other writer can change it
        _clean_stale_temporaries(real, state)
        tmp = Path(tempfile.mkdtemp(prefix=f".{real.name}.", suffix=".tmp", dir=real.parent))
        try:
            for name, data in files.items():
                with open(tmp / name, "wb") as fh:
                    fh.write(data)
                    fh.flush()
                    os.fsync(fh.fileno())
            record(tmp)
            if extra is not None:
                for name in extra(tmp):
                    meta["files"][name] = hashlib.sha256((tmp / name).read_bytes()).hexdigest()
                    files[name] = None
                record(tmp)
            files["result.json"] = None
            os.chmod(tmp, 0o777 & ~_umask())
            for name in files:
                os.chmod(tmp / name, 0o666 & ~_umask())
            if not state.exists:
                os.rename(tmp, real)  # the whole set at once
            else:
                _replace_run(real, tmp, files, state)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return d


def _replace_run(d, tmp, files, state):
    """Move the run in ``tmp`` into the existing result folder ``d`` (see :func:`write_run_folder`)."""
    import os

    journal = {"run_id": json.loads((tmp / "result.json").read_text())["run_id"],
               "files": {n: "" for n in sorted(state.ours | set(files))}}  # fmt: skip
    atomic_write(d / JOURNAL_FILE, json.dumps(journal, indent=2) + "\n")
    # withdraw the old run's marker first, then the other files of ours this run does not write
    for name in ["result.json", *sorted(state.ours - set(files))]:
        p = d / name
        if p.is_dir() and not p.is_symlink():  # an export_rosbag2 bag of the old run (checked ours)
            import shutil

            shutil.rmtree(p, ignore_errors=True)
            continue
        with contextlib.suppress(FileNotFoundError):
            os.unlink(p)
    for name in [n for n in files if n != "result.json"] + ["result.json"]:
        os.replace(tmp / name, d / name)
    os.unlink(d / JOURNAL_FILE)
