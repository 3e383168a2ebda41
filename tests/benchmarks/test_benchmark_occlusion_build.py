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
