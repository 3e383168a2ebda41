"""Do the plans localize better with a real localizer? (issue 27, item 4)

On room, two_walls and the warehouse, with real maps (the ``colmap_room`` and ``colmap_warehouse``
examples, reconstructed from rendered images; for two_walls a reconstruction made here by
:mod:`scenes.reconstruction` into a cache folder), this script

1. plans length-only (``information_weight: 0``) and ``position_trace``-aware plans (the field
   built from the real map) for each seed, with a fixed ``max_iterations`` (reproducible runs);
2. localizes every path (resampled every ``--spacing`` m) with the real localizer
   (:class:`planner.evaluation.colmap_localizer.ColmapLocalizer`: rendered images, SIFT,
   matching against the map, RANSAC PnP) AND the simulated one
   (:func:`planner.evaluation.evaluate.evaluate_path`) on the same poses;
3. at ``--poses`` random collision-free poses per scene, ranks the field's ``position_trace``
   (trilinear, the field of the real map) against the real localizer's position error among
   localized poses and against its success (Spearman), and the simulated localizer's likewise;
4. checks the issue's targets per scene (aware plans cut the real failure rate by >= 50 % and
   the median error by >= 30 % at <= 1.5x the length; |rho| >= 0.6) and records per pose the
   data that explains a miss (inliers, matches, keypoints, status, distance to the nearest map
   point, map points within the camera's range).

The real localizer's image may be smaller than the scenario camera's (``--width/--height``): the
intrinsics are scaled (the same field of view), the map's descriptors stay those of the survey's
640x480 images. The JSON records the image size, seeds, iterations, spacing, versions and load.

    python -m benchmarks.localizer --out benchmarks/results/localizer.json
    python -m benchmarks.localizer --quick --out /tmp/localizer_quick.json

``--matchable`` builds every field (the aware plans' and the random poses') with the matchable
windows of :mod:`scenes.landmarks_matchable` (``landmarks.matchable``: scale ratio 2, angle
margin 45 deg, the localizer camera's focal length), the model
``benchmarks/localizer_models.py`` found to rank the real localizer best:

    python -m benchmarks.localizer --matchable --scenes room,two_walls --seeds 2 \
        --out benchmarks/results/localizer_matchable.json
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import platform
import socket
import sys
import time
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from benchmarks import _sweep
from field.atomic import atomic_write

log = logging.getLogger("benchmarks.localizer")

EXAMPLES = Path(__file__).resolve().parent.parent / "scenes" / "examples"

#: scene name -> the example scenario with a real map (None: reconstructed here, :func:`two_walls_map`).
SCENES = {"room": "colmap_room.yaml", "two_walls": None, "warehouse": "colmap_warehouse.yaml"}
DEFAULT_SCENES = ("room", "two_walls", "warehouse")

#: The two plan settings: ``planner.plan`` overrides.
SETTINGS = {
    "length_only": {"information_weight": 0.0, "min_information": None},
    "aware": {"metric": "position_trace", "backend": "field"},
}

#: The issue's targets.
TARGETS = {"failure_rate_cut": 0.5, "median_error_cut": 0.3, "length_ratio_max": 1.5, "abs_rho_min": 0.6}

#: min_track_length of the two_walls map's landmarks (the examples keep their best-tracked points).
TWO_WALLS_MIN_TRACK = 5


def _default_cache():
    from planner.evaluation.colmap_localizer import map_cache_dir

    return os.path.join(os.path.dirname(map_cache_dir()), "benchmark_maps")


def two_walls_map(cache_dir, threads=2):
    """The scenario file of two_walls with a real map: the survey loop reconstructed by
    :func:`scenes.reconstruction.reconstruct_scenario` into ``cache_dir/two_walls`` on first use
    (built in a temporary folder and renamed into place), aligned by the survey's camera centres."""
    import yaml

    from scenes.reconstruction import SurveyOptions, reconstruct_scenario

    folder = os.path.join(cache_dir, "two_walls")
    report_path = os.path.join(folder, "reconstruction.json")
    if not os.path.isfile(report_path):
        os.makedirs(cache_dir, exist_ok=True)
        tmp = folder + f".{os.getpid()}.tmp"
        log.warning("reconstructing the two_walls map into %s (first use, about a minute)", folder)
        reconstruct_scenario(str(EXAMPLES / "two_walls.yaml"), tmp, SurveyOptions(threads=threads))
        os.rename(tmp, folder)
    with open(report_path, encoding="utf-8") as fh:
        report = json.load(fh)
    with open(EXAMPLES / "two_walls.yaml", encoding="utf-8") as fh:
        doc = yaml.safe_load(fh)
    al = report["alignment"]
    doc["name"] = "colmap_two_walls"
    doc["landmarks"] = {"source": "colmap", "path": "two_walls/sparse", "min_track_length": TWO_WALLS_MIN_TRACK,
                        "max_reprojection_error": 2.0, "scale": float(al["landmarks.scale"]),
                        "transform": al["landmarks.transform"]}  # fmt: skip
    doc["camera"] = {"model": "pinhole", "colmap_camera_id": 1, "max_range": 6.0}
    doc.setdefault("field", {})["cull_backfaces"] = True
    path = os.path.join(cache_dir, "colmap_two_walls.yaml")
    atomic_write(path, "# two_walls with the real map of benchmarks/localizer.py (generated)\n"
                 + yaml.safe_dump(doc, sort_keys=False))  # fmt: skip
    return path, report


