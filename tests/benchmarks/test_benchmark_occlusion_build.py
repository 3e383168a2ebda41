"""benchmarks/occlusion_build.py: a quick smoke run and its argument checks."""

from __future__ import annotations

import json

import numpy as np
import pytest

from benchmarks import occlusion_build as ob
from field._k_common import MIN_D2


@pytest.mark.slow
def test_quick_run_smoke(tmp_path):
    out = tmp_path / "occ.json"
    ob.main(["--quick", "--out", str(out)])
    res = json.loads(out.read_text())
    assert res["benchmark"] == "occlusion_build" and res["settings"]["quick"] is True
    assert list(res["scenes"]) == ["two_walls"]
    assert -1.0 <= res["scenes"]["two_walls"]["spearman_exact_without_vs_with_occlusion"] <= 1.0
    scene = res["scenes"]["two_walls"]
    row = scene["voxel_sizes"]["1"]
    assert row["verdict"] in ("helps", "hurts", "neutral")
    for key in ("plain", "occlusion"):
        assert -1.0 <= row[key]["spearman"] <= 1.0 and row[key]["pairs"] == 30
        assert row[key]["build_s"] > 0
    assert "rays" not in row["plain"]
    # the per-ray pass casts the same rays and builds the same field (the packets are only faster)
    assert row["per_ray"]["rays"] == row["occlusion"]["rays"] and row["per_ray"]["same_field"] is True
    assert res["rays_per_s_per_ray_pass"] == pytest.approx(row["per_ray"]["rays"] / row["per_ray"]["ray_s"], rel=1e-12)
    assert len(res["load_average"]["start"]) == 3
    # one ray per voxel-landmark pair in range (two_walls culls no back faces)
    from scenes import build_world

    sc = ob._scenario("two_walls", 1.0, True)
    assert not sc.field.cull_backfaces
    world = build_world(sc)
    lo, hi = world.bounds
    axes = [lo[a] + (np.arange(int(np.ceil((hi[a] - lo[a]) / 1.0 - 1e-9))) + 0.5) for a in range(3)]
    centers = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    assert len(centers) == row["voxels"]
    d2 = ((world.landmarks[None] - centers[:, None]) ** 2).sum(-1)
    rmax = sc.field.max_range if sc.field.max_range is not None else sc.camera.max_range
    in_range = (d2 >= sc.camera.min_range**2) & (d2 <= rmax**2) & (d2 >= MIN_D2)
    assert row["occlusion"]["rays"] == int(in_range.sum())
    assert res["rays_per_s"] == pytest.approx(row["occlusion"]["rays"] / row["occlusion"]["ray_s"], rel=1e-12)


@pytest.mark.parametrize("args, msg", [(["--poses", "2"], "--poses: must be >= 3, got 2"),
                                       (["--voxel-sizes", "0"], "--voxel-sizes: must be > 0, got [0.0]")])
def test_bad_arguments_refused(args, msg, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        ob.main([*args, "--out", str(tmp_path / "x.json")])
    assert exc.value.code == 2
    assert msg in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()


def _run(errors, exact_mean, exact_min=1.0, length=10.0):
    return {"seed": 0, "solved": True, "loc_errors": errors, "exact_mean": exact_mean, "exact_min": exact_min,
            "path_length": length}


def test_plan_summary_pools_the_localizer_and_skips_unsolved_runs():
    runs = [_run([0.1, None, 0.3], 100.0, 2.0), _run([0.2, 0.4], 300.0, 4.0), {"seed": 2, "solved": False}]
    s = ob._plan_summary(runs)
    assert s["solved"] == 2 and s["runs"] == 3 and s["loc_samples"] == 5
    assert s["loc_failure_rate"] == 0.2
    assert s["loc_median"] == pytest.approx(0.25) and s["exact_mean"] == 200.0 and s["exact_min"] == 3.0
    assert ob._plan_summary([{"seed": 0, "solved": False}])["loc_failure_rate"] is None


@pytest.mark.parametrize("plain, occl, verdict", [
    ({"loc_failure_rate": 0.10, "exact_mean": 100.0}, {"loc_failure_rate": 0.05, "exact_mean": 90.0}, "helps"),
    ({"loc_failure_rate": 0.05, "exact_mean": 100.0}, {"loc_failure_rate": 0.10, "exact_mean": 200.0}, "hurts"),
    ({"loc_failure_rate": 0.05, "exact_mean": 100.0}, {"loc_failure_rate": 0.055, "exact_mean": 106.0}, "helps"),
    ({"loc_failure_rate": 0.05, "exact_mean": 100.0}, {"loc_failure_rate": 0.05, "exact_mean": 94.0}, "hurts"),
    ({"loc_failure_rate": 0.05, "exact_mean": 100.0}, {"loc_failure_rate": 0.05, "exact_mean": 104.0}, "neutral"),
    ({"loc_failure_rate": None, "exact_mean": None}, {"loc_failure_rate": None, "exact_mean": None}, "neutral"),
])  # fmt: skip
def test_plan_verdict_localizer_first_then_information(plain, occl, verdict):
    assert ob._plan_verdict(plain, occl) == verdict


@pytest.mark.parametrize("args, msg", [(["--seeds", "0"], "--seeds: must be >= 1, got 0"),
                                       (["--max-iterations", "0"], "--max-iterations: must be >= 1, got 0"),
                                       (["--voxel-sizes", "-1"], "--voxel-sizes: must be > 0, got [-1.0]")])
def test_bad_planning_arguments_refused(args, msg, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        ob.main(["--plan", *args, "--out", str(tmp_path / "x.json")])
    assert exc.value.code == 2
    assert msg in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()
