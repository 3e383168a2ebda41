"""Result folders that travel: a folder records every input path absolute, so ``evaluate`` and
``view`` read it after it is moved and from another working folder; ``evaluate``, ``view`` and
``export`` take plan (``run``) and trajectory (``optimize``) folders alike."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import trimesh
import yaml

from planner.cli import main

pytest.importorskip("plotly")

MESH_SCENARIO = {
    "name": "pillar_room",
    "seed": 0,
    "scene": {"mesh": "meshes/pillar.ply"},
    "landmarks": {"source": "surface", "count": 400},
    "camera": {"model": "cone", "half_fov_deg": 45.0, "max_range": 4.0},
    "field": {"voxel_size": 0.5, "lower": [0.0, 0.0, 0.0], "upper": [8.0, 5.0, 2.5]},
    "robot": {"shape": "sphere", "radius": 0.2},
    "start": {"position": [1.0, 2.5, 1.2], "yaw_deg": 90.0},
    "goal": {"position": [7.0, 2.5, 1.2], "yaw_deg": 90.0},
    "planner": {"name": "rrtstar", "space": "xyz_yaw", "time_limit": 20.0, "max_iterations": 60},
    "objective": {"metric": "trace"},
}

TILED = """
name: small_two_walls
seed: 0
scene:
  builtin: two_walls
  params: {length: 8.0, width: 5.0, height: 2.5}
landmarks: {count: 600, textured_only: true}
camera: {model: cone, half_fov_deg: 45.0, max_range: 3.0}
field: {voxel_size: 0.5, path: stores/map.zarr}
robot: {shape: sphere, radius: 0.2, margin: 0.05}
start: {position: [1.0, 1.0, 1.2], yaw_deg: -90.0}
goal: {position: [7.0, 1.0, 1.2], yaw_deg: -90.0}
planner: {name: rrtstar, space: xyz_yaw, time_limit: 20.0, max_iterations: 60, validity_resolution: 0.02}
objective: {information_weight: 1.0, metric: trace}
"""


def _mesh_scenario(folder, **changes):
    (folder / "meshes").mkdir(parents=True)
    floor = trimesh.Trimesh([[0, 0, 0], [8, 0, 0], [8, 5, 0], [0, 5, 0]], [[0, 1, 2], [0, 2, 3]], process=False)
    pillar = trimesh.creation.box(extents=[1.0, 1.0, 2.5])
    pillar.apply_translation([4.0, 2.5, 1.25])
    trimesh.util.concatenate([floor, pillar]).export(folder / "meshes" / "pillar.ply")
    path = folder / "s.yaml"
    path.write_text(yaml.safe_dump({**MESH_SCENARIO, **changes}))
    return path


def _move_and_leave(src, dst, elsewhere, monkeypatch):
    shutil.move(str(src), str(dst))
    elsewhere.mkdir(exist_ok=True)
    monkeypatch.chdir(elsewhere)


@pytest.mark.slow
def test_a_moved_plan_folder_of_a_mesh_scenario_evaluates_and_views(tmp_path, monkeypatch, capsys):
    work = tmp_path / "project"
    monkeypatch.chdir(_mesh_scenario(work).parent)
    assert main(["run", "s.yaml", "--out", "out/plan", "--quiet", "--no-plot"]) == 0
    recorded = yaml.safe_load((work / "out" / "plan" / "scenario.yaml").read_text())
    assert recorded["scene"]["mesh"] == str(work / "meshes" / "pillar.ply")  # absolute
    moved = tmp_path / "archive" / "plan"
    moved.parent.mkdir()
    _move_and_leave(work / "out" / "plan", moved, tmp_path / "elsewhere", monkeypatch)
    assert main(["evaluate", str(moved)]) == 0
    assert json.loads((moved / "localization.json").read_text())["run_id"]
    assert main(["view", str(moved), "--no-field"]) == 0
    assert (moved / "view.html").stat().st_size > 10_000


@pytest.mark.slow
def test_a_moved_plan_folder_of_a_tiled_store_views_with_its_field(tmp_path, monkeypatch, capsys):
    pytest.importorskip("zarr")
    work = tmp_path / "project"
    work.mkdir()
    (work / "tiled.yaml").write_text(TILED)
    monkeypatch.chdir(work)
    assert main(["build-field", "tiled.yaml", "--scheduler", "inline", "--block-voxels", "5", "--quiet"]) == 0
    assert main(["run", "tiled.yaml", "--out", "out/plan", "--quiet", "--no-plot"]) == 0
    recorded = yaml.safe_load((work / "out" / "plan" / "scenario.yaml").read_text())
    assert recorded["field"]["path"] == str(work / "stores" / "map.zarr")  # resolved, absolute
    moved = tmp_path / "archive"
    _move_and_leave(work / "out" / "plan", moved, tmp_path / "elsewhere", monkeypatch)
    capsys.readouterr()
    assert main(["view", str(moved)]) == 0, capsys.readouterr().err
    page = (moved / "view.html").read_text()
    assert "best view" in page.lower() or "field" in page
    assert main(["evaluate", str(moved)]) == 0


@pytest.mark.slow
def test_an_optimize_folder_evaluates_views_and_exports(tmp_path, monkeypatch, capsys):
    # the straight line from start to goal passes beside the pillar
    sides = {"start": {"position": [1.0, 1.0, 1.2], "yaw_deg": 90.0}, "goal": {"position": [7.0, 1.0, 1.2], "yaw_deg": 90.0}}
    monkeypatch.chdir(_mesh_scenario(tmp_path / "project", **sides).parent)
    assert main(["optimize", "s.yaml", "--out", "opt", "--init", "straight", "--max-iterations", "5",
                 "--no-plot"]) == 0  # fmt: skip
    capsys.readouterr()
    assert main(["evaluate", "opt"]) == 0, capsys.readouterr().err
    loc = json.loads((tmp_path / "project" / "opt" / "localization.json").read_text())
    meta = json.loads((tmp_path / "project" / "opt" / "result.json").read_text())
    assert loc["run_id"] == meta["run_id"] and len(loc["per_pose"]["position_error_m"]) >= 61  # 6 m at 0.1 m
    assert main(["view", "opt", "--no-field"]) == 0, capsys.readouterr().err
    page = (tmp_path / "project" / "opt" / "view.html").read_text()
    assert "trajectory" in page and "optimized, straight init" in page
    assert main(["export", "opt", "--format", "tum"]) == 0
    rows = np.loadtxt(tmp_path / "project" / "opt" / "export_tum.txt", comments="#")
    assert rows.shape == (meta["n_samples"], 8)
