"""Real maps (issue 14): COLMAP models through pycolmap, PLY point clouds, landmarks.scale /
transform, the camera from the model, the example made by scenes.survey, and bad input."""

from __future__ import annotations

import logging
import os
import shutil
import sys

import numpy as np
import pytest
import trimesh
import yaml

from planner.worlds import load_scenario
from scenes import EXAMPLES_DIR, ScenarioError, build_field, build_world, load_landmarks
from scenes.colmap import ColmapError, check_similarity, load_colmap

pycolmap = pytest.importorskip("pycolmap")

EXAMPLE = os.path.join(EXAMPLES_DIR, "colmap_room.yaml")
MODEL = os.path.join(EXAMPLES_DIR, "colmap_room", "sparse")


def _synth(num_points=60, noise=True, seed=3):
    pycolmap.set_random_seed(seed)
    o = pycolmap.SyntheticDatasetOptions()
    o.num_points3D = num_points
    o.num_frames_per_rig = 6
    rec = pycolmap.synthesize_dataset(o)
    if noise:
        n = pycolmap.SyntheticNoiseOptions()
        n.point2D_stddev = 1.0
        pycolmap.synthesize_noise(n, rec)
        rec.update_point_3d_errors()
    # drop some observations so that track lengths differ
    for k, pid in enumerate(sorted(rec.points3D.keys())):
        elems = rec.points3D[pid].track.elements
        for e in elems[: k % 5]:
            rec.delete_observation(e.image_id, e.point2D_idx)
    return rec


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    root = tmp_path_factory.mktemp("colmap")
    rec = _synth()
    out = {}
    for kind in ("bin", "txt"):
        d = root / kind
        d.mkdir()
        (rec.write_binary if kind == "bin" else rec.write_text)(str(d))
        out[kind] = d
        old = root / f"old_{kind}"  # the older format: no rigs, no frames
        shutil.copytree(d, old)
        for name in ("rigs", "frames"):
            (old / f"{name}.{kind}").unlink()
        out[f"old_{kind}"] = old
    out["rec"] = pycolmap.Reconstruction(str(out["bin"]))
    out["root"] = root
    return out


def _direct(rec):
    """Points, track lengths, errors and normals computed directly from pycolmap's objects."""
    ids = sorted(rec.points3D.keys())
    pts, tl, err, nrm = [], [], [], []
    for pid in ids:
        p = rec.points3D[pid]
        pts.append(p.xyz)
        tl.append(p.track.length())
        err.append(p.error)
        d = [rec.images[e.image_id].projection_center() - p.xyz for e in p.track.elements]
        d = np.array([v / np.linalg.norm(v) for v in d]).mean(axis=0)
        nrm.append(d / np.linalg.norm(d))
    return np.array(ids), np.array(pts), np.array(tl), np.array(err), np.array(nrm)