def matchable_scenario(sc, camera):
    """``sc`` with ``landmarks.matchable`` on (its defaults: scale ratio 2, angle margin 45 deg) at
    the focal length of the localizer's ``camera`` (its images' scale)."""
    lm = sc.landmarks
    m = replace(lm.matchable, enabled=True, focal_px=float(math.sqrt(camera.fx * camera.fy)))
    return replace(sc, landmarks=replace(lm, matchable=m))


def scenario_path(name, cache_dir):
    if name not in SCENES:
        raise ValueError(f"--scenes: unknown scene {name!r}; expected some of {', '.join(SCENES)}")
    if SCENES[name] is None:
        return two_walls_map(cache_dir)
    p = EXAMPLES / SCENES[name]
    rep = p.parent / Path(SCENES[name]).stem / "reconstruction.json"
    with open(rep, encoding="utf-8") as fh:
        return str(p), json.load(fh)


def _reconstruction_summary(rep):
    keys = ("images", "registered_images", "points", "mean_track_length", "mean_reprojection_error_px")
    out = {k: rep.get(k) for k in keys}
    out["alignment_residual_rms_m"] = rep.get("alignment", {}).get("residual_rms_m")
    out["surface_distance"] = rep.get("surface_distance")
    return out


def scaled_camera(camera, width, height):
    """The pinhole ``camera`` at ``width`` x ``height`` px: the intrinsics scaled per axis (same FoV)."""
    from field import PinholeCamera

    if width is None and height is None:
        return camera
    w = int(width or round(camera.width * height / camera.height))
    h = int(height or round(camera.height * w / camera.width))
    if w < 16 or h < 16:
        raise ValueError(f"--width/--height: at least 16 px, got {w}x{h}")
    sx, sy = w / camera.width, h / camera.height
    return PinholeCamera(camera.fx * sx, camera.fy * sy, camera.cx * sx, camera.cy * sy, w, h, camera.min_range,
                         camera.max_range)  # fmt: skip


def _round(a, digits=6):
    return [None if not math.isfinite(float(v)) else round(float(v), digits) for v in np.asarray(a).ravel()]


def _map_context(points, positions, max_range):
    """Per pose: distance (m) to the nearest map point and the number of map points within ``max_range``."""
    near = np.empty(len(positions))
    within = np.empty(len(positions), dtype=np.int64)
    for k, p in enumerate(positions):
        d = np.linalg.norm(points - p, axis=1)
        near[k] = d.min() if d.size else np.inf
        within[k] = int((d <= max_range).sum())
    return near, within


def _real_record(r, fmap_points, max_range):
    near, within = _map_context(fmap_points, r.positions, max_range)
    s = r.summary()
    return {
        "summary": {k: s[k] for k in ("poses", "success_rate", "failure_rate", "failures", "median_position_error_m",
                                      "p90_position_error_m", "median_rotation_error_deg", "mean_inliers",
                                      "median_inliers", "seconds_per_pose")},
        "per_pose": {**{k: v for k, v in r.per_pose().items() if k != "estimated_positions"},
                     "nearest_map_point_m": _round(near, 4), "map_points_in_range": within.tolist()},
    }  # fmt: skip


