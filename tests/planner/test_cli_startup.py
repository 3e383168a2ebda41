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


@pytest.mark.parametrize("args", [["--help"], ["run", "--help"], ["build-field", "--help"], ["view", "--help"],
                                  ["evaluate", "--help"], ["export", "--help"]])  # fmt: skip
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
    """optimize's --init and --backend choices are the registries themselves, read when asked
    (``optimize --help`` lists them from there; parsing without them imports nothing heavy)."""
    from planner.cli import build_parser
    from planner.trajectory.inits import INITS
    from planner.trajectory.optimize import GRADIENT_BACKENDS

    opt = build_parser()._subparsers._group_actions[0].choices["optimize"]
    choices = {a.dest: a.choices for a in opt._actions}
    assert choices["init"].registry() is INITS and choices["backend"].registry() is GRADIENT_BACKENDS
    assert list(choices["init"]) == list(INITS) and "maximin" in choices["init"] and "x" not in choices["init"]
    proc = subprocess.run([sys.executable, "-m", "planner", "optimize", "--help"], capture_output=True, text=True,
                          cwd=ROOT, env=_env(), timeout=60)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    text = " ".join(proc.stdout.split())  # argparse wraps the help lines
    assert "initial guess: " + ", ".join(INITS) + " (default" in text
    assert "information cost of the optimizer: " + ", ".join(GRADIENT_BACKENDS) + " (default" in text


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


# ----------------------------------------------------------------------------- the compile notice
NOTICE = "compiling the field kernels once (about "
_COMPILE_ONE_KERNEL = (
    "import sys\n"
    "from planner.cli import _show_compile_notice\n"
    "_show_compile_notice()\n"
    "import numpy as np\n"
    "from scenes.geometry import Box, points_in_boxes\n"
    "sys.stderr.write('imported\\n'); sys.stderr.flush()\n"
    "inside = points_in_boxes(np.zeros((2, 3)), [Box(np.array([-1.0, -1, -1]), np.array([1.0, 1, 1]))])\n"
    "sys.stderr.write(f'computed {inside.tolist()}\\n')\n"
)


def _one_kernel(cache_dir):
    return subprocess.run([sys.executable, "-c", _COMPILE_ONE_KERNEL], capture_output=True, text=True, cwd=ROOT,
                          env=_env(NUMBA_CACHE_DIR=str(cache_dir)), timeout=300)  # fmt: skip


@pytest.mark.slow
def test_compile_notice_before_a_cold_compile_only(tmp_path):
    from field._numba_cache import COLD_COMPILE_DEFAULT_S, COLD_COMPILE_RECORD, COMPILE_NOTICE_LOGGER
    from planner.cli import COMPILE_NOTICE_LOGGER as CLI_LOGGER

    assert CLI_LOGGER == COMPILE_NOTICE_LOGGER
    cold = _one_kernel(tmp_path)  # an empty cache folder: the kernel compiles
    assert cold.returncode == 0, cold.stderr[-2000:]
    lines = cold.stderr.splitlines()
    notice = [i for i, line in enumerate(lines) if line.startswith(NOTICE)]
    assert len(notice) == 1, lines
    assert lines[notice[0]].endswith(" s); later runs start in about 1 s")
    done = [i for i, line in enumerate(lines) if line.startswith("computed ")]
    assert lines.index("imported") < notice[0] < done[0]  # before the compile ends
    assert f"about {COLD_COMPILE_DEFAULT_S:.0f} s" in lines[notice[0]]  # nothing recorded in this folder yet: the default estimate
    warm = _one_kernel(tmp_path)  # the same folder: loaded from the cache, no notice
    assert warm.returncode == 0, warm.stderr[-2000:]
    assert warm.stderr.splitlines() == ["imported", lines[done[0]]]
    assert not any(NOTICE in line for line in warm.stderr.splitlines())
    recorded = list(tmp_path.rglob(COLD_COMPILE_RECORD))  # a cold start of >= 1 s is recorded for the next notice
    assert len(recorded) <= 1


def test_cold_compile_estimate_reads_the_record(tmp_path):
    from field._numba_cache import COLD_COMPILE_DEFAULT_S, COLD_COMPILE_RECORD, cold_compile_estimate

    assert cold_compile_estimate(str(tmp_path)) == COLD_COMPILE_DEFAULT_S
    (tmp_path / COLD_COMPILE_RECORD).write_text("47.3\n")
    assert cold_compile_estimate(str(tmp_path)) == 47.3
    (tmp_path / COLD_COMPILE_RECORD).write_text("garbage")
    assert cold_compile_estimate(str(tmp_path)) == COLD_COMPILE_DEFAULT_S
