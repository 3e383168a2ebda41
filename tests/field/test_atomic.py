"""Atomic writes: complete file or none, sane permissions, no temp files left."""

import os
import stat

import pytest

from field.atomic import atomic_path, atomic_write


def test_atomic_write_and_permissions(tmp_path):
    p = tmp_path / "sub" / "out.json"
    atomic_write(p, "{}")
    assert p.read_text() == "{}"
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~mask
    atomic_write(p, b"[1]")
    assert p.read_bytes() == b"[1]"
    assert sorted(x.name for x in p.parent.iterdir()) == ["out.json"]


def test_failure_leaves_old_file_and_no_temp(tmp_path):
    p = tmp_path / "out.txt"
    atomic_write(p, "old")
    with pytest.raises(RuntimeError):
        with atomic_path(p) as tmp:
            with open(tmp, "w") as fh:
                fh.write("half")
            raise RuntimeError("crash mid-write")
    assert p.read_text() == "old"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["out.txt"]
