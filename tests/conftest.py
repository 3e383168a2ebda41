"""Shared pytest fixtures. Tests are grouped by package (``tests/field``, ``tests/scenes``,
``tests/planner``, ``tests/benchmarks``); cross-package rules sit at the top level."""

from __future__ import annotations

import pytest

from tests.helpers import ROOT


@pytest.fixture(scope="session")
def repo_root():
    """The repository root (a ``pathlib.Path``)."""
    return ROOT


@pytest.fixture
def write_yaml(tmp_path):
    """``write_yaml(text, name="scenario.yaml") -> path`` of a scenario file in a fresh folder."""

    def write(text, name="scenario.yaml"):
        path = tmp_path / name
        path.write_text(text)
        return path

    return write
