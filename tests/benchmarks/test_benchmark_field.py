"""Smoke test of benchmarks/field_vs_pointcloud.py (issue 3): quick mode, in-process.

Checks that the JSON has the expected structure and sane positive numbers, and that the
benchmark's own consistency guard (field == point cloud with the same smooth model at voxel
centers) passed, i.e. that it timed a correct computation. No timing is asserted: the quick
sizes and a shared machine make timings meaningless here.
"""

from __future__ import annotations

import importlib.util
import json
import math
import os

import pytest

from tests.helpers import ROOT as HELPERS_ROOT

ROOT = str(HELPERS_ROOT)
SCRIPT = os.path.join(ROOT, "benchmarks", "field_vs_pointcloud.py")


def _load():
    spec = importlib.util.spec_from_file_location("field_vs_pointcloud", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    mod = _load()
    out = tmp_path_factory.mktemp("bench") / "results.json"
    plot = out.with_suffix(".png")
    rc = mod.main(["--quick", "--quiet", "--out", str(out), "--plot", str(plot)])
    with open(out) as fh:
        res = json.load(fh)
    return mod, rc, res, out, plot


def _positive(x):
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


@pytest.mark.timeout(120)
@pytest.mark.slow
def test_quick_mode_runs_and_writes(quick):
    mod, rc, res, out, plot = quick
    assert rc == 0
    assert os.path.getsize(plot) > 1000
    assert not [p for p in os.listdir(out.parent) if p.startswith(".bench-")], "temp file left behind"
    for key in ("schema_version", "settings", "machine", "table1", "incremental", "sweeps", "reference", "targets"):
        assert key in res, key
    assert res["settings"]["mode"] == "quick"
    assert res["targets_apply"] is False
    m = res["machine"]
    for key in ("platform", "cpu_model", "cpu_count", "numba_num_threads", "python", "numpy", "numba"):
        assert m[key], key
    assert res["settings"]["seed"] == mod.SETTINGS_FULL["seed"]


@pytest.mark.slow
def test_quick_mode_numbers_are_sane(quick):
    _, _, res, _, _ = quick
    t1 = res["table1"]
    for kernel in ("trace", "info"):
        b = t1["build"][kernel]
        assert _positive(b["min_s"]) and b["min_s"] <= b["median_s"]
        assert len(b["times_s"]) == res["settings"]["repeats"] >= 3
        assert _positive(b["pairs_per_s"])
    for name in ("trace_nearest", "trace_trilinear", "info_logdet_nearest", "info_logdet_trilinear",
                 "info_matrix_nearest", "info_matrix_trilinear"):  # fmt: skip
        assert _positive(t1["field_query"][name]["poses_per_s"]), name
    for name in ("trace_cone", "trace_smooth", "info_logdet_smooth", "info_logdet_cone"):
        v = t1["pointcloud_query"][name]
        assert _positive(v["poses_per_s"]) and 0 < v["n_poses"] <= t1["n_poses"], name
    mem = t1["memory"]
    assert mem["trace_numbers_per_voxel"] == 10 and mem["info_numbers_per_voxel"] == 210
    assert mem["trace_field_bytes"] == t1["n_voxels"] * 10 * 8
    assert mem["info_field_bytes"] == t1["n_voxels"] * 210 * 8
    assert mem["landmarks_bytes"] == t1["n_landmarks"] * 3 * 8
    for v in t1["single_pose"].values():
        assert _positive(v["median_us"]) and v["min_us"] <= v["median_us"]
    for v in t1["speedup_field_vs_pointcloud"].values():
        assert _positive(v)
    for name in ("trace", "info", "trace_max_range", "info_max_range"):
        assert _positive(res["incremental"][name]["min_s"]), name
        assert _positive(res["incremental"][name]["rebuild_over_add"]), name
    assert res["incremental"]["trace"]["max_rel_diff_vs_rebuild"] < 1e-9
    sw = res["sweeps"]
    assert [r["n_landmarks"] for r in sw["landmarks"]["rows"]] == res["settings"]["sweep_landmarks"]
    assert [r["voxel_size"] for r in sw["voxels"]["rows"]] == res["settings"]["sweep_voxel_sizes"]
    for r in sw["landmarks"]["rows"] + sw["voxels"]["rows"]:
        assert _positive(r["trace_build"]["full_build_s"]) and _positive(r["info_build"]["full_build_s"])
        assert _positive(r["trace_query_nearest"]["s_per_pose"])
    assert math.isfinite(sw["landmarks"]["speedup_loglog_slope"])
    ref = res["reference"]
    for name, v in ref["vs_cpp"].items():
        assert _positive(v["ours"]), name
    assert ref["memory_trace_bytes"] == ref["n_voxels"] * 10 * 8
    names = {t["name"] for t in res["targets"]}
    assert names == set(_load().TARGETS)
    for t in res["targets"]:
        assert isinstance(t["pass"], bool) and t["op"] in ("<=", ">=")


@pytest.mark.slow
def test_benchmark_times_a_correct_computation(quick):
    """The guard: field and point cloud (same smooth model) agree at voxel centers."""
    _, _, res, _, _ = quick
    c = res["table1"]["consistency"]
    assert c["ok"]
    assert c["n_poses"] > 0
    for key in ("trace_nearest_max_rel_err", "trace_trilinear_max_rel_err", "info_nearest_max_rel_err",
                "info_trilinear_max_rel_err"):  # fmt: skip
        assert c[key] <= c["rtol"], key
    assert c["logdet_same_finiteness"] and c["logdet_n_finite"] > 0


def test_wall_landmarks_lie_on_the_walls():
    import numpy as np

    mod = _load()
    rng = np.random.default_rng(1)
    lo, hi = np.array([0.0, 0.0, 0.0]), np.array([5.0, 2.0, 3.0])
    p = mod.wall_landmarks(rng, 20000, lo, hi)
    on_x = np.isclose(p[:, 0], lo[0]) | np.isclose(p[:, 0], hi[0])
    on_y = np.isclose(p[:, 1], lo[1]) | np.isclose(p[:, 1], hi[1])
    assert np.all(on_x | on_y)
    assert np.all((p >= lo) & (p <= hi))
    # area weighting: x walls have area 2*3 each, y walls 5*3 each -> fraction on x walls 2/7
    assert abs(on_x.mean() - 2.0 / 7.0) < 0.02
