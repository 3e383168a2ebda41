"""Helpers shared by the tests (fixtures built on them are in ``tests/conftest.py``)."""

from __future__ import annotations

import shutil
from pathlib import Path

__all__ = ["ROOT", "PACKAGES", "copy_packages"]

#: The repository root.
ROOT = Path(__file__).resolve().parents[1]
#: The packages with numba kernels (what the cache and read-only tests copy).
PACKAGES = ("field", "scenes", "planner")


def copy_packages(dst):
    """Copy ``field``, ``scenes`` and ``planner`` (sources only, no ``__pycache__``) into ``dst``."""
    dst = Path(dst)
    for pkg in PACKAGES:
        shutil.copytree(ROOT / pkg, dst / pkg, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    return dst
