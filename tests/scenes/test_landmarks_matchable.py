"""landmarks.matchable: per-point matchable windows from a COLMAP model's tracks
(scenes.landmarks_matchable), in the scenario, the field build and the exact point cloud."""

from __future__ import annotations

import dataclasses
import math
import os

import numpy as np
import pytest
import yaml

from planner.worlds import load_scenario
from scenes import EXAMPLES_DIR, ScenarioError, build_field, build_world, field_windows
from scenes.colmap import observation_ranges

pytest.importorskip("pycolmap")

EXAMPLE = os.path.join(EXAMPLES_DIR, "colmap_room.yaml")


def test_observation_ranges_exact():
    """Two points, three observations: nearest / farthest observer and the largest angle to the normal."""
    pts = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    centers = np.array([[0.0, 0.0, 2.0], [0.0, 3.0, 3.0], [10.0, 0.0, 5.0]])
    normals = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    lo, hi, spread = observation_ranges(pts, centers, [0, 0, 1], normals)
    np.testing.assert_allclose(lo, [2.0, 5.0])
    np.testing.assert_allclose(hi, [math.sqrt(18.0), 5.0])
    np.testing.assert_allclose(spread, [math.pi / 4, 0.0], atol=1e-12)


def _example(tmp_path, **matchable):
    d = yaml.safe_load(open(EXAMPLE, encoding="utf-8").read())
    d["scene"]["mesh"] = os.path.join(EXAMPLES_DIR, "colmap_room", "room.ply")
    d["landmarks"]["path"] = os.path.join(EXAMPLES_DIR, "colmap_room", "sparse")
    d["landmarks"]["matchable"] = matchable
    p = tmp_path / "ex.yaml"
    p.write_text(yaml.safe_dump(d))
    return load_scenario(p)


def test_windows_from_the_tracks(tmp_path):
    """The windows are the tracks' observed distances scaled by focal ratio / scale_ratio and
    focal ratio x scale_ratio, the cone the observed spread plus the margin; the survey's own
    camera (scale ratio 1, no margin) gets exactly the observed ranges."""
    sc = _example(tmp_path, enabled=True, scale_ratio=2.0, max_angle_deg=30.0, focal_px=200.0)
    w = build_world(sc)
    win = field_windows(sc, w)
    m = w.colmap
    assert win.n == len(w.landmarks) == len(m.points)
    assert np.all(m.observation_focal_px == 400.0)
    np.testing.assert_allclose(win.min_distance, m.observation_min_distance * 0.5 / 2.0, rtol=1e-15)
    np.testing.assert_allclose(win.max_distance, m.observation_max_distance * 0.5 * 2.0, rtol=1e-15)
    np.testing.assert_allclose(win.half_angle, np.minimum(m.observation_spread + math.radians(30.0), math.pi))
    np.testing.assert_array_equal(win.axis, m.normals)
    exact = field_windows(_example(tmp_path, enabled=True, scale_ratio=1.0, max_angle_deg=0.0), w)
    np.testing.assert_array_equal(exact.min_distance, m.observation_min_distance)
    np.testing.assert_array_equal(exact.max_distance, m.observation_max_distance)
    assert field_windows(_example(tmp_path), w) is None  # off by default


def test_field_with_matchable_equals_point_cloud_at_voxel_centres(tmp_path):
    """build_field with landmarks.matchable equals the exact point cloud with the same windows at
    voxel centres; the field's range is the windows' reach (camera.max_range 3.5 m would cut them)."""
    from field import PointCloudInformation
    from field.rotations import yaw_to_matrix
    from scenes import field_normals

    sc = _example(tmp_path, enabled=True, focal_px=200.0)
    sc = dataclasses.replace(sc, field=dataclasses.replace(sc.field, voxel_size=1.0, kernel="position_trace"))
    w = build_world(sc)
    f = build_field(sc, w)
    win = field_windows(sc, w)
    assert f.matchable and f.max_range == pytest.approx(win.reach) and win.reach > 3.5
    rng = np.random.default_rng(0)
    c = f.voxel_centers[rng.choice(f.n_voxels, 40, replace=False)]
    R = yaw_to_matrix(rng.uniform(-math.pi, math.pi, 40))
    pc = PointCloudInformation(w.landmarks, w.camera_sigma, field_normals(sc, w), windows=win)
    want = pc.metric(c, R, f.visibility, metric="position_trace", max_range=win.reach)
    np.testing.assert_allclose(f.metric(c, R), want, rtol=1e-9, atol=1e-12 * np.abs(want).max())
    assert np.any(want > 0)