def _sim_record(loc):
    from planner.evaluation.localization import FAILURE_NAMES

    return {"failure_rate": float(loc.failure_rate), "median_position_error_m": float(loc.median_position_error),
            "position_error_m": _round(np.where(loc.success, loc.position_error, np.nan), 9),
            "n_visible": [int(v) for v in loc.n_visible],
            "status": [FAILURE_NAMES[int(c)] for c in loc.status]}  # fmt: skip


def random_poses(world, n, seed, z_range=(0.8, 2.0)):
    """``n`` collision-free poses (R_world_cam (n, 3, 3), t (n, 3)) in the world's bounds, uniform
    position (z in ``z_range`` clipped to the bounds) and yaw, level camera."""
    from field.rotations import yaw_to_matrix

    rng = np.random.default_rng(seed)
    lo, hi = np.array(world.bounds[0], float), np.array(world.bounds[1], float)
    zlo, zhi = max(lo[2], z_range[0]), min(hi[2], z_range[1])
    got_t, got_R = [], []
    tries = 0
    while sum(len(t) for t in got_t) < n:
        tries += 1
        if tries > 200:
            raise ValueError(f"--poses: found only {sum(len(t) for t in got_t)} collision-free poses in 200 rounds")
        m = 4 * n
        t = rng.uniform([lo[0], lo[1], zlo], [hi[0], hi[1], zhi], size=(m, 3))
        yaw = rng.uniform(-math.pi, math.pi, size=m)
        ok = world.collision.is_valid_many(t) & ~world.collision.inside_solid(t)
        got_t.append(t[ok])
        got_R.append(yaw_to_matrix(yaw[ok]))
    return np.concatenate(got_R)[:n], np.concatenate(got_t)[:n]


