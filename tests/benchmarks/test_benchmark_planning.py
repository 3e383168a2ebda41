"""Planning benchmark smoke run; its OMPL log parses with OMPL's own statistics script."""

import json
import math
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks import planning


@pytest.mark.timeout(240)
@pytest.mark.slow
def test_quick_run_and_ompl_log(tmp_path):
    out = tmp_path / "bench"
    meta = planning.main(["--quick", "--out", str(out), "--jobs", "2", "--scenarios", "two_walls",
                          "--settings", "length_only", "field_position_trace"])  # fmt: skip
    for name in ("summary.md", "summary.csv", "results.json", "two_walls.log", "localization_cdf.png",
                 "information_along_path.png", "cost_over_time.png"):  # fmt: skip
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert not list(out.glob(".*")), "temporary files left behind"
    runs = meta["runs"]
    assert len(runs) == 2 and all(r["solved"] for r in runs)
    res = json.loads((out / "results.json").read_text())
    assert res["versions"]["ompl"] and res["settings"]["seeds"] == [0]
    # Every solved run was localized along its path.
    for r in runs:
        assert len(r["loc_errors"]) > 5 and 0.0 <= r["loc_failure_rate"] <= 1.0
    # OMPL's own script builds its database: one row per run in the runs table.
    db = tmp_path / "bench.db"
    script = Path(sys.executable).parent / "ompl_benchmark_statistics"
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "ompl.ompl_benchmark_statistics"]
    subprocess.run(cmd + [str(out / "two_walls.log"), "-d", str(db)], check=True, capture_output=True, timeout=60)
    con = sqlite3.connect(db)
    assert con.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == 2
    names = {n for (n,) in con.execute("SELECT name FROM plannerConfigs")}
    assert names == {"rrtstar_length_only", "rrtstar_field_position_trace"}
    cols = [c[1] for c in con.execute("PRAGMA table_info(runs)")]
    assert "localization_median_error" in cols and "solution_length" in cols
    lengths = sorted(v for (v,) in con.execute("SELECT solution_length FROM runs"))
    assert lengths == sorted(r["path_length"] for r in runs)
    assert con.execute("SELECT COUNT(*) FROM progress").fetchone()[0] > 0


def test_compare_to_length_only_logic():
    base = {"scenario": "s", "setting": "length_only", "planner": "p", "loc_median_all_m": 0.1,
            "failure_rate": 0.4, "path_length_m": 10.0, "exact_info_min": 1.0}  # fmt: skip
    good = dict(base, setting="field_trace", loc_median_all_m=0.05, failure_rate=0.1, path_length_m=12.0,
                exact_info_min=3.0)  # fmt: skip
    long = dict(good, setting="field_logdet", path_length_m=16.0)
    cmp = {c["setting"]: c for c in planning.compare_to_length_only([base, good, long])}
    assert cmp["field_trace"]["pass"] and cmp["field_trace"]["median_error_reduction"] == pytest.approx(0.5)
    assert cmp["field_trace"]["failure_rate_ratio"] == pytest.approx(0.25)
    assert not cmp["field_logdet"]["pass"] and cmp["field_logdet"]["length_ratio"] == pytest.approx(1.6)


def test_paired_comparison_logic():
    def run(setting, seed, length, field_min, exact_min, solved=True):
        return {"scenario": "s", "setting": setting, "planner": "p", "seed": seed, "solved": solved,
                "path_length": length, "information_min": field_min, "exact_info_min": exact_min}  # fmt: skip

    rows = [
        run("length_only", 0, 10.0, 1.0, 0.0), run("field_trace", 0, 12.0, 3.0, 2.0),  # holds (exact: inf)
        run("length_only", 1, 10.0, 2.0, 1.0), run("field_trace", 1, 16.0, 9.0, 9.0),  # too long
        run("length_only", 2, 10.0, -1.0, 0.0), run("field_trace", 2, 11.0, 0.0, 0.0),  # both blind: nan
        run("length_only", 3, 10.0, 1.0, 1.0), run("field_trace", 3, 11.0, 1.5, 5.0),  # field 1.5x only
        run("length_only", 4, 10.0, 1.0, 1.0, solved=False), run("field_trace", 4, 11.0, 5.0, 5.0),
    ]
    other = [dict(r, setting="field_logdet", metric="logdet") for r in rows if r["setting"] == "field_trace"]
    base = [dict(r, metric="trace") for r in rows if r["setting"] == "length_only"]
    (q,) = planning.paired_comparison(base + other)  # the planner's minima of two metrics do not compare
    assert all(math.isnan(v) for v in q["field_min_ratio"]) and q["exact_min_ratio"][0] == math.inf
    (p,) = planning.paired_comparison(rows)
    assert p["seeds"] == [0, 1, 2, 3, 4]
    assert p["length_ratio"][:4] == pytest.approx([1.2, 1.6, 1.1, 1.1]) and math.isnan(p["length_ratio"][4])
    assert p["field_min_ratio"][0] == 3.0 and p["field_min_ratio"][1] == 4.5 and math.isnan(p["field_min_ratio"][2])
    assert p["exact_min_ratio"][0] == math.inf and p["exact_min_ratio"][3] == 5.0
    assert p["field_holds"] == 1 and p["exact_holds"] == 2
    assert p["field_unattainable"] == 0 and p["exact_unattainable"] == 0  # no end values recorded
    text = planning.paired_markdown([p])
    assert "| s | field_trace | p | 5 |" in text and "1/5" in text and "2/5" in text and "inf" in text
    assert "unattainable)" not in text


