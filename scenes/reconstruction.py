"""A real map of a scene: render a survey, reconstruct it with COLMAP (pycolmap), align it to the world.

The survey loop (:func:`scenes.survey.survey_poses`, or ``survey_positions`` of a scenario with
an ``aisles`` layout, see :func:`survey_for`) is rendered with :mod:`scenes.render` (textured
faces carry the seeded solid texture), then pycolmap extracts SIFT features
(``extract_features``, one PINHOLE camera with the known intrinsics), matches them
(``match_exhaustive`` or ``match_sequential``) and maps (``incremental_mapping``, intrinsics
fixed). The model comes out in its own gauge (COLMAP's arbitrary frame and scale); the
similarity model -> world is estimated from the registered images' camera centres against the
survey's known centres (Umeyama's least squares, as a user aligns a reconstruction to known
positions) and its residual is reported. Written to ``OUT``:

* ``sparse/`` the COLMAP model (binary, the mapper's own gauge);
* ``descriptors.npz``: ``point3D_ids (M,) int64`` and ``descriptors (M, 128) uint8``, for every
  model point the rounded mean of its track's SIFT descriptors (pycolmap's L1-root normalized
  uint8), for a localizer that matches images against the map;
* ``reconstruction.json``: the seed, the pycolmap version, the survey and camera, the
  statistics (registered images, points, mean track length, mean reprojection error), the
  alignment (``landmarks.scale`` / ``landmarks.transform`` for a scenario, the residual), and
  the points' distance to the true surfaces (m, after the alignment).

    python -m scenes.reconstruction --scenario room --out DIR [--images N --width W --height H --seed S]

Seeded: the survey poses, the texture and pycolmap's random seed come from ``--seed``
(pycolmap's multi-threaded matching and mapping may still differ in the last digits between
runs; ``--threads 1`` for bit-identical models).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import tempfile
import time
from dataclasses import asdict, dataclass

import numpy as np

from .alignment import (  # noqa: F401  (re-exported: the reconstruction's alignment)
    ALIGN_OUTLIER_FACTOR,
    ALIGN_OUTLIER_MIN,
    Alignment,
    ReconstructionError,
    align_to_centers,
    umeyama,
)
from .render import Intrinsics, Renderer

__all__ = ["ReconstructionError", "SurveyOptions", "Alignment", "umeyama", "align_to_centers", "render_survey",
           "reconstruct_images", "track_descriptors", "surface_distances", "reconstruct_scenario", "resolve_scenario",
           "main"]  # fmt: skip

log = logging.getLogger(__name__)

#: The largest image count a survey may ask for (keeps a typo from running for hours).
MAX_SURVEY_IMAGES = 2_000
@dataclass(frozen=True)
class SurveyOptions:
    """How the survey is flown and rendered.

    Attributes
    ----------
    n_images : int, 3 .. MAX_SURVEY_IMAGES
    width, height : int, px
    focal : float or None, px (``fx = fy``); None: ``0.625 * width`` (a 77 degree wide view)
    seed : int >= 0, the survey's yaw noise, the texture and pycolmap's random seed
    camera_height : float, m, the loop's mean height
    matcher : "exhaustive" | "sequential"
    threads : int, pycolmap's threads (-1: all cores)
    max_features : int, SIFT features per image at most
    facing : "inward" | "outward", where the survey loop looks (:func:`scenes.survey.survey_poses`)
    min_inliers : int or None, the mapper's inliers to start a model (``init_min_num_inliers``;
        an image registers with half of it, at least 10); None: 100 (pycolmap's default) scaled
        by the pixel count relative to 640x480, at least 20
    waypoints : ((x, y), ...) or None, m: fly the closed polyline through them
        (:func:`scenes.survey.path_poses`, one pose every ``spacing`` m, looking right and ahead)
        instead of the loop; ``n_images`` is then ignored
    spacing : float, m
    """

    n_images: int = 48
    width: int = 640
    height: int = 480
    focal: float | None = None
    seed: int = 0
    camera_height: float = 1.3
    matcher: str = "exhaustive"
    threads: int = -1
    max_features: int = 2048
    facing: str = "inward"
    min_inliers: int | None = None
    waypoints: tuple | None = None
    spacing: float = 0.75

    def __post_init__(self):
        def _int(name, lo, hi):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not lo <= v <= hi:
                raise ReconstructionError(name, f"expected an integer in [{lo}, {hi}], got {v!r}")

        _int("n_images", 3, MAX_SURVEY_IMAGES)
        _int("width", 16, 4096)
        _int("height", 16, 4096)
        _int("seed", 0, 2**31 - 1)
        _int("threads", -1, 1024)
        _int("max_features", 16, 65536)
        if self.min_inliers is not None:
            _int("min_inliers", 5, 10_000)
        if self.focal is not None and not (isinstance(self.focal, (int, float)) and np.isfinite(self.focal)
                                           and self.focal > 0):  # fmt: skip
            raise ReconstructionError("focal", f"expected a number > 0 (px) or None, got {self.focal!r}")
        if not (isinstance(self.camera_height, (int, float)) and np.isfinite(self.camera_height)):
            raise ReconstructionError("camera_height", f"expected a finite number (m), got {self.camera_height!r}")
        if self.facing not in ("inward", "outward"):
            raise ReconstructionError("facing", f"expected 'inward' or 'outward', got {self.facing!r}")
        if self.matcher not in ("exhaustive", "sequential"):
            raise ReconstructionError("matcher", f"expected 'exhaustive' or 'sequential', got {self.matcher!r}")

    def init_min_inliers(self):
        """The mapper's ``init_min_num_inliers`` (see ``min_inliers``)."""
        if self.min_inliers is not None:
            return int(self.min_inliers)
        return int(np.clip(round(100 * self.width * self.height / (640 * 480)), 20, 100))

    def intrinsics(self):
        f = float(self.focal) if self.focal is not None else 0.625 * self.width
        return Intrinsics(fx=f, fy=f, cx=self.width / 2.0, cy=self.height / 2.0, width=self.width, height=self.height)


def resolve_scenario(name_or_path):
    """Path of a scenario: an existing file, else ``scenes/examples/<name>.yaml``."""
    from . import EXAMPLES_DIR

    p = os.fspath(name_or_path)
    if os.path.isfile(p):
        return p
    example = os.path.join(EXAMPLES_DIR, p if p.endswith(".yaml") else p + ".yaml")
    if os.path.isfile(example):
        return example
    raise ReconstructionError("scenario", f"no scenario file {p!r} and no example of that name in {EXAMPLES_DIR}")


def survey_for(world, options):
    """``(R_world_cam (N, 3, 3), t_world_cam (N, 3))`` of the survey of ``world``: the loop of
    :func:`scenes.survey.survey_poses` inside the world's bounds."""
    from .survey import path_poses, survey_poses

    try:
        if options.waypoints is not None:
            return path_poses(options.waypoints, options.spacing, options.camera_height, seed=options.seed)
        return survey_poses(world.bounds, options.n_images, options.camera_height, options.seed, options.facing)
    except ValueError as exc:
        raise ReconstructionError("scenario", f"cannot fly the survey loop: {exc}") from None


def render_survey(world, options, R=None, t=None):
    """``(R, t, intrinsics, images (N, H, W) uint8)`` of the survey (its poses unless given)."""
    if R is None:
        R, t = survey_for(world, options)
    K = options.intrinsics()
    try:
        images = Renderer(world).render(R, t, K, seed=options.seed)
    except ValueError as exc:
        raise ReconstructionError("survey", str(exc)) from None
    return R, t, K, images


def _require_pycolmap():
    from .colmap import _require_pycolmap

    return _require_pycolmap()


def _image_name(i):
    return f"frame{i:04d}.png"


def reconstruct_images(images, K, work_dir, options):
    """pycolmap's features, matches and incremental mapping of ``images`` (N, H, W) uint8.

    Images are written as PNG to ``work_dir/images``, the database to ``work_dir/database.db``.

    Returns
    -------
    (reconstruction, database_path) : the model with the most registered images

    Raises
    ------
    ReconstructionError
        ``images`` (no model: no image registered), with the feature and match counts.
    """
    from PIL import Image

    from .colmap import quiet_colmap_logs

    pycolmap = _require_pycolmap()
    pycolmap.set_random_seed(int(options.seed))
    image_dir = os.path.join(work_dir, "images")
    os.makedirs(image_dir, exist_ok=True)
    names = []
    for i, im in enumerate(images):
        names.append(_image_name(i))
        Image.fromarray(np.ascontiguousarray(im)).save(os.path.join(image_dir, names[-1]))
    db = os.path.join(work_dir, "database.db")
    if os.path.exists(db):
        os.remove(db)
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "PINHOLE"
    reader.camera_params = f"{K.fx!r},{K.fy!r},{K.cx!r},{K.cy!r}"
    ext = pycolmap.FeatureExtractionOptions()
    ext.num_threads = int(options.threads)
    ext.sift.max_num_features = int(options.max_features)
    match = pycolmap.FeatureMatchingOptions()
    match.num_threads = int(options.threads)
    match.use_gpu = False
    t0 = time.perf_counter()
    with quiet_colmap_logs():
        pycolmap.extract_features(db, image_dir, image_names=names, camera_mode=pycolmap.CameraMode.SINGLE,
                                  reader_options=reader, extraction_options=ext, device=pycolmap.Device.cpu)  # fmt: skip
        if options.matcher == "exhaustive":
            pycolmap.match_exhaustive(db, matching_options=match, device=pycolmap.Device.cpu)
        else:
            pycolmap.match_sequential(db, matching_options=match, device=pycolmap.Device.cpu)
    t1 = time.perf_counter()
    mapper = pycolmap.IncrementalPipelineOptions()
    mapper.ba_refine_focal_length = False
    mapper.ba_refine_principal_point = False
    mapper.ba_refine_extra_params = False
    mapper.num_threads = int(options.threads)
    mapper.random_seed = int(options.seed)
    mapper.mapper.init_min_num_inliers = options.init_min_inliers()
    mapper.mapper.abs_pose_min_num_inliers = max(10, options.init_min_inliers() // 2)
    sparse = os.path.join(work_dir, "mapper")
    os.makedirs(sparse, exist_ok=True)
    with quiet_colmap_logs():
        maps = pycolmap.incremental_mapping(db, image_dir, sparse, mapper)
    t2 = time.perf_counter()
    log.info("pycolmap: features + matching %.1f s, mapping %.1f s, %d models", t1 - t0, t2 - t1, len(maps))
    best = max(maps.values(), key=lambda r: r.num_reg_images(), default=None)
    if best is None or best.num_reg_images() == 0:
        with pycolmap.Database.open(db) as d:
            n_kp = [d.num_keypoints_for_image(i.image_id) for i in d.read_all_images()]
            pairs = d.num_verified_image_pairs()
        raise ReconstructionError("images", f"no model: pycolmap registered no image of the {len(images)} survey "
                                  f"images (SIFT keypoints per image {int(np.median(n_kp)) if n_kp else 0} median, "
                                  f"{pairs} verified image pairs); is any surface textured?")  # fmt: skip
    return best, db


def registered_centers(rec, true_centers):
    """``(image indices (K,), model centres (K, 3), true centres (K, 3))`` of the registered images
    of a model whose images are named ``frameNNNN.png`` (NNNN the survey index)."""
    idx, model = [], []
    for im in rec.images.values():
        if not im.has_pose:
            continue
        name = os.path.basename(im.name)
        if not (name.startswith("frame") and name.endswith(".png") and name[5:-4].isdigit()):
            raise ReconstructionError("model", f"image {im.name!r} is not a survey image (frameNNNN.png)")
        k = int(name[5:-4])
        if not 0 <= k < len(true_centers):
            raise ReconstructionError("model", f"image {im.name!r}: no survey pose {k} (the survey has "
                                               f"{len(true_centers)})")  # fmt: skip
        idx.append(k)
        model.append(np.asarray(im.projection_center(), dtype=np.float64))
    if not idx:
        raise ReconstructionError("model", "the model registers no image")
    order = np.argsort(idx)
    idx = np.asarray(idx)[order]
    return idx, np.asarray(model)[order], np.asarray(true_centers, dtype=np.float64)[idx]


def track_descriptors(rec, database_path):
    """``(point3D_ids (M,) int64, descriptors (M, 128) uint8)``: the rounded mean of the SIFT
    descriptors of each model point's track (read from the pycolmap database)."""
    pycolmap = _require_pycolmap()
    ids = np.array(sorted(rec.points3D.keys()), dtype=np.int64)
    desc = {}
    with pycolmap.Database.open(database_path) as db:
        for iid in rec.images.keys():
            desc[int(iid)] = np.asarray(db.read_descriptors(int(iid)).data, dtype=np.float32)
    out = np.zeros((len(ids), 128), dtype=np.uint8)
    for k, pid in enumerate(ids):
        rows = [desc[int(e.image_id)][int(e.point2D_idx)] for e in rec.points3D[int(pid)].track.elements]
        out[k] = np.clip(np.rint(np.mean(rows, axis=0)), 0, 255).astype(np.uint8)
    return ids, out


def surface_distances(points, mesh):
    """(M,) float64, m: distance of each world point to the nearest surface of ``mesh``."""
    import trimesh

    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) == 0:
        return np.zeros(0)
    _, dist, _ = trimesh.proximity.closest_point(mesh, pts)
    return np.asarray(dist, dtype=np.float64)


def _distance_summary(d):
    q = np.percentile(d, [50, 90, 99]) if len(d) else [np.nan] * 3
    return {"median_m": float(q[0]), "p90_m": float(q[1]), "p99_m": float(q[2]), "mean_m": float(np.mean(d)),
            "max_m": float(np.max(d)), "within_1cm": float(np.mean(d <= 0.01)),
            "within_5cm": float(np.mean(d <= 0.05)), "within_10cm": float(np.mean(d <= 0.10))}  # fmt: skip


def _versions():
    from importlib import metadata

    out = {}
    for dist in ("pycolmap", "numpy", "trimesh", "embreex"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = None
    return out


def reconstruct_scenario(scenario, out_dir, options=SurveyOptions(), keep_work=False, poses=None):
    """Render the survey of ``scenario`` (a path or example name), reconstruct, align, write ``out_dir``.

    Parameters
    ----------
    scenario : str or os.PathLike
    out_dir : str, created; its ``sparse/``, ``descriptors.npz`` and ``reconstruction.json`` are replaced
    options : :class:`SurveyOptions`
    keep_work : bool, keep the images and the pycolmap database in ``out_dir/work``
    poses : optional ``(R_world_cam, t_world_cam)`` instead of the survey loop

    Returns
    -------
    report : dict (also written to ``out_dir/reconstruction.json``)
    """
    from . import build_world, load_scenario
    from .landmarks import reject_inside

    pycolmap = _require_pycolmap()
    path = resolve_scenario(scenario)
    sc = load_scenario(path, world_only=True)
    world = build_world(sc)
    t0 = time.perf_counter()
    R, t = poses if poses is not None else (None, None)
    R, t, K, images = render_survey(world, options, R, t)
    t_render = time.perf_counter() - t0
    os.makedirs(out_dir, exist_ok=True)
    work = os.path.join(out_dir, "work") if keep_work else tempfile.mkdtemp(prefix="reconstruction-", dir=out_dir)
    try:
        t0 = time.perf_counter()
        rec, db = reconstruct_images(images, K, work, options)
        t_sfm = time.perf_counter() - t0
        idx, model_c, true_c = registered_centers(rec, t)
        alignment = align_to_centers(model_c, true_c)
        pids, desc = track_descriptors(rec, db)
        sparse = os.path.join(out_dir, "sparse")
        tmp_sparse = sparse + ".tmp"
        shutil.rmtree(tmp_sparse, ignore_errors=True)
        os.makedirs(tmp_sparse)
        rec.write(tmp_sparse)
        shutil.rmtree(sparse, ignore_errors=True)
        os.replace(tmp_sparse, sparse)
    finally:
        if not keep_work:
            shutil.rmtree(work, ignore_errors=True)
    np.savez_compressed(os.path.join(out_dir, "descriptors.npz"), point3D_ids=pids, descriptors=desc)
    xyz = np.array([rec.points3D[int(p)].xyz for p in pids], dtype=np.float64).reshape(-1, 3)
    world_pts = alignment.apply(xyz)
    dist = surface_distances(world_pts, world.mesh)
    _, keep = reject_inside(world_pts, world.solids, what="reconstructed points")
    report = {
        "scenario": sc.name, "scenario_path": os.fspath(scenario), "seed": options.seed,
        "pycolmap_version": pycolmap.__version__, "versions": _versions(), "options": asdict(options),
        "camera": {"model": "PINHOLE", **asdict(K)},
        "images": len(images), "registered_images": int(rec.num_reg_images()),
        "registered_image_indices": idx.tolist(), "points": int(rec.num_points3D()),
        "observations": int(rec.compute_num_observations()),
        "mean_track_length": float(rec.compute_mean_track_length()),
        "mean_reprojection_error_px": float(rec.compute_mean_reprojection_error()),
        "mean_observations_per_image": float(rec.compute_mean_observations_per_reg_image()),
        "alignment": {**alignment.summary(), "outlier_images": idx[~alignment.inliers].tolist()},
        "surface_distance": _distance_summary(dist),
        "points_inside_solids": int((~keep).sum()),
        "time_s": {"render": t_render, "reconstruct": t_sfm},
    }  # fmt: skip
    from field.atomic import atomic_write

    atomic_write(os.path.join(out_dir, "reconstruction.json"), json.dumps(report, indent=2) + "\n")
    log.info("reconstruction of %s: %d of %d images registered, %d points, track length %.2f, reprojection error "
             "%.3f px, alignment residual %.4f m rms", sc.name, report["registered_images"], len(images),
             report["points"], report["mean_track_length"], report["mean_reprojection_error_px"],
             report["alignment"]["residual_rms_m"])  # fmt: skip
    return report


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m scenes.reconstruction", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", required=True, help="scenario file or example name (room, warehouse, ...)")
    parser.add_argument("--out", required=True, help="output folder (sparse/, descriptors.npz, reconstruction.json)")
    parser.add_argument("--images", type=int, default=SurveyOptions.n_images)
    parser.add_argument("--width", type=int, default=SurveyOptions.width)
    parser.add_argument("--height", type=int, default=SurveyOptions.height)
    parser.add_argument("--focal", type=float, default=None, help="px (default 0.625 * width)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--matcher", default="exhaustive", choices=("exhaustive", "sequential"))
    parser.add_argument("--threads", type=int, default=-1)
    parser.add_argument("--max-features", type=int, default=SurveyOptions.max_features)
    parser.add_argument("--facing", default=SurveyOptions.facing, choices=("inward", "outward"))
    parser.add_argument("--waypoints", default=None,
                        help="fly the closed polyline 'x,y x,y ...' (m) instead of the loop (looking right and ahead)")
    parser.add_argument("--spacing", type=float, default=SurveyOptions.spacing, help="m between poses on --waypoints")
    parser.add_argument("--keep-work", action="store_true", help="keep the images and database in OUT/work")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    from .errors import ScenarioError

    try:
        waypoints = None
        if args.waypoints:
            try:
                waypoints = tuple(tuple(float(v) for v in p.split(",")) for p in args.waypoints.split())
            except ValueError:
                raise ReconstructionError("waypoints", f"expected 'x,y x,y ...', got {args.waypoints!r}") from None
        opts = SurveyOptions(n_images=args.images, width=args.width, height=args.height, focal=args.focal,
                             seed=args.seed, matcher=args.matcher, threads=args.threads,
                             max_features=args.max_features, facing=args.facing, waypoints=waypoints,
                             spacing=args.spacing)  # fmt: skip
        report = reconstruct_scenario(args.scenario, args.out, opts, keep_work=args.keep_work)
    except (ScenarioError, ValueError, OSError, MemoryError, ImportError) as exc:
        import sys

        print(f"error: {exc}", file=sys.stderr)
        return 1
    a = report["alignment"]
    d = report["surface_distance"]
    print(f"{report['registered_images']} of {report['images']} images registered, {report['points']} points, "
          f"track length {report['mean_track_length']:.2f}, reprojection error "
          f"{report['mean_reprojection_error_px']:.3f} px; alignment residual {a['residual_rms_m'] * 1000:.1f} mm rms; "
          f"points to surfaces: median {d['median_m'] * 1000:.1f} mm, p90 {d['p90_m'] * 1000:.1f} mm -> {args.out}")
    print(f"landmarks.scale: {a['landmarks.scale']!r}")
    print(f"landmarks.transform: {a['landmarks.transform']}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
