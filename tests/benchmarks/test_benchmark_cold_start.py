"""Cold-start benchmark (``python -m benchmarks.cold_start``): its smoke run and its compile accounting."""

import json

import numpy as np
import pytest
from numba import njit
from numba.core import event

from benchmarks import cold_start


@pytest.mark.timeout(120)
@pytest.mark.slow
def test_quick_run(tmp_path):
    out = tmp_path / "cold_start.json"
    res = cold_start.main(["--quick", "--out", str(out)])
    saved = json.loads(out.read_text())
    assert saved == json.loads(json.dumps(res))
    assert not list(tmp_path.glob(".*")), "temporary files left behind"
    assert saved["quick"] is True and saved["versions"]["numba"] and saved["machine"]["cpu_count"] >= 1
    assert len(saved["machine"]["load_average_before"]) == 3
    (name, r), = saved["commands"].items()
    assert name == "list" and r["command"] == "python -m planner list"
    assert r["returncode_cold"] == 0 and r["returncode_warm"] == 0
    assert r["cold_s"] > 0 and r["warm_s"] > 0 and r["cold_cpu_s"] > 0
    assert r["compile_share_s"] == pytest.approx(r["cold_s"] - r["warm_s"], abs=2e-3)
    assert r["dispatchers_compiled"] == 0 and r["kernels"] == []  # listing compiles no kernel
    assert r["target_s"] is None and r["held"] is None


def test_compile_listener_counts_nested_compiles_once():
    """Self times exclude the callee's compile, so they add up to the time spent compiling."""

    @njit
    def _callee(x):
        return x * 2.0 + 1.0

    @njit
    def _caller(a):
        s = 0.0
        for v in a:
            s += _callee(v)
        return s

    listener, record = cold_start.compile_listener()
    event.register("numba:compile", listener)
    try:
        assert _caller(np.ones(3)) == 9.0
    finally:
        event.unregister("numba:compile", listener)
    name = f"{__name__}.test_compile_listener_counts_nested_compiles_once.<locals>."
    caller, callee = record[name + "_caller"], record[name + "_callee"]
    assert caller[2] == 1 and callee[2] == 1
    # the caller's inclusive time holds the callee's compile; its self time does not
    assert caller[1] >= caller[0] + callee[1] - 1e-9
    assert 0.0 < callee[0] <= callee[1]
    assert sum(v[0] for v in record.values()) == pytest.approx(caller[1], rel=1e-6)


def test_child_usage_error():
    with pytest.raises(SystemExit, match="usage: python -m benchmarks.cold_start --child RECORD.json -- "):
        cold_start.main(["--child", "x.json"])