def test_paired_comparison_unattainable_seeds():
    """A length-only minimum of at least half the ends' value cannot be doubled by any path."""
    def run(setting, seed, field_min, ends, exact):
        return {"scenario": "s", "setting": setting, "planner": "p", "seed": seed, "solved": True,
                "path_length": 10.0, "information_min": field_min, "information_ends": ends,
                "exact_info_min": min(exact), "exact_info": exact}  # fmt: skip

    rows = [
        run("length_only", 0, 6.0, [10.0, 20.0], [6.0, 8.0, 10.0]),  # 6 >= 10 / 2: unattainable
        run("field_trace", 0, 10.0, [10.0, 20.0], [6.0, 9.0, 10.0]),
        run("length_only", 1, 4.0, [10.0, 20.0], [6.0, 4.0, 10.0]),  # 4 < 5: attainable, missed
        run("field_trace", 1, 7.0, [10.0, 20.0], [6.0, 7.0, 10.0]),
        run("length_only", 2, 1.0, [10.0, 20.0], [6.0, 1.0, 10.0]),  # holds
        run("field_trace", 2, 9.0, [10.0, 20.0], [6.0, 9.0, 10.0]),
    ]
    (p,) = planning.paired_comparison(rows)
    assert p["field_holds"] == 1 and p["field_unattainable"] == 1
    # exact: ends 6 and 10 -> bound 6; seed 0 base 6 >= 3 (unattainable), seed 1 base 4 >= 3 too
    assert p["exact_holds"] == 1 and p["exact_unattainable"] == 2
    text = planning.paired_markdown([p])
    assert "1/3 (1 unattainable)" in text and "1/3 (2 unattainable)" in text


@pytest.mark.timeout(300)
@pytest.mark.slow
def test_quick_sweep_on_local_cluster_equals_serial(tmp_path, caplog):
    """The quick sweep on an iteration budget: a 2-worker LocalCluster gives the serial rows
    (timings aside), in the same order; progress lines as the runs finish."""
    from benchmarks._sweep import strip_timing
    from tests.helpers import nested_differences

    common = ["--quick", "--scenarios", "two_walls", "--settings", "length_only", "field_position_trace",
              "--max-iterations", "300"]  # fmt: skip
    serial = planning.main(common + ["--out", str(tmp_path / "serial"), "--jobs", "1"])
    with caplog.at_level("INFO", logger="benchmarks.sweep"):
        dask = planning.main(common + ["--out", str(tmp_path / "dask"), "--workers", "2"])
    assert serial["settings"]["sweep"] == "serial" and dask["settings"]["sweep"] == "dask:local:2"
    assert dask["settings"]["max_iterations"] == 300 and dask["settings"]["time_limit_s"] == planning.ITERATION_GUARD_TIME
    a, b = (strip_timing(m["runs"], planning.TIMING_KEYS) for m in (serial, dask))
    assert [(r["setting"], r["seed"], r["iterations"]) for r in a] == [("length_only", 0, 300),
                                                                      ("field_position_trace", 0, 300)]
    assert nested_differences(a, b) == []  # floats to PROCESS_FLOAT_RTOL, everything else exactly
    assert [r["path_length"] for r in a] == [r["path_length"] for r in b]  # the same paths, bit for bit
    progress = [r.getMessage() for r in caplog.records if r.name == "benchmarks.sweep"]
    assert len(progress) == 2 and progress[-1].startswith("sweep: 2 of 2 tasks (100 %), two_walls/")


def test_bad_sweep_options():
    with pytest.raises(ValueError, match=r"^--workers: must be >= 1, got 0$"):
        planning.main(["--quick", "--workers", "0"])
    with pytest.raises(ValueError, match=r"^--max-iterations: must be >= 1, got 0$"):
        planning.main(["--quick", "--max-iterations", "0"])
    with pytest.raises(ValueError, match=r"^--scheduler and --workers: one or the other"):
        planning.main(["--quick", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"])
