"""Trajectory benchmark smoke run (``python -m benchmarks.trajectory --quick``)."""

import json
import math

import pytest

from benchmarks import trajectory


@pytest.mark.timeout(600)
@pytest.mark.slow
def test_quick_run(tmp_path, caplog):
    out = tmp_path / "bench"
    res = trajectory.main(["--quick", "--out", str(out)])
    assert (out / "trajectory.json").is_file() and (out / "trajectory.md").is_file()
    assert not list(out.glob(".*")), "temporary files left behind"
    saved = json.loads((out / "trajectory.json").read_text())
    assert saved["seeds"] == [0] and saved["versions"]["numpy"] and saved["rrt_iterations"] == 300
    rows = saved["rows"]
    assert {r["variant"] for r in rows} == set(trajectory.VARIANTS)
    for r in rows:
        if r["solved"]:
            assert r["loc_samples"] > 5 and 0 <= r["loc_failures"] <= r["loc_samples"]
            assert 0.0 <= r["loc_failure_rate"] <= 1.0 and math.isfinite(r["loc_median"])
    s = res["summary"]["room"]
    assert s["pairs"]["n"] == 1
    sp = s["speed"]
    assert sp["field"]["iterations"] > 0 and sp["ratio_per_iteration"] > 0
    assert sp["field"]["iterations"] <= 5 and sp["pointcloud"]["iterations"] <= 5  # one round of 5
    mm = s["maximin"]
    assert math.isfinite(mm["value"]) and mm["pairs_2x_above_maximin"] in (0, 1)
    assert mm["value"] <= mm["upper_bound"] and mm["pairs_2x_above_upper_bound"] <= mm["pairs_2x_above_maximin"]
    assert (mm["upper_bound_yaw_bins"], mm["upper_bound_subdivision"]) == trajectory.QUICK_BOUND_RESOLUTION
    # the table has one row per variant and one pair row
    md = (out / "trajectory.md").read_text()
    assert md.count("| room |") == len(trajectory.VARIANTS) + 1
    # the same sweep on a 2-worker LocalCluster: the same rows and bounds, timings aside
    from benchmarks._sweep import strip_timing
    from tests.helpers import nested_differences

    with caplog.at_level("INFO", logger="benchmarks.sweep"):
        dask = trajectory.main(["--quick", "--out", str(tmp_path / "dask"), "--workers", "2"])
    assert saved["sweep"] == "serial"
    assert json.loads((tmp_path / "dask" / "trajectory.json").read_text())["sweep"] == "dask:local:2"
    keys = trajectory.TIMING_KEYS
    assert nested_differences(strip_timing(dask["rows"], keys), strip_timing(res["rows"], keys)) == []
    assert nested_differences(strip_timing(dask["summary"], keys), strip_timing(res["summary"], keys)) == []
    progress = [r.getMessage() for r in caplog.records if r.name == "benchmarks.sweep"]
    assert len(progress) == 2 and {p.split(", ")[1].split(" ")[0] for p in progress} == {"room/0", "room/extras"}


def test_tasks_of():
    tasks = trajectory.tasks_of(["room", "two_walls"], [0, 1], 5, 300, (64, 1))
    assert list(tasks) == [("room", 0), ("room", 1), ("room", "extras"), ("two_walls", 0), ("two_walls", 1),
                           ("two_walls", "extras")]  # fmt: skip
    assert tasks[("room", 1)] == ("seed", "room", 1, 300)
    assert tasks[("two_walls", "extras")] == ("extras", "two_walls", 0, 5, 300, (64, 1))
    with pytest.raises(ValueError, match=r"^--rrt-iterations: must be >= 1, got 0$"):
        trajectory.main(["--quick", "--rrt-iterations", "0"])


def test_summary_logic():
    def row(variant, info_min, length, loc, fail, **kw):
        return dict(scenario="s", seed=0, variant=variant, solved=True, information_min=info_min, path_length=length,
                    loc_median=loc, loc_failure_rate=fail, optimization_time=1.0, limits_ok=True, **kw)

    rows = [row("rrtstar", 1.0, 10.0, 0.02, 0.1), row("opt_rrtstar", 3.0, 11.0, 0.01, 0.0),
            row("smooth_rrtstar", 1.2, 9.0, 0.03, 0.2), row("opt_straight", 2.0, 9.5, 0.02, 0.0)]
    s = trajectory.summarize(rows, {}, {"s": {"value": 2.0, "upper_bound": 2.5}})["s"]
    p = s["pairs"]
    assert (p["n"], p["min_ge_rrtstar"], p["loc_median_le_rrtstar"], p["loc_failure_le_rrtstar"]) == (1, 1, 1, 1)
    assert p["min_2x_smooth"] == 1 and p["median_min_ratio_vs_smooth"] == pytest.approx(2.5)
    assert s["maximin"]["pairs_2x_above_maximin"] == 1  # 2 x 1.2 > 2.0
    assert s["maximin"]["pairs_2x_above_upper_bound"] == 0  # 2 x 1.2 < 2.5
