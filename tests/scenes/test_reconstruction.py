"""A real map by reconstruction (issue 27): render a survey, reconstruct it with pycolmap, align
it to the world, build a field from it through ``landmarks.source: colmap``; the similarity fit;
the inside-solid filter against a real map's points; bad input."""

from __future__ import annotations

import json
import logging
import os

import numpy as np
import pytest
import yaml

from scenes import EXAMPLES_DIR, build_field, build_world, load_scenario
from scenes.landmarks import reject_inside
from scenes.reconstruction import (
    ReconstructionError,
    SurveyOptions,
    align_to_centers,
    reconstruct_scenario,
    registered_centers,
    umeyama,
)
from scenes.tolerances import LANDMARK_INSIDE_TOL

ROOM = os.path.join(EXAMPLES_DIR, "room.yaml")


def _rotation(axis, deg):
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    t = np.radians(deg)
    return np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K


# ----------------------------------------------------------------------------- alignment
def test_umeyama_recovers_a_known_similarity():
    rng = np.random.default_rng(0)
    world = rng.uniform(-3, 3, (20, 3))
    s, R, t = 0.37, _rotation((1, -2, 0.5), 123.0), np.array([4.0, -1.0, 7.5])
    model = (world - t) @ R / s  # world = s R model + t
    s2, R2, t2 = umeyama(model, world)
    assert abs(s2 - s) < 1e-12 and np.allclose(R2, R, atol=1e-12) and np.allclose(t2, t, atol=1e-12)
    a = align_to_centers(model, world)
    assert a.residuals.max() < 1e-12 and a.inliers.all()
    np.testing.assert_allclose(a.apply(model), world, atol=1e-12)
    np.testing.assert_allclose(a.transform[:3, :3] @ (a.scale * model[0]) + a.transform[:3, 3], world[0], atol=1e-12)


def test_alignment_leaves_out_a_misregistered_image():
    rng = np.random.default_rng(1)
    world = rng.uniform(0, 5, (30, 3))
    model = world * 2.0 + rng.normal(0, 0.002, world.shape)
    model[7] += (3.0, 0.0, 0.0)  # one image 1.5 m off after the alignment
    a = align_to_centers(model, world)
    assert np.flatnonzero(~a.inliers).tolist() == [7]
    assert a.summary()["residual_max_m"] < 0.01 and a.residuals[7] > 1.0
    assert abs(a.scale - 0.5) < 1e-3


def test_degenerate_alignment_names_the_model():
    with pytest.raises(ReconstructionError, match=r"^model: an alignment needs >= 3 registered images"):
        umeyama(np.zeros((2, 3)), np.zeros((2, 3)))
    line = np.outer(np.arange(5.0), [1.0, 2.0, 0.5])
    with pytest.raises(ReconstructionError, match=r"^model: the registered camera centres are degenerate"):
        umeyama(line, line)


def test_a_model_without_registered_images_is_named():
    pycolmap = pytest.importorskip("pycolmap")
    with pytest.raises(ReconstructionError, match=r"^model: the model registers no image$"):
        registered_centers(pycolmap.Reconstruction(), np.zeros((4, 3)))


@pytest.mark.parametrize(("key", "value", "match"), [
    ("n_images", 2, r"^n_images: expected an integer in \[3, 2000\], got 2$"),
    ("width", 0, r"^width: expected an integer in \[16, 4096\], got 0$"),
    ("seed", -1, r"^seed: expected an integer in \[0, 2147483647\], got -1$"),
    ("focal", float("nan"), r"^focal: expected a number > 0 \(px\) or None, got nan$"),
    ("matcher", "vocab", r"^matcher: expected 'exhaustive' or 'sequential', got 'vocab'$"),
    ("facing", "up", r"^facing: expected 'inward' or 'outward', got 'up'$"),
])  # fmt: skip
def test_bad_survey_options_name_the_key(key, value, match):
    with pytest.raises(ReconstructionError, match=match):
        SurveyOptions(**{key: value})


# ----------------------------------------------------------------------------- inside-solid filter
def test_points_a_little_behind_a_wall_are_kept_deep_ones_rejected(tmp_path, caplog):
    """The room's west wall is the slab x in [-0.1, 0]; the furniture box [3, 4] x [2.6, 3.4] x [0, 1].
    Points 2 cm and 4.9 cm behind the wall's face, and 3 cm inside the box's top, are a real
    map's scatter and stay; points 6 cm and more inside every face of a solid are rejected."""
    pts = np.array([
        [-0.02, 3.0, 1.5],   # 2 cm behind the west wall's face: kept
        [-0.049, 2.0, 1.0],  # 4.9 cm: kept
        [3.5, 3.0, 0.97],    # 3 cm below the box's top: kept
        [3.5, 3.0, 0.5],     # the box's centre (0.4 m deep): rejected
        [3.3, 2.9, 0.9],     # 10 cm below the top, 30 cm from the sides: rejected
        [5.0, 3.0, 1.5],     # free: kept
    ])  # fmt: skip
    np.savetxt(tmp_path / "lm.txt", pts)
    d = yaml.safe_load(open(ROOM, encoding="utf-8"))
    d["landmarks"] = {"source": "file", "file": str(tmp_path / "lm.txt")}
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(d))
    with caplog.at_level(logging.WARNING, logger="scenes.landmarks"):
        w = build_world(load_scenario(tmp_path / "s.yaml", world_only=True))
    assert w.n_rejected_landmarks == 2
    np.testing.assert_array_equal(w.landmarks, pts[[0, 1, 2, 5]])
    assert "rejected 2 of 6 more than 0.05 m inside solid obstacles" in caplog.text
    # the strict test rejects every point behind a surface
    _, keep = reject_inside(pts, w.solids, tolerance=0.0)
    np.testing.assert_array_equal(keep, [False, False, False, False, False, True])
    assert LANDMARK_INSIDE_TOL == 0.05
    with pytest.raises(ValueError, match=r"^tolerance: must be a finite number >= 0 \(m\), got -1.0$"):
        reject_inside(pts, w.solids, tolerance=-1.0)


