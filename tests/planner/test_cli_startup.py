"""The CLI's start: ``--help`` imports nothing heavy; the first compile is announced (issue 28, item 2)."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from tests.helpers import ROOT

#: Modules that argument parsing must not import (each takes tenths of a second to seconds).
HEAVY = ("numba", "ompl", "trimesh", "scipy", "plotly", "fcl", "dask", "zarr", "pycolmap", "matplotlib", "yaml")


def _env(**extra):
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    env.update(extra)
    return env


def _imported_by(args):
    """Top-level packages ``python -X importtime -m planner ARGS`` imports, and its exit status."""
    proc = subprocess.run([sys.executable, "-X", "importtime", "-m", "planner", *args], capture_output=True,
                          text=True, cwd=ROOT, env=_env(), timeout=60)  # fmt: skip
    names = set()
    for line in proc.stderr.splitlines():
        if line.startswith("import time:") and "|" in line:
            names.add(line.rsplit("|", 1)[1].strip().split(".")[0])
    return names, proc


@pytest.mark.parametrize("args", [["--help"], ["run", "--help"], ["optimize", "--help"], ["build-field", "--help"],
                                  ["view", "--help"], ["evaluate", "--help"], ["export", "--help"]])  # fmt: skip
def test_help_imports_nothing_heavy(args):
    names, proc = _imported_by(args)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "usage: python -m planner" in proc.stdout
    assert "planner" in names  # the importtime lines were parsed
    assert sorted(names & set(HEAVY)) == []


def test_usage_error_imports_nothing_heavy():
    names, proc = _imported_by(["optimize"])  # no scenario: argparse's error, before any work
    assert proc.returncode == 1
    assert "error: python -m planner optimize: the following arguments are required: scenario, --out" in proc.stderr
    assert sorted(names & set(HEAVY)) == []


def test_parser_choices_are_the_registries():
    from planner.cli import GRADIENT_BACKEND_NAMES, INIT_NAMES, build_parser
    from planner.trajectory.inits import INITS
    from planner.trajectory.optimize import GRADIENT_BACKENDS

    assert INIT_NAMES == tuple(INITS)
    assert GRADIENT_BACKEND_NAMES == tuple(GRADIENT_BACKENDS)
    opt = build_parser()._subparsers._group_actions[0].choices["optimize"]
    choices = {a.dest: a.choices for a in opt._actions}
    assert tuple(choices["init"]) == tuple(INITS) and tuple(choices["backend"]) == tuple(GRADIENT_BACKENDS)


def test_public_names_load_on_first_use():
    code = ("import sys, planner\n"
            "assert 'numba' not in sys.modules and 'ompl' not in sys.modules\n"
            "from planner import PlanOptions, PLANNERS, TrajectoryResult, plan\n"
            "assert 'rrtstar' in PLANNERS and PlanOptions is __import__('planner.sampling.core').sampling.core.PlanOptions\n"
            "assert TrajectoryResult.__module__ == 'planner.trajectory.result'\n"
            "assert {'PlanResult', 'SPACES', 'OrientationTable'} <= set(dir(planner))\n"
            "try:\n    planner.nonexistent\nexcept AttributeError as e:\n    print(e)\n")  # fmt: skip
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=_env(),
                          timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip() == "module 'planner' has no attribute 'nonexistent'"


def test_kernel_modules_import_field_first():
    """A planner kernel module imported on its own still gets the packages' keyed numba cache."""
    code = ("import planner.trajectory._spline_kernels, planner.sampling.reorient, sys\n"
            "from numba.core import caching\n"
            "impl = getattr(caching, 'CacheImpl', None) or caching._CacheImpl\n"
            "print('field' in sys.modules, any(getattr(c, '_fisher_keyed', False) for c in impl._locator_classes))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=_env(),
                          timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split() == ["True", "True"]