def run_scene(task):
    """Everything for one scene (runs in a worker process): plans, localizations, correlation."""
    from benchmarks.metric_validity import spearman
    from planner import plan
    from planner.evaluation.colmap_localizer import (
        ColmapLocalizer,
        ColmapLocalizerOptions,
        localization_map,
        survey_texture_seed,  # fmt: skip
    )
    from planner.evaluation.evaluate import evaluate_path, localization_camera, localize_poses
    from planner.worlds import load_scenario
    from scenes import build_field, build_world

    name, o = task
    path, rep = scenario_path(name, o["cache_dir"])
    sc0 = load_scenario(path)
    world = build_world(sc0)
    fmap = localization_map(sc0, world)
    tex = survey_texture_seed(sc0.landmarks.path)
    camera = scaled_camera(localization_camera(sc0), o["width"], o["height"])
    if o.get("matchable"):
        sc0 = matchable_scenario(sc0, camera)
    loc = ColmapLocalizer(world, fmap, camera, ColmapLocalizerOptions(seed=0, texture_seed=tex or 0))
    max_range = float(sc0.camera.max_range)
    out = {"scene": name, "scenario": sc0.name, "scenario_path": os.path.relpath(path) if SCENES[name] else path,
           "reconstruction": _reconstruction_summary(rep), "map_points": int(fmap.n_points),
           "field_landmarks": int(len(world.landmarks)), "texture_seed": tex,
           "camera": {"scenario": [localization_camera(sc0).width, localization_camera(sc0).height],
                      "localizer": [camera.width, camera.height], "fx": camera.fx, "fy": camera.fy},
           "max_range_m": max_range, "runs": []}  # fmt: skip
    t_scene = time.perf_counter()
    for seed in o["seeds"]:
        for setting, overrides in SETTINGS.items():
            sc = sc0
            if setting == "aware" and sc.field.kernel not in ("auto", "position_trace"):
                sc = replace(sc, field=replace(sc.field, kernel="position_trace"))
            t0 = time.perf_counter()
            res = plan(sc, seed=seed, max_iterations=o["max_iterations"], time_limit=o["time_limit"], **overrides)
            rec = {"seed": seed, "setting": setting, "solved": bool(res.solved), "status": res.status,
                   "iterations": int(res.iterations), "planning_time_s": float(res.planning_time),
                   "path_length_m": float(res.path_length) if res.solved else None}  # fmt: skip
            log.info("%s %s seed %d: %s, %.2f m, %d iterations (%.1f s)", name, setting, seed, res.status,
                     res.path_length if res.solved else float("nan"), res.iterations, time.perf_counter() - t0)
            if res.solved and len(res.positions) >= 2:
                ev = evaluate_path(sc, world, res.positions, res.rotations, seed, spacing=o["spacing"])
                t1 = time.perf_counter()
                real = loc.localize(ev.rotations, ev.positions)
                rec["real_seconds"] = time.perf_counter() - t1
                rec["simulated"] = _sim_record(ev.localization)
                rec["real"] = _real_record(real, fmap.points, max_range)
                log.info("  real: failure %.3f, median %.4f m; simulated: failure %.3f, median %.4f m (%d poses, "
                         "%.1f s)", real.summary()["failure_rate"], real.summary()["median_position_error_m"],
                         ev.localization.failure_rate, ev.localization.median_position_error, len(ev.positions),
                         rec["real_seconds"])  # fmt: skip
            out["runs"].append(rec)
    # the field against the real localizer at random poses
    R, t = random_poses(world, o["poses"], o["pose_seed"])
    sc_f = sc0 if sc0.field.kernel in ("auto", "position_trace") else replace(sc0, field=replace(sc0.field,
                                                                                                kernel="position_trace"))
    field = build_field(sc_f, world)
    value = np.asarray(field.metric(t, R, metric="position_trace", interpolation="trilinear", outside="clip"),
                       dtype=np.float64)  # fmt: skip
    t1 = time.perf_counter()
    real = loc.localize(R, t)
    sim = localize_poses(sc0, world, t, R, o["pose_seed"])
    ok = real.success
    err = np.where(ok, real.position_error, np.nan)
    sim_err = np.where(sim.success, sim.position_error, np.nan)
    rho_e, n_e = spearman(value, err)
    rho_s, n_s = spearman(value, ok.astype(float))
    rho_i, n_i = spearman(value, real.n_inliers.astype(float))
    srho_e, sn_e = spearman(value, sim_err)
    srho_s, sn_s = spearman(value, sim.success.astype(float))
    near, within = _map_context(fmap.points, t, max_range)
    rho_near, _ = spearman(near, ok.astype(float))
    rho_within, _ = spearman(within.astype(float), ok.astype(float))
    rho_inl_err, _ = spearman(real.n_inliers.astype(float), err)
    out["poses"] = {
        "n": int(len(t)), "seed": o["pose_seed"], "real_seconds": time.perf_counter() - t1,
        "spearman": {"field_vs_real_error": [rho_e, n_e], "field_vs_real_success": [rho_s, n_s],
                     "field_vs_real_inliers": [rho_i, n_i], "field_vs_simulated_error": [srho_e, sn_e],
                     "field_vs_simulated_success": [srho_s, sn_s],
                     "nearest_map_point_vs_real_success": rho_near,
                     "map_points_in_range_vs_real_success": rho_within,
                     "real_inliers_vs_real_error": rho_inl_err},
        "real": _real_record(real, fmap.points, max_range),
        "simulated_failure_rate": float(sim.failure_rate),
        "simulated_median_position_error_m": float(sim.median_position_error),
        "field_position_trace": _round(value, 6), "yaw_rad": _round(np.arctan2(R[:, 1, 2], R[:, 0, 2]), 4),
    }  # fmt: skip
    log.info("%s poses: rho(field, real error) %.3f (n %d), rho(field, real success) %.3f; simulated %.3f / %.3f",
             name, rho_e, n_e, rho_s, srho_e, srho_s)
    out["seconds"] = time.perf_counter() - t_scene
    return out


def _median(v):
    v = np.asarray([x for x in v if x is not None and math.isfinite(x)], dtype=float)
    return float(np.median(v)) if v.size else float("nan")


