"""Helpers shared by the tests (fixtures built on them are in ``tests/conftest.py``)."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

__all__ = ["ROOT", "PACKAGES", "copy_packages", "small_two_walls_yaml", "run_bounded", "HOSTILE_AS_BYTES",
           "HOSTILE_TIMEOUT_S"]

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


def small_two_walls_yaml(landmarks, max_iterations):
    """YAML text of the small two-walls scenario the CLI and reliability tests plan (8 x 5 m,
    cone camera, sphere robot, RRT* over xyz + yaw)."""
    return f"""
name: small_two_walls
seed: 0
scene:
  builtin: two_walls
  params: {{length: 8.0, width: 5.0, height: 2.5}}
landmarks: {{count: {landmarks}, textured_only: true}}
camera: {{model: cone, half_fov_deg: 45.0, max_range: 3.0}}
field: {{voxel_size: 0.5}}
robot: {{shape: sphere, radius: 0.2, margin: 0.05}}
start: {{position: [1.0, 1.0, 1.2], yaw_deg: -90.0}}
goal: {{position: [7.0, 1.0, 1.2], yaw_deg: -90.0}}
planner: {{name: rrtstar, space: xyz_yaw, time_limit: 20.0, max_iterations: {max_iterations}, validity_resolution: 0.02}}
objective: {{information_weight: 1.0, metric: trace}}
"""


#: The hostile-input harness' limits: no case of the suite may take more than this address space
#: (the process is killed by the kernel's allocation failure instead of taking the machine) or time.
HOSTILE_AS_BYTES = 2 * 2**30 + 2**30  # 2 GiB of data + about 1 GiB of interpreter, numba and library mappings
HOSTILE_TIMEOUT_S = 60.0
#: ... and no case may reach this resident set (peak RSS, measured by the child at its exit).
HOSTILE_RSS_BYTES = 2 * 2**30

#: Run first in the child of :func:`run_bounded`: at exit, the peak resident set goes to a file.
_RSS_PRELUDE = (
    "import atexit as _a, os as _o, resource as _r\n"
    "_a.register(lambda: open(_o.environ['FISHER_TEST_MAXRSS_FILE'], 'w').write("
    "str(_r.getrusage(_r.RUSAGE_SELF).ru_maxrss * 1024)))\n"
)


def run_bounded(code, *, as_bytes=HOSTILE_AS_BYTES, timeout=HOSTILE_TIMEOUT_S, cwd=None, env=None,
                max_rss=HOSTILE_RSS_BYTES):
    """Run Python ``code`` (a string) in a fresh interpreter under ``prlimit --as=as_bytes`` and a
    wall-clock ``timeout`` (s); returns the ``subprocess.CompletedProcess`` (text output).

    The hostile-input tests run each case through this, so a runaway allocation fails fast
    (``MemoryError`` in the child) instead of taking the machine, and a hang fails the test by
    ``subprocess.TimeoutExpired``. The child's peak resident set (written by the child at its
    exit) must stay at most ``max_rss`` bytes, else ``AssertionError``. The child runs from the
    repository root with its packages.
    """
    import os
    import subprocess
    import sys
    import tempfile

    full_env = dict(os.environ)
    full_env["PYTHONPATH"] = str(ROOT) + os.pathsep + full_env.get("PYTHONPATH", "")
    full_env.setdefault("PYTHONHASHSEED", "0")
    if env:
        full_env.update(env)
    fd, rss_file = tempfile.mkstemp(prefix="fisher-maxrss-")
    os.close(fd)
    full_env["FISHER_TEST_MAXRSS_FILE"] = rss_file
    cmd = [sys.executable, "-c", _RSS_PRELUDE + code]
    if shutil.which("prlimit"):
        cmd = ["prlimit", f"--as={int(as_bytes)}", "--", *cmd]
    try:
        proc = subprocess.run(cmd, cwd=cwd or ROOT, env=full_env, capture_output=True, text=True, timeout=timeout)
        with open(rss_file) as fh:
            text = fh.read().strip()
    finally:
        os.unlink(rss_file)
    if text:  # empty when the child died without running its exit handlers (a signal)
        assert int(text) <= max_rss, f"the child's peak resident set {int(text) / 2**20:.0f} MiB > {max_rss / 2**20:.0f} MiB"
    return proc


#: Relative tolerance for a float that two processes computed with the same kernels: a last-bit
#: difference in a field metric value between a serial run and a Dask worker's was seen once
#: (cause not identified: numba's fast-math kernels, compiled or loaded per process). Everything
#: that is not a float (paths' iteration counts, solved flags, names) must be equal.
PROCESS_FLOAT_RTOL = 1e-9


def nested_differences(a, b, rtol=PROCESS_FLOAT_RTOL, path=()):
    """Where the nested dicts / lists ``a`` and ``b`` differ: a list of key paths. Floats differ
    when they are not within ``rtol`` (relative) of each other; other values when ``!=``."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = [path + (k,) for k in sorted(set(a) ^ set(b), key=str)]
        for k in a.keys() & b.keys():
            out += nested_differences(a[k], b[k], rtol, path + (k,))
        return out
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        if len(a) != len(b):
            return [path + ("len",)]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in nested_differences(x, y, rtol, path + (i,))]
    if isinstance(a, float) and isinstance(b, float):
        return [] if math.isclose(a, b, rel_tol=rtol, abs_tol=0.0) else [path]
    return [] if a == b else [path]
