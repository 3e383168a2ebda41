"""The real localizer: a map with descriptors from a pycolmap reconstruction of rendered images,
SIFT + ratio-test matching + RANSAC PnP along a path, ``localization.json`` and the TUM files
(evo's APE on them equals ours), and bad input (a pose inside a wall, a map without
descriptors, an unknown localizer name)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

pycolmap = pytest.importorskip("pycolmap")

from planner.worlds import load_scenario  # noqa: E402
from scenes import build_world  # noqa: E402
from scenes.render import Intrinsics, Renderer  # noqa: E402
from tests.helpers import ROOT  # noqa: E402

ROOM = str(ROOT / "scenes" / "examples" / "room.yaml")
SMALL = Intrinsics(fx=80.0, fy=80.0, cx=80.0, cy=60.0, width=160, height=120)


def _look(c, target):
    """``R_world_cam`` of a camera at ``c`` looking at ``target`` (x right, y down, z forward)."""
    d = np.asarray(target, dtype=np.float64) - c
    d /= np.linalg.norm(d)
    x = np.cross(d, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(d, x), d])


def _survey(n=12):
    """Camera poses 2.3-2.9 m from the textured west wall of the room, looking at it: a zigzag
    (y from 1.8 to 4.2 m, x and z alternating out of step) so that the centres span 3D (the similarity
    to the world is well determined)."""
    ys = np.linspace(1.8, 4.2, n)
    alt = np.arange(n) % 2
    c = np.column_stack([2.3 + 0.6 * alt, ys, 1.0 + 0.5 * ((np.arange(n) // 2) % 2)])
    R = np.array([_look(p, [0.0, 3.0 + 0.3 * (p[1] - 3.0), 1.3]) for p in c])
    return R, c


def _umeyama(src, dst):
    """4x4 similarity ``T`` with ``dst ~ s R src + t`` (least squares)."""
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    U, S, Vt = np.linalg.svd(b.T @ a / len(src))
    E = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ E @ Vt
    s = np.trace(np.diag(S) @ E) / (a**2).sum(axis=1).mean()
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = s * R, md - s * R @ ms
    return T


def _reconstruct(world, folder):
    """Render the survey, reconstruct it with pycolmap (pinhole camera fixed) into ``folder``
    (``images/``, ``database.db``, ``sparse/0``); returns ``(model path, database, transform)``."""
    R, c = _survey()
    images = Renderer(world).render(R, c, SMALL)
    img_dir = os.path.join(folder, "images")
    os.makedirs(img_dir)
    for i, im in enumerate(images):
        pycolmap.Bitmap.from_array(im).write(os.path.join(img_dir, f"{i:03d}.png"))
    db = os.path.join(folder, "database.db")
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "PINHOLE"
    reader.camera_params = f"{SMALL.fx},{SMALL.fy},{SMALL.cx},{SMALL.cy}"
    ext = pycolmap.FeatureExtractionOptions()
    ext.num_threads = 1
    pycolmap.extract_features(db, img_dir, camera_mode=pycolmap.CameraMode.SINGLE, reader_options=reader,
                              extraction_options=ext, device=pycolmap.Device.cpu)  # fmt: skip
    pycolmap.match_exhaustive(db, device=pycolmap.Device.cpu)
    opts = pycolmap.IncrementalPipelineOptions()
    opts.ba_refine_focal_length = opts.ba_refine_principal_point = opts.ba_refine_extra_params = False
    opts.random_seed, opts.num_threads = 0, 1
    sparse = os.path.join(folder, "sparse")
    os.makedirs(sparse)
    recs = pycolmap.incremental_mapping(db, img_dir, sparse, opts)
    rec = max(recs.values(), key=lambda r: r.num_reg_images())
    names = {f"{i:03d}.png": i for i in range(len(c))}
    reg = sorted(rec.images.values(), key=lambda im: im.name)
    model_c = np.array([im.projection_center() for im in reg])
    true_c = c[[names[im.name] for im in reg]]
    return os.path.join(sparse, str(max(recs, key=lambda k: recs[k].num_reg_images()))), db, _umeyama(model_c, true_c)


@pytest.fixture(scope="module")
def world():
    return build_world(load_scenario(ROOM))


@pytest.fixture(scope="module")
def recon(world, tmp_path_factory):
    """``(model path, database, transform)`` of the test map (12 images of 160x120, seconds)."""
    return _reconstruct(world, str(tmp_path_factory.mktemp("recon")))


@pytest.fixture(scope="module")
def fmap(recon):
    from scenes.feature_map import feature_map_from_colmap

    model, db, T = recon
    return feature_map_from_colmap(model, db, transform=T)


def _poses_between():
    """Four poses between the survey's, looking at the wall."""
    R, c = _survey()
    mid = (c[2:10:2] + c[3:11:2]) / 2 + np.array([0.1, 0.0, 0.0])
    return np.array([_look(p, [0.0, 3.0 + 0.3 * (p[1] - 3.0), 1.3]) for p in mid]), mid


