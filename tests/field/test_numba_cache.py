"""The numba cache policy (``field/_numba_cache.py``): cached kernels are never stale.

numba's default cache keys a kernel on its own file only, so a cached ``planner`` kernel that
calls a ``field`` kernel keeps the old callee's code after the callee's file is edited. The
policy keys every kernel of the packages on a hash of all their sources; this test edits a
callee in a copy of the packages and checks that a new process calling the caller sees the
edit. It fails with numba's default per-module cache (checked once when the policy was written).
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

CALLEE = """from numba import njit


@njit(cache=True)
def probe_value():
    return {value}
"""

CALLER = """from numba import njit

from field._cache_probe_callee import probe_value


@njit(cache=True)
def probe_caller():
    return probe_value() + 1000
"""

RUN = """import field, planner._cache_probe_caller as c
print(c.probe_caller(), sum(c.probe_caller.stats.cache_hits.values()))
"""


def _run(dst, env):
    out = subprocess.run([sys.executable, "-c", RUN], capture_output=True, text=True, env=env, cwd=dst, timeout=240)
    assert out.returncode == 0, out.stderr[-2000:]
    value, hits = out.stdout.split()
    return int(value), int(hits)


@pytest.mark.slow
def test_editing_a_callee_in_another_module_recompiles_the_cached_caller(package_copy, tmp_path):
    dst = package_copy
    (dst / "field" / "_cache_probe_callee.py").write_text(CALLEE.format(value=1))
    (dst / "planner" / "_cache_probe_caller.py").write_text(CALLER)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "PYTHON"))}
    env.update(PYTHONPATH=str(dst), PYTHONDONTWRITEBYTECODE="1", HOME=str(tmp_path / "home"),
               XDG_CACHE_HOME=str(tmp_path / "home" / "cache"))

    assert _run(dst, env)[0] == 1001  # compiles and caches the caller
    value, hits = _run(dst, env)
    assert value == 1001 and hits == 1  # a new process loads it from the cache
    assert list((dst / "planner" / "__pycache__").glob("_cache_probe_caller.*.nbi"))  # in-tree cache

    (dst / "field" / "_cache_probe_callee.py").write_text(CALLEE.format(value=2))  # edit the callee only
    assert _run(dst, env)[0] == 1002


SLOW_CALLEE = """from numba import njit


@njit(cache=True)
def probe_slow(x):
    s = 0.0
    for i in range(x.shape[0]):
        s += x[i] * {value}
    return s
"""

RACE = """import sys, time
import numpy as np
import field, field._cache_probe_slow as m
while time.time() < float(sys.argv[1]):
    time.sleep(0.005)
print(m.probe_slow(np.ones(3)), sum(m.probe_slow.stats.cache_misses.values()))
"""


def _race(dst, env, n=2):
    import time

    start = f"{time.time() + 4.0:.3f}"  # both processes call the kernel at the same moment
    procs = [subprocess.Popen([sys.executable, "-c", RACE, start], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, env=env, cwd=dst) for _ in range(n)]  # fmt: skip
    outs = [p.communicate(timeout=240) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1][-2000:] for o in outs]
    return [tuple(float(v) for v in o[0].split()) for o in outs]


@pytest.mark.slow
def test_two_processes_compile_a_kernel_once(package_copy, tmp_path):
    """The compile lock: two processes that need the same uncached kernel at the same moment
    compile it once; the second loads the first's compiled code (one cache miss in all). With
    the lock off (``FISHER_NUMBA_COMPILE_LOCK=0``) each process usually compiles (two misses;
    checked by hand when the lock was written: the locked count fails with the lock broken)."""
    (package_copy / "field" / "_cache_probe_slow.py").write_text(SLOW_CALLEE.format(value=2.0))
    # with the lock off both usually miss (2); on a loaded machine one process can start late
    # enough to find the other's kernel saved (1), so only the locked case's count is exact
    for lock, misses in (("1", {1.0}), ("0", {1.0, 2.0})):
        cache = tmp_path / f"cache_{lock}"
        cache.mkdir()
        env = {**os.environ, "PYTHONPATH": str(package_copy), "NUMBA_CACHE_DIR": str(cache),
               "FISHER_NUMBA_COMPILE_LOCK": lock}  # fmt: skip
        got = _race(package_copy, env)
        assert [v for v, _ in got] == [6.0, 6.0]
        assert sum(m for _, m in got) in misses, (lock, got)