# ----------------------------------------------------------------------------- the pipeline
def _arc_poses(n=12):
    """``n`` cameras 2.5 m in front of the room's textured north wall (y = 6), moving 3 m along
    it, looking at it with a swinging yaw."""
    from tests.scenes.test_render import look_at

    x = np.linspace(3.5, 6.5, n)
    c = np.column_stack([x, np.full(n, 3.5), 1.3 + 0.15 * np.sin(np.arange(n))])
    target = np.column_stack([x + 0.8 * np.sin(1.3 * np.arange(n)), np.full(n, 6.0), np.full(n, 1.4)])
    return look_at(c, target), c


@pytest.fixture(scope="module")
def smoke_map(tmp_path_factory):
    pytest.importorskip("pycolmap")
    out = tmp_path_factory.mktemp("map")
    opts = SurveyOptions(n_images=12, width=160, height=120, seed=0, threads=1)
    report = reconstruct_scenario(ROOM, str(out), opts, poses=_arc_poses())
    return out, report


@pytest.mark.slow
def test_smoke_pipeline_reconstructs_aligns_and_builds_a_field(smoke_map, tmp_path):
    out, report = smoke_map
    assert json.loads((out / "reconstruction.json").read_text()) == report
    assert report["registered_images"] >= 10 and report["points"] >= 100
    assert report["seed"] == 0 and report["pycolmap_version"] and report["camera"]["fx"] == 100.0
    a = report["alignment"]
    assert a["residual_rms_m"] < 0.05 and a["n_inliers"] >= 10
    assert report["surface_distance"]["median_m"] < 0.05
    with np.load(out / "descriptors.npz") as z:
        assert z["descriptors"].shape == (report["points"], 128) and z["descriptors"].dtype == np.uint8
        assert len(z["point3D_ids"]) == report["points"]
    d = yaml.safe_load(open(ROOM, encoding="utf-8"))
    d["landmarks"] = {"source": "colmap", "path": str(out / "sparse"), "min_track_length": 2,
                      "scale": a["landmarks.scale"], "transform": a["landmarks.transform"]}  # fmt: skip
    d["camera"] = {"model": "pinhole", "colmap_camera_id": 1, "max_range": 3.5}
    d["field"] = {"voxel_size": 0.5}
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(d))
    s = load_scenario(tmp_path / "s.yaml", world_only=True)
    assert (s.camera.fx, s.camera.width) == (100.0, 160)
    w = build_world(s)
    assert len(w.landmarks) >= 0.9 * report["points"]  # a few cm behind the wall: kept
    f = build_field(s, w)
    assert np.isfinite(f.metric(np.array([[5.0, 4.0, 1.3]]), np.eye(3)[None], metric="position_trace")).all()


def test_a_survey_that_registers_no_image_is_named(tmp_path):
    pytest.importorskip("pycolmap")
    d = yaml.safe_load(open(ROOM, encoding="utf-8"))
    d["scene"]["params"]["textured_walls"] = []  # nothing to match
    d["landmarks"] = {"count": 200}
    (tmp_path / "bare.yaml").write_text(yaml.safe_dump(d))
    with pytest.raises(ReconstructionError, match=r"^images: no model: pycolmap registered no image of the 12 "
                                                  r"survey images \(SIFT keypoints per image \d+ median"):  # fmt: skip
        reconstruct_scenario(str(tmp_path / "bare.yaml"), str(tmp_path / "out"),
                             SurveyOptions(n_images=12, width=160, height=120, threads=1), poses=_arc_poses())  # fmt: skip
    assert not (tmp_path / "out" / "sparse").exists() and not (tmp_path / "out" / "reconstruction.json").exists()


def test_cli_reports_a_bad_scenario_in_one_line(capsys):
    from scenes.reconstruction import main

    assert main(["--scenario", "no_such_example", "--out", "/tmp/never"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: scenario: no scenario file 'no_such_example'")


def test_path_poses_fly_the_closed_polyline_looking_right_and_ahead():
    from scenes.survey import path_poses

    R, t = path_poses([(0.0, 0.0), (8.0, 0.0), (8.0, 4.0)], spacing=0.5, camera_height=1.2, swing_deg=0.0, seed=1)
    perimeter = 8.0 + 4.0 + np.hypot(8.0, 4.0)
    assert len(t) == round(perimeter / 0.5) and np.all(np.abs(t[:, 2] - 1.2) <= 0.15 + 1e-12)
    np.testing.assert_allclose(np.matmul(R.transpose(0, 2, 1), R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0)
    first = t[:16]  # along the first segment, heading +x
    assert np.allclose(first[:, 1], 0.0) and np.all(np.diff(first[:, 0]) > 0)
    yaw = np.degrees(np.arctan2(R[:16, 1, 2], R[:16, 0, 2]))  # optical axis = third column
    assert np.all(np.abs(yaw - (-60.0)) < 8.0)  # 2 degrees of seeded yaw noise
    with pytest.raises(ValueError, match=r"^waypoints: expected K >= 2 finite \(x, y\) pairs, got shape \(1, 2\)$"):
        path_poses([(0.0, 0.0)])