def summarize(scene):
    """Per setting: pooled over seeds, both localizers; the paired length ratio; the targets."""
    table = {}
    for setting in SETTINGS:
        runs = [r for r in scene["runs"] if r["setting"] == setting and "real" in r]
        real_status = [s for r in runs for s in r["real"]["per_pose"]["status"]]
        real_err = [e for r in runs for e, s in zip(r["real"]["per_pose"]["position_error_m"],
                                                   r["real"]["per_pose"]["status"]) if s == "ok"]  # fmt: skip
        sim_status = [s for r in runs for s in r["simulated"]["status"]]
        sim_err = [e for r in runs for e in r["simulated"]["position_error_m"]]
        inl = [i for r in runs for i in r["real"]["per_pose"]["n_inliers"]]
        table[setting] = {
            "runs": len(runs), "poses": len(real_status),
            "path_length_m": float(np.mean([r["path_length_m"] for r in runs])) if runs else float("nan"),
            "real_failure_rate": float(np.mean([s != "ok" for s in real_status])) if real_status else float("nan"),
            "real_failures": {k: real_status.count(k) for k in sorted(set(real_status) - {"ok"})},
            "real_median_error_m": _median(real_err),
            "real_median_inliers": float(np.median(inl)) if inl else float("nan"),
            "simulated_failure_rate": float(np.mean([s != "ok" for s in sim_status])) if sim_status else float("nan"),
            "simulated_median_error_m": _median(sim_err),
        }  # fmt: skip
    lo, aw = table["length_only"], table["aware"]
    pairs = {}
    for r in scene["runs"]:
        if r.get("path_length_m") is not None:
            pairs.setdefault(r["seed"], {})[r["setting"]] = r["path_length_m"]
    ratios = [p["aware"] / p["length_only"] for p in pairs.values() if len(p) == 2 and p["length_only"] > 0]
    ratio = float(np.mean(ratios)) if ratios else float("nan")

    def cut(a, b):
        return float("nan") if not (math.isfinite(a) and math.isfinite(b)) or a == 0 else 1.0 - b / a

    targets = {}
    for loc in ("real", "simulated"):
        fc = cut(lo[f"{loc}_failure_rate"], aw[f"{loc}_failure_rate"])
        mc = cut(lo[f"{loc}_median_error_m"], aw[f"{loc}_median_error_m"])
        targets[loc] = {
            "failure_rate_cut": fc,
            "failure_rate_cut_held": (None if lo[f"{loc}_failure_rate"] == 0 else bool(fc >= TARGETS["failure_rate_cut"])),
            "median_error_cut": mc, "median_error_cut_held": bool(mc >= TARGETS["median_error_cut"]),
        }  # fmt: skip
    sp = scene.get("poses", {}).get("spearman", {})
    rho_e = sp.get("field_vs_real_error", [float("nan")])[0]
    rho_s = sp.get("field_vs_real_success", [float("nan")])[0]
    targets["length_ratio"] = ratio
    targets["length_ratio_held"] = bool(ratio <= TARGETS["length_ratio_max"])
    targets["rho_error_held"] = bool(abs(rho_e) >= TARGETS["abs_rho_min"]) if math.isfinite(rho_e) else False
    targets["rho_success_held"] = bool(abs(rho_s) >= TARGETS["abs_rho_min"]) if math.isfinite(rho_s) else False
    return {"settings": table, "length_ratios": ratios, "targets": targets}


def machine():
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    return {"host": socket.gethostname(), "platform": platform.platform(), "python": platform.python_version(),
            "cpu_count": os.cpu_count(), "load_average": list(load) if load else None}  # fmt: skip


def versions():
    import importlib.metadata as md

    out = {}
    for pkg in ("numpy", "numba", "pycolmap", "embreex", "trimesh", "ompl"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    return out


def _git_revision():
    import subprocess

    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                              cwd=Path(__file__).resolve().parent).stdout.strip() or None  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None