@pytest.mark.parametrize("matchable, message", [
    ({"scale_ratio": 0.5}, "landmarks.matchable.scale_ratio: must be >= 1.0, got 0.5"),
    ({"max_angle_deg": 181.0}, "landmarks.matchable.max_angle_deg: must be <= 180.0, got 181.0"),
    ({"focal_px": -3.0}, "landmarks.matchable.focal_px: must be >= "),
    ({"enabled": "yes"}, "landmarks.matchable.enabled: "),
    ({"scale": 2.0}, "landmarks.matchable.scale: unknown key"),
])  # fmt: skip
def test_bad_matchable_keys_name_the_key(tmp_path, matchable, message):
    with pytest.raises(ScenarioError) as e:
        _example(tmp_path, **matchable)
    assert str(e.value).startswith(message), str(e.value)


def test_matchable_needs_a_colmap_source_and_a_dense_field(tmp_path):
    d = {"name": "t", "scene": {"builtin": "room", "params": {"size": [6.0, 6.0, 3.0]}},
         "landmarks": {"count": 50, "matchable": {"enabled": True}}, "camera": {"model": "cone"},
         "start": {"position": [1.0, 1.0, 1.5]}, "goal": {"position": [5.0, 5.0, 1.5]}}  # fmt: skip
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(d))
    with pytest.raises(ScenarioError, match=r"^landmarks\.matchable\.enabled: needs landmarks\.source: colmap .*"
                                             r"got source surface$"):  # fmt: skip
        load_scenario(p)
    dd = yaml.safe_load(open(EXAMPLE, encoding="utf-8").read())
    dd["scene"]["mesh"] = os.path.join(EXAMPLES_DIR, "colmap_room", "room.ply")
    dd["landmarks"]["path"] = os.path.join(EXAMPLES_DIR, "colmap_room", "sparse")
    dd["landmarks"]["matchable"] = {"enabled": True}
    dd["field"]["path"] = str(tmp_path / "map.zarr")
    p.write_text(yaml.safe_dump(dd))
    with pytest.raises(ScenarioError, match=r"^landmarks\.matchable\.enabled: the tiled field store \(field\.path\) "
                                             r"is built without matchable windows$"):  # fmt: skip
        load_scenario(p)


def test_build_field_cli_refuses_matchable(tmp_path, capsys):
    """The tiled build (``python -m planner build-field``) has no windows: it refuses them in one line."""
    from planner.cli import main

    d = yaml.safe_load(open(EXAMPLE, encoding="utf-8").read())
    d["scene"]["mesh"] = os.path.join(EXAMPLES_DIR, "colmap_room", "room.ply")
    d["landmarks"]["path"] = os.path.join(EXAMPLES_DIR, "colmap_room", "sparse")
    d["landmarks"]["matchable"] = {"enabled": True}
    p = tmp_path / "m.yaml"
    p.write_text(yaml.safe_dump(d))
    out = tmp_path / "map.zarr"
    assert main(["build-field", str(p), "--out", str(out), "--scheduler", "inline", "--quiet"]) == 1
    assert capsys.readouterr().err == ("error: landmarks.matchable.enabled: the tiled build (build-field) does not "
                                       "support matchable windows; set it to false (or build the dense field)\n")
    assert not out.exists()