@pytest.mark.parametrize("kind", ["bin", "txt", "old_bin", "old_txt"])
def test_model_loads_as_computed_from_pycolmap_objects(models, kind):
    ids, pts, tl, err, nrm = _direct(models["rec"])
    m = load_colmap(models[kind], min_track_length=1)
    np.testing.assert_array_equal(m.point_ids, ids)
    np.testing.assert_allclose(m.points, pts, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(m.track_lengths, tl)
    np.testing.assert_allclose(m.errors, err, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(m.normals, nrm, atol=1e-9)
    assert len(set(tl)) > 1 and err.max() > 0.1  # the filters below have something to drop
    rec = models["rec"]
    assert sorted(m.cameras) == sorted(rec.cameras.keys())
    c = m.cameras[1]
    assert (c.fx, c.cx, c.width) == (rec.cameras[1].focal_length_x, rec.cameras[1].principal_point_x,
                                     rec.cameras[1].width)  # fmt: skip
    np.testing.assert_allclose(m.camera_centers[0], rec.images[int(m.image_ids[0])].projection_center())


def test_filters_drop_exactly_what_they_should(models):
    _, pts, tl, err, _ = _direct(models["rec"])
    for k in (1, 9, 10, 12):
        for e in (None, 0.5, 1.0, 3.0):
            keep = (tl >= k) & (True if e is None else err <= e)
            if not keep.any():
                continue
            m = load_colmap(models["bin"], min_track_length=k, max_reprojection_error=e)
            np.testing.assert_allclose(m.points, pts[keep], atol=1e-12)
            assert m.n_dropped_track == int((tl < k).sum())
            assert m.n_dropped_error == int(((tl >= k) & ~keep).sum())
    assert 0 < (tl >= 10).sum() < len(tl) and 0 < (err <= 1.0).sum() < len(err)


def test_transform_is_applied_as_documented(models):
    base = load_colmap(models["bin"], min_track_length=1)
    th = 0.7
    R = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1.0]])
    T = np.eye(4)
    T[:3, :3] = 1.5 * R  # a similarity: scale times rotation
    T[:3, 3] = [3.0, -2.0, 0.5]
    m = load_colmap(models["bin"], min_track_length=1, scale=0.2, transform=T)
    # scale first, then transform
    np.testing.assert_allclose(m.points, (0.2 * base.points) @ T[:3, :3].T + T[:3, 3], atol=1e-12)
    np.testing.assert_allclose(m.camera_centers, (0.2 * base.camera_centers) @ T[:3, :3].T + T[:3, 3], atol=1e-12)
    np.testing.assert_allclose(m.normals, base.normals @ R.T, atol=1e-12)
    np.testing.assert_array_equal(m.errors, base.errors)
    with pytest.raises(ValueError, match="not a similarity"):
        check_similarity(np.diag([1.0, 2.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match="not a similarity"):
        check_similarity(np.diag([1.0, 1.0, -1.0, 1.0]))  # a reflection


def test_missing_pycolmap_names_the_extra(models, monkeypatch):
    monkeypatch.setitem(sys.modules, "pycolmap", None)
    with pytest.raises(ImportError, match=r"\.\[colmap\]"):
        load_colmap(models["bin"])


# ----------------------------------------------------------------------------- the scenario
def _yaml(tmp_path, landmarks, camera=None, field=None):
    d = {
        "name": "t", "scene": {"builtin": "room", "params": {"size": [6.0, 6.0, 3.0]}},
        "landmarks": landmarks, "camera": camera or {"model": "cone"}, "field": field or {"voxel_size": 0.5},
        "start": {"position": [1.0, 1.0, 1.5]}, "goal": {"position": [5.0, 5.0, 1.5]},
    }  # fmt: skip
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(d))
    return p


def _example_dict():
    return yaml.safe_load(open(EXAMPLE, encoding="utf-8").read())


def _load_example_with(tmp_path, mutate):
    d = _example_dict()
    d["scene"]["mesh"] = os.path.join(EXAMPLES_DIR, "colmap_room", "room.ply")
    d["landmarks"]["path"] = MODEL
    mutate(d)
    p = tmp_path / "ex.yaml"
    p.write_text(yaml.safe_dump(d))
    return load_scenario(p)


BAD = [
    (lambda d: d["landmarks"].update(path="nowhere"), r"^landmarks\.path: folder not found"),
    (lambda d: d["landmarks"].update(path="."), r"^landmarks\.path: not a COLMAP model"),
    (lambda d: d["landmarks"].update(min_track_length=10_000), r"^landmarks\.min_track_length: no point .* left"),
    (lambda d: d["landmarks"].update(max_reprojection_error=1e-9), r"^landmarks\.max_reprojection_error: no point"),
    (lambda d: d["landmarks"].update(scale=0.0), r"^landmarks\.scale: must be > 0"),
    (lambda d: d["landmarks"].update(scale=-2.0), r"^landmarks\.scale: must be > 0"),
    (lambda d: d["landmarks"]["transform"][0].__setitem__(0, 3.0), r"^landmarks\.transform: not a similarity"),
    (lambda d: d["landmarks"].update(transform=[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]]),
     r"^landmarks\.transform: last row"),
    (lambda d: d["camera"].update(colmap_camera_id=7), r"^camera\.colmap_camera_id: no camera 7 .* camera ids \[1\]"),
    (lambda d: d["camera"].update(model="cone"), r"^camera\.colmap_camera_id: needs camera\.model: pinhole"),
    (lambda d: d["camera"].update(fx=100.0), r"^camera\.fx: differs from camera 1"),
    (lambda d: d["landmarks"].update(source="surface"), r"^landmarks\.path: only used with landmarks\.source: colmap"),
    (lambda d: d["landmarks"].pop("path"), r"^landmarks\.path: required when landmarks\.source is colmap"),
]


@pytest.mark.parametrize("mutate,match", BAD, ids=[m for _, m in BAD])
def test_bad_input_names_the_key(tmp_path, mutate, match):
    with pytest.raises(ScenarioError, match=match):
        _load_example_with(tmp_path, mutate)