# -- the map -------------------------------------------------------------------------------------


@pytest.mark.slow
def test_feature_map_points_lie_on_the_wall_and_own_their_track_descriptors(fmap, recon):
    """World-frame points after the similarity: on the west wall (x = 0) within a few cm; every
    descriptor is the database row of a track element."""
    assert fmap.n_points > 100
    assert fmap.n_descriptors >= 2 * fmap.n_points  # tracks of >= 2 images
    off = np.abs(fmap.points[:, 0])
    assert np.median(off) < 0.03 and np.percentile(off, 90) < 0.1, np.percentile(off, [50, 90])
    model, db, _ = recon
    rec = pycolmap.Reconstruction(model)
    database = pycolmap.Database.open(db)
    k = fmap.n_points // 2
    elems = rec.points3D[int(fmap.point_ids[k])].track.elements
    want = np.stack([database.read_descriptors(e.image_id).data[e.point2D_idx] for e in elems])
    database.close()
    np.testing.assert_array_equal(fmap.descriptors[fmap.owners == k], want)


def test_feature_map_npz_round_trip(fmap, tmp_path):
    from scenes.feature_map import load_feature_map

    p = fmap.save(tmp_path / "map.npz")
    back = load_feature_map(p)
    for key in ("points", "point_ids", "descriptors", "owners"):
        np.testing.assert_array_equal(getattr(back, key), getattr(fmap, key))
        assert getattr(back, key).dtype == getattr(fmap, key).dtype


def test_map_without_descriptors_is_refused(tmp_path):
    """A copy of the colmap_room model without its database or descriptors.npz; an .npz without the
    descriptors array."""
    import shutil

    from scenes.feature_map import feature_map_from_colmap, load_feature_map

    model = tmp_path / "bare" / "sparse"
    shutil.copytree(ROOT / "scenes" / "examples" / "colmap_room" / "sparse", model)
    with pytest.raises(ValueError, match=r"^map has no descriptors: no COLMAP database \(database.db\) or "
                                         r"descriptors.npz beside the "
                                         rf"model {model}"):  # fmt: skip
        feature_map_from_colmap(model)
    p = tmp_path / "nodesc.npz"
    np.savez(p, format=np.array("fisher-field-planner feature map 1"), points=np.zeros((3, 3)),
             point_ids=np.arange(3, dtype=np.int64), owners=np.arange(3, dtype=np.int64))  # fmt: skip
    with pytest.raises(ValueError, match=rf"^map has no descriptors: {p} holds no descriptors array$"):
        load_feature_map(p)


@pytest.mark.slow
def test_map_npz_with_a_lying_header_is_refused_without_allocating(tmp_path):
    """An .npy member whose header claims 2**40 bytes in a tiny member: refused from the header."""
    from tests.helpers import run_bounded

    p = tmp_path / "lying.npz"
    code = f"""
import io, zipfile, numpy as np
from scenes.feature_map import load_feature_map
buf = io.BytesIO()
np.lib.format.write_array_header_1_0(buf, {{"descr": "<f8", "fortran_order": False, "shape": (2**37, 3)}})
with zipfile.ZipFile({str(p)!r}, "w") as zf:
    zf.writestr("points.npy", buf.getvalue() + b"0" * 24)
    for k, a in (("format", np.array("fisher-field-planner feature map 1")), ("point_ids", np.zeros(1, np.int64)),
                 ("descriptors", np.zeros((1, 128), np.uint8)), ("owners", np.zeros(1, np.int64))):
        b = io.BytesIO(); np.save(b, a); zf.writestr(k + ".npy", b.getvalue())
try:
    load_feature_map({str(p)!r})
except ValueError as exc:
    print(exc)
"""
    out = run_bounded(code)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == f"map: {p}: array 'points' claims {2**37 * 3 * 8} bytes in a 152-byte member"


