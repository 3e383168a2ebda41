"""The ``--compile-report`` plugin (tests/compile_report.py): its summary and a real 2-worker run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from tests.compile_report import summarise
from tests.helpers import ROOT

#: A tiny cached kernel of the packages (one scalar argument: compiles in about a second).
TINY = ("field._k_common:trace_weight_coeffs", "(int64,)")


def test_compile_report_summary_counts_duplicated_seconds():
    res = {
        "gw0": {"records": [["m:f", "(int64,)", 3.0, 2.0, 0, "t1", 2.5], ["m:g", "(int64,)", 1.0, 1.0, 1, "t1", 1.0]],
                "compile_s": 3.0, "compile_cpu_s": 2.5, "outer_s": 4.5, "outer_calls": 3},
        "gw1": {"records": [["m:f", "(int64,)", 2.5, 2.5, 0, "t2", 2.0]],
                "compile_s": 2.5, "compile_cpu_s": 2.0, "outer_s": 2.0, "outer_calls": 1},
    }  # fmt: skip
    s = summarise(res)
    assert s["workers"] == {"gw0": {"compile_s": 3.0, "compile_cpu_s": 2.5, "signatures": 2, "wait_load_s": 1.5},
                            "gw1": {"compile_s": 2.5, "compile_cpu_s": 2.0, "signatures": 1, "wait_load_s": 0.0}}  # fmt: skip
    assert s["duplicated"] == {("m:f", "(int64,)"): [("gw0", 2.0), ("gw1", 2.5)]}
    assert s["duplicated_s"] == 2.0
    assert s["kernels"] == [("m:f", 4.5), ("m:g", 1.0)]
    assert s["tests"] == [("t1", 3.0), ("t2", 2.5)]


@pytest.mark.slow
def test_compile_report_records_each_workers_compiles(tmp_path):
    (tmp_path / "test_two.py").write_text(textwrap.dedent("""
        def test_a():
            from field._k_common import trace_weight_coeffs
            assert len(trace_weight_coeffs(1)) == 2

        def test_b():
            from field._k_common import trace_weight_coeffs
            assert trace_weight_coeffs(2) is not None
    """))
    cache = tmp_path / "cache"
    cache.mkdir()
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(ROOT))
    report = tmp_path / "report.json"
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "tests.compile_report",
                           "-n", "2", "--compile-report", f"--compile-report-json={report}", "test_two.py"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = proc.stdout
    assert "numba compile report" in out, out
    assert "duplicated (compiled by more than one process): 0 signatures, 0.0 s" in out, out
    data = json.loads(report.read_text())
    assert sorted(data) == ["gw0", "gw1"]
    recs = [r for res in data.values() for r in res["records"]]
    assert [(r[0], r[1]) for r in recs] == [(TINY[0], TINY[1])], recs
    assert recs[0][5] in ("test_two.py::test_a", "test_two.py::test_b")