def test_corrupt_model_files_name_the_key(tmp_path):
    for name, data in (("points3D.bin", b"garbage\n"), ("images.bin", b"\x01\x00\x00\x00\x00\x00\x00\x00abc"),
                       ("cameras.bin", b"")):  # fmt: skip
        d = tmp_path / name
        shutil.copytree(MODEL, d)
        (d / name).write_bytes(data)
        with pytest.raises(ScenarioError, match=r"^landmarks\.path: (corrupt|cannot read) COLMAP model"):
            _load_example_with(tmp_path, lambda x, d=d: x["landmarks"].update(path=str(d)))
    d = tmp_path / "txt"
    shutil.copytree(MODEL, d)
    rec = pycolmap.Reconstruction(str(d))
    for f in os.listdir(d):
        os.remove(d / f)
    rec.write_text(str(d))
    (d / "points3D.txt").write_text("1 not numbers at all\n")
    with pytest.raises(ScenarioError, match=r"^landmarks\.path: (corrupt|cannot read) COLMAP model"):
        _load_example_with(tmp_path, lambda x: x["landmarks"].update(path=str(d)))


def test_camera_from_model_and_distortion_warning(tmp_path, models, caplog):
    s = load_scenario(EXAMPLE)
    assert (s.camera.fx, s.camera.fy, s.camera.cx, s.camera.cy, s.camera.width, s.camera.height) == (
        400.0, 400.0, 320.0, 240.0, 640, 480)  # fmt: skip
    assert abs(s.camera.sigma() - 1.0 / 400.0) < 1e-15
    # the synthesized model's SIMPLE_RADIAL camera: pinhole part taken, k ignored with a warning
    p = _yaml(tmp_path, {"source": "colmap", "path": str(models["bin"]), "min_track_length": 1},
              camera={"model": "pinhole", "colmap_camera_id": 2})  # fmt: skip
    with caplog.at_level(logging.WARNING):
        s2 = load_scenario(p, check_world=False)
    assert s2.camera.fx == 1280.0 and s2.camera.width == 1024
    assert "distortion parameters [0.05] are ignored" in caplog.text


def test_example_world_field_and_round_trip(tmp_path):
    from scenes import dump_scenario

    s = load_scenario(EXAMPLE)
    w = build_world(s)
    assert w.colmap is not None and len(w.landmarks) == len(w.landmark_normals) > 1000
    assert np.all(w.colmap.track_lengths >= 3) and np.all(w.colmap.errors <= 2.0)
    np.testing.assert_allclose(np.linalg.norm(w.landmark_normals, axis=1), 1.0)
    # the transform brings the model back to the mesh's metric frame: landmarks lie on the walls
    from scenes.reconstruction import surface_distances

    assert np.median(surface_distances(w.landmarks, w.mesh)) < 0.01
    f = build_field(s, w)
    assert f.normals is not None if hasattr(f, "normals") else True
    dump_scenario(s, tmp_path / "copy.yaml")
    assert load_scenario(tmp_path / "copy.yaml") == s


def test_committed_model_is_the_recorded_reconstruction():
    """The example's model is the reconstruction its reconstruction.json describes (made by
    scenes.reconstruction), and the YAML's scale and transform are that record's alignment."""
    import json

    rec = json.load(open(os.path.join(EXAMPLES_DIR, "colmap_room", "reconstruction.json"), encoding="utf-8"))
    m = load_colmap(MODEL, min_track_length=1)
    assert len(m.points) == rec["points"] and len(m.image_ids) == rec["registered_images"]
    assert m.cameras[1].pinhole() == {k: rec["camera"][k] for k in ("fx", "fy", "cx", "cy", "width", "height")}
    d = _example_dict()
    assert d["landmarks"]["scale"] == rec["alignment"]["landmarks.scale"]
    assert d["landmarks"]["transform"] == rec["alignment"]["landmarks.transform"]


def test_simulated_survey_round_trips_through_a_model(tmp_path):
    from scenes.survey import simulate_survey, write_survey

    sv = simulate_survey(n_images=30)
    scale, T = write_survey(sv, tmp_path)
    a = load_colmap(tmp_path / "sparse", min_track_length=1, scale=scale, transform=T)
    np.testing.assert_array_equal(a.point_ids, sv.landmark_ids + 1)
    np.testing.assert_allclose(a.points, sv.points, atol=1e-9)


