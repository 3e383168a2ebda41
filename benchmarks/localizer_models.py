"""What should the field model so that it ranks the real localizer? (issue 27 item 4, issue 29 item 2)

``benchmarks/localizer.py`` stores, per scene, 200 random collision-free poses and the real
localizer's outcome at each (status, position error, inliers; rendered image, SIFT, matching
against the COLMAP map, RANSAC PnP). That outcome does not depend on the field, so a candidate
field model is judged at the same poses without running the localizer again: this script builds
each candidate (the field, ``kernel="info"``, trilinear, and the exact point cloud with the
scenario's pinhole camera and the same model) and ranks every metric of
:data:`field.metrics.METRICS` against the real outcome (Spearman): against success (ok = 1),
against the position error among localized poses, and against the RANSAC inlier count.

Candidates (each with the scenario's back-face culling):

- ``today``: the scenario as it is (range ``camera.max_range``: 3.5 m room, 6 m two_walls, 5 m
  warehouse; the non-negative visibility fit, today's default);
- ``today_signed_visibility``: the same with the signed visibility fit
  (``field.visibility.nonnegative: false``), the default when ``localizer.json`` was recorded:
  its field reproduces that JSON's ``field_position_trace``;
- ``unlimited_range``: no range cut-off (a real camera matches texture much farther);
- ``min_range_1.0`` / ``min_range_1.5``: a near cut-off (closer landmarks add nothing), with
  today's far range and without one (``_unlimited``); values picked on the room, the other scenes
  held out;
- ``matchable``: the matchable windows of :mod:`scenes.landmarks_matchable` with values fixed by
  SIFT's invariances, not fitted here: a point counts where its image scale is within a factor
  2 (an octave either way) of the scales its track saw it at, and its viewing direction within
  45 deg of the directions the track saw it from; the image scale is that of the localizer's
  camera (the benchmark localizes 320x240 images, focal 200 px, against a map of 640x480 survey
  images, focal 400 px: a point seen from 6 m in the survey has the same pixel size at 3 m);
- ``matchable_harmonic``: the matchable windows with the field's harmonic visibility of degree 6
  (the room's scenario uses the quadratic; two_walls already the harmonic): how much of the gap
  between field and point cloud is the smooth visibility;
- ``matchable_scale_only`` / ``matchable_angle_only``: one of the two windows alone;
- ``matchable_survey_focal``: the windows at the survey's focal length (as if the localizer used
  the survey's 640x480 images): shows what the image-scale correction does;
- ``matchable_scale1`` / ``matchable_scale4``: the scale window's sensitivity (reported, not chosen).

Besides the metrics, per scene and model: how many matchable landmarks the pinhole image holds,
for the localized and the failed poses (why a pose fails, with the data).

    python -m benchmarks.localizer_models --out benchmarks/results/localizer_models.json
    python -m benchmarks.localizer_models --quick --out /tmp/localizer_models_quick.json
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import time
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from field.atomic import atomic_write

log = logging.getLogger("benchmarks.localizer_models")

RESULTS = Path(__file__).resolve().parent / "results" / "localizer.json"

#: The window parameters fixed from SIFT's invariances (not fitted to the poses).
SCALE_RATIO = 2.0
MAX_ANGLE_DEG = 45.0

#: Candidate models: name -> overrides (``min_range`` m, ``max_range`` m / None / "today",
#: ``matchable`` None or (scale_ratio, max_angle_deg, focal "localizer" | "survey")).
MODELS = {
    "today": {"min_range": None, "max_range": "today", "matchable": None},
    "today_signed_visibility": {"min_range": None, "max_range": "today", "matchable": None, "signed": True},
    "unlimited_range": {"min_range": None, "max_range": None, "matchable": None},
    "min_range_1.0": {"min_range": 1.0, "max_range": "today", "matchable": None},
    "min_range_1.5": {"min_range": 1.5, "max_range": "today", "matchable": None},
    "min_range_1.0_unlimited": {"min_range": 1.0, "max_range": None, "matchable": None},
    "min_range_1.5_unlimited": {"min_range": 1.5, "max_range": None, "matchable": None},
    "matchable": {"min_range": None, "max_range": None, "matchable": (SCALE_RATIO, MAX_ANGLE_DEG, "localizer")},
    "matchable_harmonic": {"min_range": None, "max_range": None, "matchable": (SCALE_RATIO, MAX_ANGLE_DEG, "localizer"),
                           "harmonic": 6},
    "matchable_scale_only": {"min_range": None, "max_range": None, "matchable": (SCALE_RATIO, 180.0, "localizer")},
    "matchable_angle_only": {"min_range": None, "max_range": None, "matchable": (100.0, MAX_ANGLE_DEG, "localizer")},
    "matchable_survey_focal": {"min_range": None, "max_range": None, "matchable": (SCALE_RATIO, MAX_ANGLE_DEG, "survey")},
    "matchable_scale1": {"min_range": None, "max_range": None, "matchable": (1.0, MAX_ANGLE_DEG, "localizer")},
    "matchable_scale4": {"min_range": None, "max_range": None, "matchable": (4.0, MAX_ANGLE_DEG, "localizer")},
}  # fmt: skip
#: Models whose field is built too (the others: point cloud only; a field build costs a minute).
FIELD_MODELS = ("today", "today_signed_visibility", "unlimited_range", "min_range_1.5_unlimited", "matchable",
                "matchable_harmonic")
QUICK_MODELS = ("today", "matchable")
#: Where the near cut-off was picked (the other scenes are held out for it).
PICKED_ON = "room"


def variant(sc, model, localizer_focal):
    """The scenario ``sc`` with a candidate ``model`` (a :data:`MODELS` entry) applied."""
    cam, fld, lm = sc.camera, sc.field, sc.landmarks
    if model["min_range"] is not None:
        cam = replace(cam, min_range=float(model["min_range"]))
    if model["max_range"] != "today":
        cam = replace(cam, max_range=model["max_range"])
        fld = replace(fld, max_range=None)
    if model["matchable"] is not None:
        k, ang, focal = model["matchable"]
        fpx = float(localizer_focal) if focal == "localizer" else None  # None: the scenario (survey) camera's
        lm = replace(lm, matchable=replace(lm.matchable, enabled=True, scale_ratio=float(k), max_angle_deg=float(ang),
                                           focal_px=fpx))  # fmt: skip
    if model.get("harmonic"):
        fld = replace(fld, visibility=replace(fld.visibility, model="harmonic", degree=int(model["harmonic"])))
    if model.get("signed"):
        fld = replace(fld, visibility=replace(fld.visibility, nonnegative=False))
    return replace(sc, camera=cam, field=replace(fld, kernel="info"), landmarks=lm)


def in_view_counts(world, sc_v, windows, t, R, normals):
    """(N,) int: landmarks inside the pinhole image of ``sc_v``'s camera, in its range, facing the
    camera (with ``normals``) and in their window (with ``windows``)."""
    from planner.evaluation.evaluate import localization_camera

    cam = localization_camera(sc_v)
    lm = np.asarray(world.landmarks)
    out = np.zeros(len(t), dtype=np.int64)
    wm = None if windows is None else windows.mask(t, lm)
    for q in range(len(t)):
        d = lm - t[q]
        pc = d @ R[q]  # camera coordinates (R_world_cam)
        z = pc[:, 2]
        ok = z > 1e-9
        u = cam.fx * pc[:, 0] / np.where(ok, z, 1.0) + cam.cx
        v = cam.fy * pc[:, 1] / np.where(ok, z, 1.0) + cam.cy
        ok &= (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)
        dist = np.linalg.norm(d, axis=1)
        ok &= dist >= cam.min_range
        if cam.max_range is not None:
            ok &= dist <= cam.max_range
        if normals is not None:
            ok &= np.einsum("ij,ij->i", -d, normals) > 0
        if wm is not None:
            ok &= wm[q]
        out[q] = int(ok.sum())
    return out


def _rho(values, ok, err, inl):
    from benchmarks.metric_validity import spearman

    s, ns = spearman(values, ok.astype(float))
    e, ne = spearman(values, err)
    i, ni = spearman(values, inl)
    return {"success": s, "error": e, "inliers": i, "n_success": ns, "n_error": ne}


def score_scene(rec, models, with_field, quick):
    """All candidate models of one scene of ``localizer.json`` (``rec``), every metric, both sources."""
    from benchmarks.localizer import _default_cache, scenario_path
    from field import PointCloudInformation
    from field.metrics import METRICS
    from field.rotations import yaw_to_matrix
    from planner.worlds import load_scenario
    from scenes import build_field, build_world, camera_visibility, field_normals, field_windows

    name = rec["scene"]
    path, _ = scenario_path(name, _default_cache())
    sc = load_scenario(path)
    world = build_world(sc)
    pp = rec["poses"]["real"]["per_pose"]
    n = 12 if quick else len(pp["status"])
    t = np.asarray(pp["positions"], dtype=np.float64)[:n]
    R = yaw_to_matrix(np.asarray(rec["poses"]["yaw_rad"], dtype=np.float64)[:n])
    status = np.asarray(pp["status"])[:n]
    ok = status == "ok"
    err = np.array([e if (s == "ok" and e is not None) else np.nan for e, s in zip(pp["position_error_m"], status)])
    inl = np.asarray(pp["n_inliers"], dtype=np.float64)[:n]
    focal = math.sqrt(rec["camera"]["fx"] * rec["camera"]["fy"])
    out = {"scene": name, "scenario": sc.name, "poses": int(n), "localized": int(ok.sum()),
           "localizer_focal_px": focal, "landmarks": int(len(world.landmarks)), "models": {}}  # fmt: skip
    normals = field_normals(sc, world)
    m = world.colmap

    def pcts(x, scale=1.0):
        return [round(float(v) * scale, 3) for v in np.percentile(x, [5, 50, 95])]

    out["map"] = {"observation_min_distance_m_p5_50_95": pcts(m.observation_min_distance),
                  "observation_max_distance_m_p5_50_95": pcts(m.observation_max_distance),
                  "observation_spread_deg_p5_50_95": pcts(m.observation_spread, 180.0 / math.pi),
                  "survey_focal_px": float(np.median(m.observation_focal_px)),
                  "camera_max_range_m": sc.camera.max_range}  # fmt: skip
    for mname in models:
        t0 = time.perf_counter()
        sc_v = variant(sc, MODELS[mname], focal)
        windows = field_windows(sc_v, world)
        entry = {"spec": MODELS[mname], "point_cloud": {}, "field": None}
        pc = PointCloudInformation(world.landmarks, world.camera_sigma, normals, windows=windows)
        vis = camera_visibility(sc_v)
        for metric in METRICS:
            entry["point_cloud"][metric] = _rho(pc.metric(t, R, vis, metric=metric), ok, err, inl)
        if with_field and (mname in FIELD_MODELS or quick):
            if quick:
                sc_v = replace(sc_v, field=replace(sc_v.field, voxel_size=1.0))
            t1 = time.perf_counter()
            f = build_field(sc_v, world)
            entry["field_build_s"] = time.perf_counter() - t1
            entry["field_max_range_m"] = f.max_range
            entry["field"] = {}
            for metric in METRICS:
                v = f.metric(t, R, metric=metric, interpolation="trilinear", outside="clip")
                entry["field"][metric] = _rho(np.asarray(v, dtype=np.float64), ok, err, inl)
        counts = in_view_counts(world, sc_v, windows, t, R, normals)
        entry["in_view"] = {"median_localized": float(np.median(counts[ok])) if ok.any() else None,
                            "median_failed": float(np.median(counts[~ok])) if (~ok).any() else None,
                            "zero_in_view_failed": int(((counts == 0) & ~ok).sum()),
                            "zero_in_view_localized": int(((counts == 0) & ok).sum()),
                            "rho": _rho(counts.astype(float), ok, err, inl)}  # fmt: skip
        if windows is not None:
            entry["windows"] = {"median_min_distance_m": float(np.median(windows.min_distance)),
                                "median_max_distance_m": float(np.median(windows.max_distance)),
                                "median_half_angle_deg": float(np.degrees(np.median(windows.half_angle))),
                                "reach_m": windows.reach}  # fmt: skip
        entry["seconds"] = time.perf_counter() - t0
        pt = entry["point_cloud"]["position_trace"]
        fpt = (entry["field"] or {}).get("position_trace", {})
        log.info("%s %-24s position_trace: point cloud success %+.2f error %+.2f | field success %s error %s (%.0f s)",
                 name, mname, pt["success"], pt["error"], _fmt(fpt.get("success")), _fmt(fpt.get("error")),
                 entry["seconds"])  # fmt: skip
        out["models"][mname] = entry
    return out


def _fmt(v):
    return "-" if v is None or not math.isfinite(v) else f"{v:+.2f}"


def judge(scenes):
    """Per scene: the best metric per source and model by the mean of ``rho(success)`` and
    ``-rho(error)`` (what the issue's target asks, both at |rho| >= 0.6), and whether
    ``position_trace`` from the field is beaten by a matrix metric from the field."""
    out = {}
    for s in scenes:
        row = {}
        for mname, e in s["models"].items():
            for src in ("field", "point_cloud"):
                table = e.get(src)
                if not table:
                    continue
                score = {m: _score(v) for m, v in table.items()}
                best = max(score, key=lambda m: -math.inf if not math.isfinite(score[m]) else score[m])
                row[f"{mname}/{src}"] = {"best_metric": best, "best_score": score[best],
                                         "position_trace_score": score["position_trace"],
                                         "target_held": bool(abs(table["position_trace"]["success"]) >= 0.6
                                                             and abs(table["position_trace"]["error"]) >= 0.6)}  # fmt: skip
        out[s["scene"]] = row
    return out


def _score(v):
    s, e = v["success"], v["error"]
    if not (math.isfinite(s) and math.isfinite(e)):
        return float("nan")
    return 0.5 * (s - e)


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m benchmarks.localizer_models", description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="smoke run: room, 12 poses, two models, a 1 m field")
    p.add_argument("--results", default=str(RESULTS), help="the localizer benchmark's JSON (poses and real outcomes)")
    p.add_argument("--scenes", default=None, help="comma-separated scenes of that JSON (default: all)")
    p.add_argument("--models", default=None, help=f"comma-separated of {', '.join(MODELS)} (default: all)")
    p.add_argument("--no-field", action="store_true", help="point cloud only (no field builds)")
    p.add_argument("--out", default="benchmarks/results/localizer_models.json")
    a = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    with open(a.results, encoding="utf-8") as fh:
        src = json.load(fh)
    recs = src["scenes"]
    names = [r["scene"] for r in recs]
    want = (["room"] if a.quick else names) if a.scenes is None else [s.strip() for s in a.scenes.split(",") if s.strip()]
    for s in want:
        if s not in names:
            raise SystemExit(f"--scenes: {s!r} is not in {a.results} (it has {', '.join(names)})")
    models = list(QUICK_MODELS if a.quick else MODELS) if a.models is None else [m.strip() for m in a.models.split(",")]
    for m in models:
        if m not in MODELS:
            raise SystemExit(f"--models: unknown model {m!r}; expected some of {', '.join(MODELS)}")
    started = datetime.now(UTC).isoformat(timespec="seconds")
    t0 = time.perf_counter()
    done = []
    for r in recs:
        if r["scene"] in want:
            done.append(score_scene(r, models, not a.no_field, a.quick))
    from benchmarks.localizer import _git_revision, machine, versions

    doc = {"benchmark": "localizer_models", "quick": bool(a.quick), "started": started,
           "wall_time_s": time.perf_counter() - t0, "revision": _git_revision(),
           "source": {"results": os.path.relpath(a.results), "revision": src.get("revision"),
                      "options": src.get("options")},
           "window_parameters": {"scale_ratio": SCALE_RATIO, "max_angle_deg": MAX_ANGLE_DEG,
                                 "fixed_from": "SIFT invariances (an octave of scale either way, about 45 deg of "
                                               "viewpoint), not fitted to the poses"},
           "min_range_picked_on": PICKED_ON, "field_models": list(FIELD_MODELS), "models": models,
           "machine": machine(), "versions": versions(), "scenes": done, "judge": judge(done)}  # fmt: skip
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    atomic_write(a.out, json.dumps(doc, indent=1, allow_nan=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