def _log_setup():
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m benchmarks.localizer", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="smoke run: room, 1 seed, 160x120 images, 4 poses")
    p.add_argument("--scenes", default=",".join(DEFAULT_SCENES), help="comma-separated: room, two_walls, warehouse")
    p.add_argument("--seeds", type=int, default=5, help="seeds 0 .. N-1")
    p.add_argument("--poses", type=int, default=200, help="random poses per scene for the correlation")
    p.add_argument("--width", type=int, default=None, help="localizer image width, px (default: the camera's)")
    p.add_argument("--height", type=int, default=None, help="localizer image height, px")
    p.add_argument("--spacing", type=float, default=0.1, help="m between localized poses along a path")
    p.add_argument("--max-iterations", type=int, default=1500, help="planner iterations (fixed: reproducible)")
    _sweep.add_arguments(p, jobs_default=1, jobs_help="scenes in parallel processes")
    p.add_argument("--cache-dir", default=None, help="where the two_walls map is reconstructed (default: the cache)")
    p.add_argument("--matchable", action="store_true",
                   help="fields with landmarks.matchable (windows from the tracks, at the localizer's focal length)")
    p.add_argument("--out", default="benchmarks/results/localizer.json")
    a = p.parse_args(argv)
    _log_setup()
    try:
        _sweep.check_arguments(a)
    except ValueError as exc:
        raise SystemExit(str(exc)) from None
    if a.quick:
        a.scenes, a.seeds, a.poses, a.width, a.height, a.spacing, a.max_iterations = "room", 1, 4, 160, 120, 1.0, 300
    for key, v, lo in (("--seeds", a.seeds, 1), ("--poses", a.poses, 3), ("--max-iterations", a.max_iterations, 1),
                       ("--jobs", a.jobs, 1)):  # fmt: skip
        if v < lo:
            raise SystemExit(f"{key}: must be >= {lo}, got {v}")
    for key, v in (("--width", a.width), ("--height", a.height)):
        if v is not None and v < 16:
            raise SystemExit(f"--width/--height: at least 16 px, got {key} {v}")
    if not (math.isfinite(a.spacing) and a.spacing > 0):
        raise SystemExit(f"--spacing: must be > 0 m, got {a.spacing}")
    scenes = [s.strip() for s in a.scenes.split(",") if s.strip()]
    for s in scenes:
        if s not in SCENES:
            raise SystemExit(f"--scenes: unknown scene {s!r}; expected some of {', '.join(SCENES)}")
    o = {"seeds": list(range(a.seeds)), "poses": a.poses, "pose_seed": 1000, "width": a.width, "height": a.height,
         "spacing": a.spacing, "max_iterations": a.max_iterations, "time_limit": 600.0,
         "cache_dir": a.cache_dir or _default_cache(), "matchable": bool(a.matchable)}  # fmt: skip
    started = datetime.now(UTC).isoformat(timespec="seconds")
    load_before = machine()["load_average"]
    t0 = time.perf_counter()
    tasks = [(s, o) for s in scenes]
    results = []
    errors = {}

    def write():  # after every finished scene: a killed run keeps what it did
        done = sorted(results, key=lambda r: scenes.index(r["scene"]))
        doc = {"benchmark": "localizer", "quick": bool(a.quick), "started": started,
               "wall_time_s": time.perf_counter() - t0, "revision": _git_revision(),
               "scenes_asked": scenes, "complete": len(done) == len(scenes), "errors": errors,
               "options": {k: v for k, v in o.items() if k != "cache_dir"}, "targets": TARGETS,
               "sweep": _sweep.mode_of(a.jobs, a.scheduler, a.workers),
               "machine": machine() | {"load_average_at_start": load_before}, "versions": versions(),
               "scenes": done}  # fmt: skip
        os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
        atomic_write(a.out, json.dumps(doc, indent=1, allow_nan=True) + "\n")

    def finished(_scene, r):
        r["summary"] = summarize(r)
        results.append(r)
        write()

    def failed(scene, exc):  # the other scenes still finish and are written; exit status 1
        log.error("scene %s failed: %s: %s", scene, type(exc).__name__, exc)
        errors[scene] = f"{type(exc).__name__}: {exc}"
        write()

    # one task per scene (benchmarks._sweep: serial, --jobs processes, or Dask)
    _sweep.run_sweep(run_scene, {t[0]: t for t in tasks}, jobs=a.jobs, scheduler=a.scheduler, workers=a.workers,
                     on_result=finished, on_error=failed)  # fmt: skip
    results.sort(key=lambda r: scenes.index(r["scene"]))
    for r in results:
        s = r["summary"]
        for k, v in s["settings"].items():
            log.info("%s %-11s real fail %.3f med %.4f m | sim fail %.3f med %.4f m | %.2f m", r["scene"], k,
                     v["real_failure_rate"], v["real_median_error_m"], v["simulated_failure_rate"],
                     v["simulated_median_error_m"], v["path_length_m"])  # fmt: skip
        log.info("%s targets: %s", r["scene"], json.dumps(s["targets"]))
    return 1 if errors else 0


if __name__ == "__main__":
    try:
        raise SystemExit(main())
    except (ValueError, OSError) as exc:  # an unreachable or malformed --scheduler
        sys.exit(str(exc))
