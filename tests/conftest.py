"""Shared pytest fixtures. Tests are grouped by package (``tests/field``, ``tests/scenes``,
``tests/planner``, ``tests/benchmarks``); cross-package rules sit at the top level."""

from __future__ import annotations

import atexit
import gc

import pytest

from tests.helpers import ROOT, copy_packages

#: ``--compile-report``: where the run's numba compile time goes (off by default).
pytest_plugins = ["tests.compile_report"]


def pytest_sessionfinish(session, exitstatus):
    """Collect the session's garbage now and freeze what is left (``gc.freeze``).

    pytest's ``pytest_unconfigure`` runs a full ``gc.collect()``. Under xdist a worker runs it
    after it has reported "finished"; the controller then tears the workers down and execnet
    sends a worker still busy after 5 s a SIGINT, which on a loaded machine landed in the middle
    of that collection (the suite's heap is large: numba, OMPL, Dask, plotly) and ended the run
    with a ``KeyboardInterrupt`` traceback from hypothesis' gc callback ("Exception ignored in
    ... gc_callback"). This hook runs inside xdist's own ``pytest_sessionfinish`` wrapper, before
    the worker reports: the long collection happens while the controller still waits, and the
    later one has only the objects made after the freeze to look at. Finalizers still run under
    pytest's unraisable-exception hook, so nothing they raise goes unreported. The frozen objects
    are handed back to the collector at exit (``atexit``), after pytest is done: the interpreter's
    own final collection then frees them as before (else nanobind reports OMPL's objects as
    leaked)."""
    gc.collect()
    gc.freeze()
    atexit.register(gc.unfreeze)


#: Slow tests (see the ``slow`` marker in pyproject.toml) in modules whose own files do not carry
#: the marker: marked here at collection, by node id without the parameters.
SLOW_ELSEWHERE = frozenset(
    {
        "tests/benchmarks/test_benchmark_localizer.py::test_localizer_quick",
        "tests/field/test_occlusion_build.py::test_blocks_bounded_by_pair_limit",
        "tests/field/test_occlusion_build.py::test_build_field_with_occlusion_option",
    }
)


def pytest_collection_modifyitems(config, items):
    """Mark the tests of :data:`SLOW_ELSEWHERE` ``slow``."""
    for item in items:
        if item.nodeid.split("[", 1)[0] in SLOW_ELSEWHERE:
            item.add_marker(pytest.mark.slow)


@pytest.fixture(scope="session")
def repo_root():
    """The repository root (a ``pathlib.Path``)."""
    return ROOT


@pytest.fixture
def package_copy(tmp_path):
    """A fresh copy of ``field``, ``scenes`` and ``planner`` (sources only) under ``tmp_path``;
    run code against it with ``PYTHONPATH`` set to the returned folder."""
    return copy_packages(tmp_path / "pkgs")
