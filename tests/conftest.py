"""Shared pytest fixtures. Tests are grouped by package (``tests/field``, ``tests/scenes``,
``tests/planner``, ``tests/benchmarks``); cross-package rules sit at the top level."""

from __future__ import annotations

import pytest

from tests.helpers import ROOT, copy_packages


@pytest.fixture(scope="session")
def repo_root():
    """The repository root (a ``pathlib.Path``)."""
    return ROOT


@pytest.fixture
def package_copy(tmp_path):
    """A fresh copy of ``field``, ``scenes`` and ``planner`` (sources only) under ``tmp_path``;
    run code against it with ``PYTHONPATH`` set to the returned folder."""
    return copy_packages(tmp_path / "pkgs")