def test_example_plans(tmp_path):
    from planner import plan

    r = plan(EXAMPLE, time_limit=1.0, max_iterations=300, seed=1)
    assert r.solved


# ----------------------------------------------------------------------------- point clouds
def test_ply_point_cloud_written_by_trimesh_loads_the_same_points(tmp_path):
    rng = np.random.default_rng(0)
    p = rng.uniform([0.5, 0.5, 0.5], [5.5, 5.5, 2.5], (200, 3))
    trimesh.PointCloud(p).export(tmp_path / "pc.ply")
    got = load_landmarks(tmp_path / "pc.ply")
    np.testing.assert_array_equal(got, p.astype(np.float32).astype(np.float64))  # PLY stores float32
    s = load_scenario(_yaml(tmp_path, {"source": "file", "file": "pc.ply"}))
    np.testing.assert_array_equal(build_world(s).landmarks, got)
    s = load_scenario(_yaml(tmp_path, {"source": "file", "file": "pc.ply"},
                            field={"voxel_size": 0.5, "cull_backfaces": True}))  # fmt: skip
    with pytest.raises(ScenarioError, match="^field.cull_backfaces: needs landmark normals"):
        build_field(s, build_world(s))


def test_ply_normals_and_transform_reach_the_field(tmp_path):
    rng = np.random.default_rng(1)
    p = rng.uniform([0.5, 0.5, 0.5], [5.5, 5.5, 2.5], (50, 3))
    n = rng.normal(size=(50, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    lines = ["ply", "format ascii 1.0", "element vertex 50"] + [f"property double {k}" for k in
                                                                ("x", "y", "z", "nx", "ny", "nz")]  # fmt: skip
    lines += ["end_header"] + [" ".join(f"{v:.17g}" for v in row) for row in np.hstack([p, 2 * n])]
    (tmp_path / "pcn.ply").write_text("\n".join(lines) + "\n")
    T = [[0.0, -1.0, 0.0, 6.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0, 0, 0, 1]]
    s = load_scenario(_yaml(tmp_path, {"source": "file", "file": "pcn.ply", "transform": T},
                            field={"voxel_size": 0.5, "cull_backfaces": True}))  # fmt: skip
    w = build_world(s)
    A = np.array(T)[:3, :3]
    np.testing.assert_allclose(w.landmarks, p @ A.T + [6.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(w.landmark_normals, n @ A.T, atol=1e-12)
    build_field(s, w)


def test_las_needs_laspy_or_reads(tmp_path):
    (tmp_path / "x.las").write_bytes(b"LASF" + b"\0" * 300)
    try:
        import laspy  # noqa: F401
    except ImportError:
        with pytest.raises(ValueError, match="needs the optional package laspy"):
            load_landmarks(tmp_path / "x.las")
    else:  # pragma: no cover - laspy not in the test extra
        with pytest.raises(ValueError, match="cannot read landmark file"):
            load_landmarks(tmp_path / "x.las")


def test_colmap_error_is_a_value_error():
    e = ColmapError("path", "x")
    assert isinstance(e, ValueError) and e.key == "path" and str(e) == "path: x"


def test_quiet_colmap_logs_hides_glog_info_and_restores_the_level(capfd, caplog):
    """COLMAP's INFO lines (written by glog to the process's stderr) are off inside the block,
    its warnings stay, the previous level comes back; with scenes at DEBUG they stay on."""
    import logging

    pycolmap = pytest.importorskip("pycolmap")
    from scenes.colmap import quiet_colmap_logs

    saved = pycolmap.logging.minloglevel
    pycolmap.logging.minloglevel = 0  # glog's default: INFO lines printed (the reason for the context)
    try:
        with quiet_colmap_logs():
            assert pycolmap.logging.minloglevel == 1
            pycolmap.logging.info("probe-info-inside")
            pycolmap.logging.warning("probe-warning-inside")
        assert pycolmap.logging.minloglevel == 0
        pycolmap.logging.info("probe-info-after")
        with caplog.at_level(logging.DEBUG, logger="scenes.colmap"), quiet_colmap_logs():
            pycolmap.logging.info("probe-info-debug")
    finally:
        pycolmap.logging.minloglevel = saved
    err = capfd.readouterr().err
    assert "probe-info-inside" not in err and "probe-warning-inside" in err
    assert "probe-info-after" in err and "probe-info-debug" in err
