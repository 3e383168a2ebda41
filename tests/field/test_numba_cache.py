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