# -- matching and localizing ---------------------------------------------------------------------


def test_match_descriptors_finds_the_nearest_point_and_applies_the_ratio_test():
    """Against a brute-force loop: queries near a point's descriptor match it; a query halfway
    between two points' descriptors fails the ratio test; one map point takes one query."""
    from planner.evaluation.colmap_localizer import match_descriptors
    from scenes.feature_map import FeatureMap

    rng = np.random.default_rng(3)
    base = rng.integers(0, 200, (50, 128)).astype(np.uint8)
    desc = np.repeat(base, 2, axis=0)
    desc[1::2] = np.clip(desc[1::2].astype(int) + rng.integers(-3, 4, (50, 128)), 0, 255).astype(np.uint8)
    fm = FeatureMap(points=rng.normal(size=(50, 3)), point_ids=np.arange(1, 51, dtype=np.int64), descriptors=desc,
                    owners=np.repeat(np.arange(50, dtype=np.int64), 2))  # fmt: skip
    q = np.clip(base[[7, 3, 20]].astype(int) + rng.integers(-5, 6, (3, 128)), 0, 255).astype(np.uint8)
    half = ((base[10].astype(int) + base[11].astype(int)) // 2).astype(np.uint8)
    dup = base[3]  # a second query of point 3, nearer than q[1]: it takes the point
    qi, pi = match_descriptors(np.vstack([q, half, dup]), fm, 0.8)
    assert qi.tolist() == [0, 2, 4] and pi.tolist() == [7, 20, 3]


def test_localize_poses_between_the_survey_images(world, fmap):
    """The smoke pipeline: 4 new poses localize within 5 cm / 1.5 deg with >= 12 inliers, and the
    same inputs give the same result (RANSAC seeded)."""
    from planner.evaluation.colmap_localizer import ColmapLocalizer

    R, t = _poses_between()
    loc = ColmapLocalizer(world, fmap, SMALL)
    res = loc.localize(R, t)
    assert [s for s in res.per_pose()["status"]] == ["ok"] * 4, res.per_pose()
    assert np.all(res.position_error < 0.05) and np.all(np.degrees(res.rotation_error) < 1.5), res.position_error
    assert np.all(res.n_inliers >= 12)
    again = ColmapLocalizer(world, fmap, SMALL).localize(R, t)
    np.testing.assert_array_equal(again.estimated_positions, res.estimated_positions)
    np.testing.assert_array_equal(again.n_inliers, res.n_inliers)


def test_pose_inside_a_wall_is_refused_naming_it(world, fmap):
    from planner.evaluation.colmap_localizer import ColmapLocalizer

    R, t = _poses_between()
    t = t.copy()
    t[2] = [-0.05, 3.0, 1.2]  # inside the west wall (a 0.1 m solid behind x = 0)
    with pytest.raises(ValueError, match=r"^localizer: pose 2: t_world_cam\[2\]: camera centre \[-0.05, 3.0, 1.2\] "
                                         "lies inside a solid of the scene"):  # fmt: skip
        ColmapLocalizer(world, fmap, SMALL).localize(R, t)


# -- evaluate --localizer colmap -----------------------------------------------------------------

PLAN_YAML = """
name: wall_pass
seed: 0
scene:
  builtin: room
  params:
    size: [10.0, 6.0, 3.0]
    textured_walls: [north, west, east]
    furniture_boxes:
      - [[3.0, 2.6, 0.0], [4.0, 3.4, 1.0]]
    furniture_textured: false
landmarks: {source: surface, count: 600, textured_only: true}
camera: {model: pinhole, fx: 80.0, fy: 80.0, cx: 80.0, cy: 60.0, width: 160, height: 120, max_range: 6.0}
field: {voxel_size: 0.5}
robot: {shape: sphere, radius: 0.2, margin: 0.05}
start: {position: [2.0, 2.3, 1.25], yaw_deg: 180.0}
goal: {position: [2.0, 3.7, 1.25], yaw_deg: 180.0}
planner: {name: rrtstar, space: xyz_yaw, time_limit: 1.0}
objective: {information_weight: 0.0, length_weight: 1.0}
"""


@pytest.fixture(scope="module")
def plan_dir(tmp_path_factory):
    """A saved plan along the west wall (1.4 m, facing it), seen by the test map."""
    from planner.api import plan

    d = tmp_path_factory.mktemp("plan")
    (d / "wall_pass.yaml").write_text(PLAN_YAML)
    r = plan(str(d / "wall_pass.yaml"), seed=0, max_iterations=200, reorient=False, simplify=True)
    assert r.solved
    r.save(d / "out", plot=False)
    return d / "out"


@pytest.mark.slow
def test_evaluate_colmap_writes_localization_json_and_tum_files_that_evo_reads(plan_dir, fmap, tmp_path):
    """``evaluate_result_dir(localizer="colmap")``: localization.json names the localizer with
    per-pose inliers and errors; evo's APE (translation, no alignment) on the two TUM files equals
    the summary's RMSE and mean within 1e-6; the folder stays replaceable by ``--force``."""
    from evo.core import metrics, sync
    from evo.tools import file_interface

    from planner.evaluation.evaluate import evaluate_result_dir
    from planner.results.outfolder import check_out_folder

    mp = fmap.save(tmp_path / "map.npz")
    ev = evaluate_result_dir(plan_dir, spacing=0.2, localizer="colmap", feature_map=mp)
    doc = json.loads((plan_dir / "localization.json").read_text())
    assert list(doc)[:3] == ["result_dir", "run_id", "localizer"] and doc["localizer"] == "colmap"
    per = doc["per_pose"]
    S = len(per["positions"])
    assert S == len(ev.positions) >= 7
    assert all(len(per[k]) == S for k in ("n_inliers", "n_matches", "position_error_m", "rotation_error_deg", "status"))
    assert per["status"].count("ok") >= S - 1 and doc["success_rate"] >= (S - 1) / S
    assert doc["median_position_error_m"] < 0.05 and doc["map"] == str(mp)
    est = file_interface.read_tum_trajectory_file(str(plan_dir / "localization_estimated.tum"))
    ref = file_interface.read_tum_trajectory_file(str(plan_dir / "localization_true.tum"))
    assert ref.num_poses == S and est.num_poses == doc["estimated_poses"] >= 2
    ref, est = sync.associate_trajectories(ref, est)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    stats = ape.get_all_statistics()
    assert abs(stats["rmse"] - doc["ape_position_rmse_m"]) < 1e-6
    assert abs(stats["mean"] - doc["ape_position_mean_m"]) < 1e-6
    np.testing.assert_allclose(ref.positions_xyz, np.array(per["positions"])[np.array(per["status"]) != "no_pose"],
                               atol=1e-6)  # fmt: skip
    # an inlier minimum no pose reaches: every pose fails so, and the 3D view reads those statuses
    from planner.presentation.view import _read_localization

    evaluate_result_dir(plan_dir, spacing=0.2, localizer="colmap", feature_map=mp, min_inliers=10**6)
    strict = json.loads((plan_dir / "localization.json").read_text())
    assert strict["per_pose"]["status"] == ["too_few_inliers"] * S and strict["success_rate"] == 0.0
    assert strict["failures"] == {"no_pose": 0, "too_few_inliers": S, "error_above_threshold": 0}
    assert strict["per_pose"]["n_inliers"] == per["n_inliers"]
    _, err, status, _ = _read_localization(plan_dir, json.loads((plan_dir / "result.json").read_text()))
    assert status == ["too_few_inliers"] * S
    np.testing.assert_allclose(err, [np.nan if e is None else e for e in per["position_error_m"]], equal_nan=True)
    state = check_out_folder(plan_dir, force=True)  # the new files are ours: replaceable
    assert {"localization.json", "localization_estimated.tum", "localization_true.tum"} <= state.ours
    # a simulated evaluation afterwards removes the colmap trajectories (they would not match it)
    evaluate_result_dir(plan_dir)
    assert json.loads((plan_dir / "localization.json").read_text())["localizer"] == "simulated"
    assert not (plan_dir / "localization_estimated.tum").exists() and not (plan_dir / "localization_true.tum").exists()


def test_tum_file_of_a_user_is_not_ours(plan_dir, tmp_path):
    from planner.results.outfolder import is_localization_tum

    p = tmp_path / "localization_true.tum"
    p.write_text("0 1 2 3 0 0 0 1\n")
    assert not is_localization_tum(p)
    p.write_text("# fisher-field-planner localization: true camera poses (world frame), run x\n")
    assert is_localization_tum(p)


def test_cli_unknown_localizer_is_one_line(plan_dir):
    out = subprocess.run([sys.executable, "-m", "planner", "evaluate", str(plan_dir), "--localizer", "foo"],
                         capture_output=True, text=True, timeout=120, cwd=ROOT)  # fmt: skip
    assert out.returncode == 1
    assert out.stderr == "error: --localizer: expected one of simulated, colmap, got 'foo'\n"


@pytest.mark.slow
def test_cli_colmap_map_without_descriptors_is_one_line(plan_dir, tmp_path):
    p = tmp_path / "nodesc.npz"
    np.savez(p, format=np.array("fisher-field-planner feature map 1"), points=np.zeros((3, 3)))
    out = subprocess.run([sys.executable, "-m", "planner", "evaluate", str(plan_dir), "--localizer", "colmap",
                          "--map", str(p)], capture_output=True, text=True, timeout=120, cwd=ROOT)  # fmt: skip
    assert out.returncode == 1
    assert out.stderr == f"error: map has no descriptors: {p} holds no descriptors array\n"


def test_feature_map_from_a_reconstruction_folder_with_per_point_descriptors(recon, fmap, tmp_path):
    """The layout of scenes.reconstruction: ``sparse/``, ``descriptors.npz`` (one mean descriptor
    per point), ``reconstruction.json`` with the alignment: the same world points, one descriptor
    each, the one given for its id."""
    import shutil

    from scenes.feature_map import feature_map_from_reconstruction

    model, _, T = recon
    shutil.copytree(model, tmp_path / "sparse")
    ids = fmap.point_ids[::-1].copy()  # any order
    desc = np.stack([fmap.descriptors[fmap.owners == k][0] for k in range(fmap.n_points)])[::-1].copy()
    np.savez_compressed(tmp_path / "descriptors.npz", point3D_ids=ids, descriptors=desc)
    (tmp_path / "reconstruction.json").write_text(json.dumps({"alignment": {"landmarks.scale": 1.0,
                                                                            "landmarks.transform": T.tolist()}}))
    m = feature_map_from_reconstruction(tmp_path)
    from planner.evaluation.colmap_localizer import survey_texture_seed

    assert survey_texture_seed(tmp_path / "sparse") is None  # no seed recorded: the default texture
    (tmp_path / "reconstruction.json").write_text(json.dumps({"seed": 3, "alignment": {
        "landmarks.scale": 1.0, "landmarks.transform": T.tolist()}}))  # fmt: skip
    assert survey_texture_seed(tmp_path / "sparse") == 3
    np.testing.assert_array_equal(m.point_ids, fmap.point_ids)
    np.testing.assert_allclose(m.points, fmap.points, atol=1e-9)
    np.testing.assert_array_equal(m.owners, np.arange(fmap.n_points))
    np.testing.assert_array_equal(m.descriptors, desc[::-1])


def test_scene_map_cache_builds_once_and_never_touches_a_foreign_entry(world, fmap, tmp_path):
    from planner.evaluation.colmap_localizer import cached_scene_map, scene_map_key

    calls = []

    def build(folder):
        assert os.listdir(folder) == []  # a new, empty folder
        calls.append(folder)
        return fmap

    a = cached_scene_map(world, build, {"v": 1}, cache_dir=tmp_path)
    b = cached_scene_map(world, build, {"v": 1}, cache_dir=tmp_path)
    assert len(calls) == 1 and not os.path.exists(calls[0])  # the temporary folder was renamed into place
    key = scene_map_key(world, {"v": 1})
    assert sorted(os.listdir(tmp_path)) == [key] and sorted(os.listdir(tmp_path / key)) == ["map.npz", "recipe.json"]
    np.testing.assert_array_equal(a.descriptors, fmap.descriptors)
    np.testing.assert_array_equal(b.points, fmap.points)
    other = scene_map_key(world, {"v": 2})
    assert other != key
    (tmp_path / other).mkdir()
    (tmp_path / other / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match=rf"^map cache: {tmp_path / other} exists but is not a map of ours"):
        cached_scene_map(world, build, {"v": 2}, cache_dir=tmp_path)
    assert (tmp_path / other / "notes.txt").read_text() == "mine" and len(calls) == 1


@pytest.mark.parametrize("kwargs, message", [
    ({"spacing": 1e-5, "localizer": "colmap"},
     r"^spacing: 1e-05 m along the [0-9.]+ m path gives \d+ poses, more than 20000 for the colmap localizer \(an image "
     r"each\); choose a larger --spacing$"),
    ({"localizer": "colmap", "init": "previous"},
     r"^localizer: .*unexpected keyword argument 'init' \(with --localizer colmap\)$"),
    ({"localizer": "colmap", "occlusion": False}, r"^occlusion: the colmap localizer renders images"),
    ({"feature_map": "x.npz"}, r"^feature_map: only used with the colmap localizer"),
    ({"localizer": "Colmap"}, r"^localizer: expected one of simulated, colmap, got 'Colmap'$"),
])  # fmt: skip
def test_evaluate_refuses_bad_localizer_arguments_before_the_work(plan_dir, tmp_path, kwargs, message):
    from planner.evaluation.evaluate import evaluate_result_dir

    before = sorted(os.listdir(plan_dir))
    kwargs = {"feature_map": str(tmp_path / "missing.npz"), **kwargs} if kwargs.get("localizer") == "colmap" else kwargs
    with pytest.raises(ValueError, match=message):
        evaluate_result_dir(plan_dir, **kwargs)
    assert sorted(os.listdir(plan_dir)) == before


@pytest.mark.slow
def test_map_from_scenes_reconstruction_localizes(world, tmp_path):
    """The chain of issue 27 end to end on tiny images: scenes.reconstruction renders the survey
    (the test's poses at 160x120), reconstructs and aligns it; its folder is the feature map (one
    mean descriptor per point); the localizer finds the poses between the survey images."""
    from planner.evaluation.colmap_localizer import ColmapLocalizer
    from scenes.feature_map import feature_map_from_reconstruction
    from scenes.reconstruction import SurveyOptions, reconstruct_scenario

    opts = SurveyOptions(n_images=12, width=SMALL.width, height=SMALL.height, focal=SMALL.fx, threads=1)
    report = reconstruct_scenario(ROOM, str(tmp_path), opts, poses=_survey())
    m = feature_map_from_reconstruction(tmp_path)
    assert m.n_points == report["points"] and m.n_descriptors == m.n_points
    R, t = _poses_between()
    res = ColmapLocalizer(world, m, SMALL).localize(R, t)
    assert res.per_pose()["status"] == ["ok"] * 4, res.per_pose()
    assert np.all(res.position_error < 0.05), res.position_error


def test_match_descriptors_equals_a_brute_force_loop():
    """Random map points owning 1-4 descriptors each (a track's descriptors alike, as real ones
    are): the matches are those of a plain loop (the nearest point by its nearest descriptor, the
    ratio against the nearest *other* point, so a point's own descriptors never fail it; the
    nearest query per point), in chunks smaller than the query count."""
    from unittest import mock

    from planner.evaluation import colmap_localizer
    from planner.evaluation.colmap_localizer import match_descriptors
    from scenes.feature_map import FeatureMap

    rng = np.random.default_rng(5)
    owners = np.repeat(np.arange(30), rng.integers(1, 5, 30)).astype(np.int64)
    base = rng.integers(20, 236, (30, 128))
    desc = np.clip(base[owners] + rng.integers(-6, 7, (len(owners), 128)), 0, 255).astype(np.uint8)
    fm = FeatureMap(points=rng.normal(size=(30, 3)), point_ids=np.arange(30, dtype=np.int64), descriptors=desc,
                    owners=owners)  # fmt: skip
    near = desc[rng.integers(0, len(desc), 25)].astype(int) + rng.integers(-40, 41, (25, 128))
    q = np.clip(np.vstack([near, rng.integers(0, 256, (15, 128))]), 0, 255).astype(np.uint8)
    want = {}
    for i, x in enumerate(q.astype(float)):
        per = np.array([np.linalg.norm(desc[owners == p] - x, axis=1).min() for p in range(30)])
        b = int(np.argmin(per))
        second = np.min(np.delete(per, b))
        if per[b] < 0.8 * second and (b not in want or per[b] < want[b][1]):
            want[b] = (i, per[b])
    with mock.patch.object(colmap_localizer, "MATCH_CHUNK_PAIRS", 7 * len(desc)):  # chunks of 7 queries
        qi, pi = match_descriptors(q, fm, 0.8)
    assert sorted(zip(qi.tolist(), pi.tolist())) == sorted((i, p) for p, (i, _) in want.items())
    assert len(qi) >= 10
