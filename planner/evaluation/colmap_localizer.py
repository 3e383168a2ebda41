"""The real localizer (``python -m planner evaluate DIR --localizer colmap``): images rendered along
the path, SIFT features, descriptor matching against a map, RANSAC PnP with refinement.

For every pose (camera-to-world ``R_world_cam``, camera centre ``t_world_cam``; the path
resampled every ``spacing`` m by :func:`planner.evaluation.localization.resample_path`):

1. render the scene with the scenario's pinhole camera (:class:`scenes.render.Renderer`, built
   once; the texture seed of the map's survey, :attr:`ColmapLocalizerOptions.texture_seed`);
2. extract SIFT keypoints and descriptors (``pycolmap.FeatureExtractor``, CPU);
3. match every descriptor to the map's (:func:`match_descriptors`: brute-force L2 nearest
   neighbour over the map's descriptors, Lowe's ratio test between the nearest point and the
   second-nearest *other* point, one image keypoint per map point), vectorized in chunks of
   :data:`planner.limits.MATCH_CHUNK_PAIRS` query-descriptor pairs;
4. estimate the pose by ``pycolmap.estimate_and_refine_absolute_pose`` (LO-RANSAC P3P, then
   non-linear refinement) with the known intrinsics, RANSAC seeded
   (:attr:`ColmapLocalizerOptions.seed`, single-threaded: the same inputs, the same pose).

Each pose records its keypoints, matches and inliers, the position error (m) and the rotation
error (deg) of the estimate against the true pose, and its status: ``ok``, ``no_pose`` (fewer
than 4 matches, or RANSAC found no pose), ``too_few_inliers`` (fewer than
:attr:`ColmapLocalizerOptions.min_inliers`, default :data:`planner.limits.COLMAP_MIN_INLIERS`) or
``error_above_threshold`` (position error above ``max_position_error``, default
:data:`planner.limits.COLMAP_MAX_POSITION_ERROR_M`, or rotation error above
``max_rotation_error_deg``, default :data:`planner.limits.COLMAP_MAX_ROTATION_ERROR_DEG`).

The trajectories are written in TUM format (:func:`tum_text`: ``timestamp tx ty tz qx qy qz qw``,
camera poses in the world frame, the timestamp the arc length along the resampled path at
:data:`planner.results.export.DEFAULT_SPEED`): the true poses, and the estimated poses where an
estimate exists (every status but ``no_pose``). The summary's ``ape_position_rmse_m`` /
``ape_position_mean_m`` are over exactly those poses, as ``evo_ape tum`` computes them on the two
files (no alignment).

Which map (:func:`localization_map`): the scenario's own COLMAP model when ``landmarks.source:
colmap`` (its ``database.db`` beside it gives the descriptors), else the scene's map,
reconstructed on first use (:mod:`scenes.reconstruction`) and cached under
:func:`map_cache_dir` by the scene's content hash (:func:`scene_map_key`).
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from dataclasses import dataclass

import numpy as np

from ..limits import (
    COLMAP_MAX_POSITION_ERROR_M,
    COLMAP_MAX_ROTATION_ERROR_DEG,
    COLMAP_MIN_INLIERS,
    LOWE_RATIO,
    MATCH_CHUNK_PAIRS,  # fmt: skip
)

__all__ = ["ColmapLocalizerOptions", "ColmapLocalizer", "ColmapLocalizationResult", "match_descriptors",
           "COLMAP_FAILURE_NAMES", "localization_map", "scene_map_key", "map_cache_dir", "tum_text",
           "TUM_MARKER", "TUM_FILES", "survey_texture_seed"]  # fmt: skip

log = logging.getLogger(__name__)

# Status codes of a localized pose.
OK = 0
NO_POSE = 1
TOO_FEW_INLIERS = 2
ERROR_ABOVE_THRESHOLD = 3
COLMAP_FAILURE_NAMES = {OK: "ok", NO_POSE: "no_pose", TOO_FEW_INLIERS: "too_few_inliers",
                        ERROR_ABOVE_THRESHOLD: "error_above_threshold"}  # fmt: skip

#: The first line of our TUM files starts with this (``planner.results.outfolder`` recognizes them).
TUM_MARKER = "# fisher-field-planner localization"
#: The TUM files ``evaluate --localizer colmap`` writes beside ``localization.json``:
#: ``{"estimated": ..., "true": ...}``.
TUM_FILES = {"estimated": "localization_estimated.tum", "true": "localization_true.tum"}


@dataclass(frozen=True)
class ColmapLocalizerOptions:
    """Settings of the real localizer.

    Attributes
    ----------
    ratio : float in (0, 1], Lowe's ratio: a match is kept when its distance to the best map point
        is below ``ratio`` times the distance to the second-best point
    min_inliers : int >= 4, fewer RANSAC inliers is ``too_few_inliers``
    max_position_error : float > 0, m; max_rotation_error_deg : float > 0, deg: above either is
        ``error_above_threshold``
    ransac_max_error : float > 0, px, RANSAC's inlier threshold on the reprojection error
    seed : int >= 0, RANSAC's random seed
    texture_seed : int >= 0, the renderer's texture seed (the map's survey must use the same)
    max_features : int >= 16, SIFT keypoints per image at most
    """

    ratio: float = LOWE_RATIO
    min_inliers: int = COLMAP_MIN_INLIERS
    max_position_error: float = COLMAP_MAX_POSITION_ERROR_M
    max_rotation_error_deg: float = COLMAP_MAX_ROTATION_ERROR_DEG
    ransac_max_error: float = 4.0
    seed: int = 0
    texture_seed: int = 0
    max_features: int = 8192

    def __post_init__(self):
        checks = {
            "ratio": _is_num(self.ratio) and 0 < self.ratio <= 1,
            "min_inliers": _is_int(self.min_inliers) and self.min_inliers >= 4,
            "max_position_error": _is_num(self.max_position_error) and self.max_position_error > 0,
            "max_rotation_error_deg": _is_num(self.max_rotation_error_deg) and self.max_rotation_error_deg > 0,
            "ransac_max_error": _is_num(self.ransac_max_error) and self.ransac_max_error > 0,
            "seed": _is_int(self.seed) and 0 <= self.seed < 2**31,
            "texture_seed": _is_int(self.texture_seed) and self.texture_seed >= 0,
            "max_features": _is_int(self.max_features) and self.max_features >= 16,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"localizer.{name}: invalid value {getattr(self, name)!r}")


def _is_num(v):
    return not isinstance(v, bool) and isinstance(v, (int, float, np.integer, np.floating)) and math.isfinite(v)


def _is_int(v):
    return not isinstance(v, bool) and isinstance(v, (int, np.integer))


# -- matching ------------------------------------------------------------------------------------


class _MapIndex:
    """The map's descriptors as float32 with their squared norms."""

    def __init__(self, fmap):
        self.map = fmap
        self.desc = np.ascontiguousarray(fmap.descriptors, dtype=np.float32)  # (D, 128)
        self.norms = np.einsum("ij,ij->i", self.desc, self.desc)  # (D,)


def match_descriptors(query, index, ratio):
    """Matches of image descriptors to map points.

    Parameters
    ----------
    query : (Q, 128) uint8, the image's SIFT descriptors
    index : a :class:`FeatureMap` or its prepared index (:class:`ColmapLocalizer` keeps one)
    ratio : float, Lowe's ratio between the best and the second-best map point's distance

    Returns
    -------
    query_idx, point_idx : (K,) int64, matched image descriptors and map points (each map point
        at most once: the query nearest to it), sorted by ``query_idx``
    """
    if not isinstance(index, _MapIndex):
        index = _MapIndex(index)
    q = np.ascontiguousarray(query, dtype=np.float32).reshape(-1, index.desc.shape[1])
    Q, D, M = len(q), len(index.desc), index.map.n_points
    if Q == 0 or M < 2:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    qn = np.einsum("ij,ij->i", q, q)
    step = max(1, MATCH_CHUNK_PAIRS // D)
    owners = index.map.owners
    best_p = np.empty(Q, dtype=np.int64)
    best_d = np.empty(Q, dtype=np.float32)
    second_d = np.empty(Q, dtype=np.float32)
    rows = np.arange(min(Q, step))
    for lo in range(0, Q, step):
        hi = min(Q, lo + step)
        r = rows[: hi - lo]
        d2 = q[lo:hi] @ index.desc.T  # (c, D) squared distances ||q||^2 + ||d||^2 - 2 q.d
        d2 *= -2.0
        d2 += qn[lo:hi, None]
        d2 += index.norms[None, :]
        j = np.argmin(d2, axis=1)  # the nearest descriptor: its point is the nearest point
        best_p[lo:hi] = owners[j]
        best_d[lo:hi] = d2[r, j]
        d2[owners[None, :] == best_p[lo:hi, None]] = np.inf  # the second-best *point*: another point's nearest
        second_d[lo:hi] = d2.min(axis=1)
    best = np.sqrt(np.maximum(best_d, 0.0))
    second = np.sqrt(np.maximum(second_d, 0.0))
    keep = np.flatnonzero(best < ratio * second)
    if keep.size == 0:
        return keep.astype(np.int64), keep.astype(np.int64)
    # one keypoint per map point: the nearest one
    order = np.lexsort((best[keep], best_p[keep]))
    kq, kp = keep[order], best_p[keep][order]
    first = np.concatenate([[True], kp[1:] != kp[:-1]])
    kq, kp = kq[first], kp[first]
    s = np.argsort(kq, kind="stable")
    return kq[s].astype(np.int64), kp[s].astype(np.int64)


# -- the result ----------------------------------------------------------------------------------


@dataclass
class ColmapLocalizationResult:
    """Per-pose outcome of :meth:`ColmapLocalizer.localize` (S poses).

    Attributes
    ----------
    positions : (S, 3) float64, m, true camera centres; rotations : (S, 3, 3), true ``R_world_cam``
    estimated_positions : (S, 3) float64 (NaN where no estimate); estimated_rotations : (S, 3, 3)
    n_keypoints, n_matches, n_inliers : (S,) int64
    position_error : (S,) float64, m; rotation_error : (S,) float64, rad (NaN where no estimate)
    status : (S,) int64, see :data:`COLMAP_FAILURE_NAMES`
    seconds : dict, total seconds of each stage (render, extract, match, pnp)
    options : ColmapLocalizerOptions
    """

    positions: np.ndarray
    rotations: np.ndarray
    estimated_positions: np.ndarray
    estimated_rotations: np.ndarray
    n_keypoints: np.ndarray
    n_matches: np.ndarray
    n_inliers: np.ndarray
    position_error: np.ndarray
    rotation_error: np.ndarray
    status: np.ndarray
    seconds: dict
    options: ColmapLocalizerOptions

    @property
    def success(self):
        return self.status == OK

    @property
    def has_estimate(self):
        return self.status != NO_POSE

    def _ok(self, values):
        v = values[self.success]
        return v if v.size else np.array([np.nan])

    def summary(self):
        """JSON-ready headline numbers (the keys of the simulated localizer's summary where they
        mean the same, plus the success rate, inliers, APE and timings)."""
        S = int(self.status.size)
        est = self.has_estimate
        pe = self.position_error[est]
        total = sum(self.seconds.values())
        o = self.options
        return {
            "localizer": "colmap",
            "poses": S,
            "success_rate": float(np.mean(self.success)) if S else float("nan"),
            "failure_rate": float(np.mean(~self.success)) if S else float("nan"),
            "failures": {COLMAP_FAILURE_NAMES[c]: int(np.sum(self.status == c))
                         for c in (NO_POSE, TOO_FEW_INLIERS, ERROR_ABOVE_THRESHOLD)},  # fmt: skip
            "median_position_error_m": float(np.median(self._ok(self.position_error))),
            "p90_position_error_m": float(np.percentile(self._ok(self.position_error), 90)),
            "median_rotation_error_deg": math.degrees(float(np.median(self._ok(self.rotation_error)))),
            "p90_rotation_error_deg": math.degrees(float(np.percentile(self._ok(self.rotation_error), 90))),
            "estimated_poses": int(est.sum()),
            "ape_position_rmse_m": float(np.sqrt(np.mean(pe**2))) if pe.size else float("nan"),
            "ape_position_mean_m": float(np.mean(pe)) if pe.size else float("nan"),
            "mean_matches": float(np.mean(self.n_matches)) if S else float("nan"),
            "mean_inliers": float(np.mean(self.n_inliers)) if S else float("nan"),
            "median_inliers": float(np.median(self.n_inliers)) if S else float("nan"),
            "seconds_per_pose": {k: v / max(S, 1) for k, v in self.seconds.items()} | {"total": total / max(S, 1)},
            "thresholds": {"min_inliers": o.min_inliers, "max_position_error_m": o.max_position_error,
                           "max_rotation_error_deg": o.max_rotation_error_deg, "ratio": o.ratio,
                           "ransac_max_error_px": o.ransac_max_error, "ransac_seed": o.seed},  # fmt: skip
        }

    def per_pose(self):
        """JSON-ready per-pose record (``localization.json``'s ``per_pose``)."""

        def num(a, digits):
            return [None if not math.isfinite(float(v)) else round(float(v), digits) for v in a]

        est = [None if not np.isfinite(p).all() else [round(float(c), 9) for c in p] for p in self.estimated_positions]
        return {
            "positions": [[round(float(c), 6) for c in p] for p in self.positions],
            "estimated_positions": est,
            "position_error_m": num(self.position_error, 9),
            "rotation_error_deg": num(np.degrees(self.rotation_error), 6),
            "n_keypoints": [int(v) for v in self.n_keypoints],
            "n_matches": [int(v) for v in self.n_matches],
            "n_inliers": [int(v) for v in self.n_inliers],
            "status": [COLMAP_FAILURE_NAMES[int(c)] for c in self.status],
        }


# -- the localizer -------------------------------------------------------------------------------


class ColmapLocalizer:
    """Localize rendered images of a scene against a :class:`scenes.feature_map.FeatureMap`.

    Parameters
    ----------
    scene : ``scenes.World`` (or what :class:`scenes.render.Renderer` takes), world frame
    feature_map : scenes.feature_map.FeatureMap, world frame
    camera : pinhole intrinsics (``field.PinholeCamera``, :class:`scenes.render.Intrinsics`, ...)
    options : ColmapLocalizerOptions
    """

    def __init__(self, scene, feature_map, camera, options=None):
        try:
            import pycolmap
        except ImportError:
            raise ImportError("--localizer colmap needs pycolmap, an optional dependency: pip install -e "
                              "'.[colmap]' (or pip install pycolmap)") from None
        from scenes.colmap import quiet_colmap_logs
        from scenes.feature_map import FeatureMap
        from scenes.render import Intrinsics, Renderer

        if not isinstance(feature_map, FeatureMap):
            raise ValueError(f"feature_map: expected a scenes.feature_map.FeatureMap, got {type(feature_map).__name__}")
        self.options = options or ColmapLocalizerOptions()
        self.intrinsics = Intrinsics.of(camera)
        self.renderer = Renderer(scene)
        self.index = _MapIndex(feature_map)
        K = self.intrinsics
        self.camera = pycolmap.Camera(model="PINHOLE", width=K.width, height=K.height, params=[K.fx, K.fy, K.cx, K.cy])
        ext = pycolmap.FeatureExtractionOptions()
        ext.num_threads = 1
        ext.sift.max_num_features = int(self.options.max_features)
        with quiet_colmap_logs():  # not glog's "Creating SIFT CPU feature extractor" line
            self.extractor = pycolmap.FeatureExtractor.create(ext, device=pycolmap.Device.cpu)
        est = pycolmap.AbsolutePoseEstimationOptions()
        est.ransac.max_error = float(self.options.ransac_max_error)
        est.ransac.random_seed = int(self.options.seed)
        est.ransac.num_threads = 1
        self.estimation = est
        self.refinement = pycolmap.AbsolutePoseRefinementOptions()
        self._pycolmap = pycolmap

    def features(self, image):
        """``(uv (N, 2) float64 px, descriptors (N, 128) uint8)`` of one grayscale image (H, W) uint8."""
        kps, desc = self.extractor.extract_from_uint8_array(np.ascontiguousarray(image, dtype=np.uint8))
        uv = np.array([(k.x, k.y) for k in kps], dtype=np.float64).reshape(-1, 2)
        if len(uv) == 0:  # a view of untextured surfaces: no keypoint, an empty descriptor matrix
            return uv, np.zeros((0, 128), dtype=np.uint8)
        return uv, np.asarray(desc.data, dtype=np.uint8).reshape(len(uv), -1)

    def estimate(self, uv, points):
        """``(R_world_cam (3, 3), t_world_cam (3,), inliers)`` of RANSAC PnP + refinement from 2D-3D
        matches, or None when fewer than 4 matches or RANSAC finds no pose."""
        if len(uv) < 4:
            return None
        ans = self._pycolmap.estimate_and_refine_absolute_pose(np.ascontiguousarray(uv, dtype=np.float64),
                                                               np.ascontiguousarray(points, dtype=np.float64),
                                                               self.camera, self.estimation, self.refinement)  # fmt: skip
        if ans is None:
            return None
        T = np.asarray(ans["cam_from_world"].matrix(), dtype=np.float64)  # x_cam = R x_world + t
        R = T[:, :3].T
        return R, -R @ T[:, 3], int(ans["num_inliers"])

    def localize(self, R_world_cam, t_world_cam):
        """Localize at each pose (module docstring): a :class:`ColmapLocalizationResult`.

        ``ValueError`` naming the pose (``pose i``) for a camera centre inside a solid of the scene, a
        non-rotation or a non-finite value, before any image is rendered.
        """
        from .localization import pose_errors

        try:
            R, t = self.renderer.check_poses(R_world_cam, t_world_cam)
        except ValueError as exc:
            raise ValueError(f"localizer: pose {_pose_of(str(exc))}: {exc}") from None
        S = len(R)
        o = self.options
        out_t = np.full((S, 3), np.nan)
        out_R = np.full((S, 3, 3), np.nan)
        n_kp = np.zeros(S, dtype=np.int64)
        n_m = np.zeros(S, dtype=np.int64)
        n_in = np.zeros(S, dtype=np.int64)
        status = np.full(S, NO_POSE, dtype=np.int64)
        sec = {"render": 0.0, "extract": 0.0, "match": 0.0, "pnp": 0.0}
        for k in range(S):
            t0 = time.perf_counter()
            image = self.renderer.render(R[k : k + 1], t[k : k + 1], self.intrinsics, seed=o.texture_seed)[0]
            t1 = time.perf_counter()
            uv, desc = self.features(image)
            t2 = time.perf_counter()
            qi, pi = match_descriptors(desc, self.index, o.ratio)
            t3 = time.perf_counter()
            ans = self.estimate(uv[qi], self.index.map.points[pi])
            t4 = time.perf_counter()
            for key, a, b in (("render", t0, t1), ("extract", t1, t2), ("match", t2, t3), ("pnp", t3, t4)):
                sec[key] += b - a
            n_kp[k], n_m[k] = len(uv), len(qi)
            if ans is not None:
                out_R[k], out_t[k], n_in[k] = ans
                status[k] = OK
        pos_err = np.full(S, np.nan)
        rot_err = np.full(S, np.nan)
        has = status == OK
        if has.any():
            pos_err[has], rot_err[has] = pose_errors(out_t[has], out_R[has], t[has], R[has])
        few = has & (n_in < o.min_inliers)
        far = has & ~few & ((pos_err > o.max_position_error) | (rot_err > math.radians(o.max_rotation_error_deg)))
        status[few] = TOO_FEW_INLIERS
        status[far] = ERROR_ABOVE_THRESHOLD
        return ColmapLocalizationResult(t, R, out_t, out_R, n_kp, n_m, n_in, pos_err, rot_err, status, sec, o)


def _pose_of(message):
    """The pose index a renderer message names (``t_world_cam[i]`` / ``R_world_cam[i]``), or ``?``."""
    import re

    m = re.search(r"_world_cam\[(\d+)\]", message)
    return m.group(1) if m else "?"


# -- TUM files -----------------------------------------------------------------------------------


def path_times(positions):
    """(S,) float64 s: the arc length along the poses at :data:`planner.results.export.DEFAULT_SPEED`."""
    from ..results.export import DEFAULT_SPEED

    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    return s / DEFAULT_SPEED


def tum_text(times, positions, rotations, what, run_id=None):
    """TUM text: our marker line (:data:`TUM_MARKER`), the columns line, then ``timestamp tx ty tz
    qx qy qz qw`` per pose (s, m; camera-to-world, world frame); ``what`` names the trajectory."""
    from field.rotations import matrix_to_quat_wxyz, wxyz_to_xyzw

    from ..results.export import _num

    q = wxyz_to_xyzw(matrix_to_quat_wxyz(np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)))
    lines = [f"{TUM_MARKER}: {what} camera poses (world frame), run {run_id}", "# timestamp tx ty tz qx qy qz qw"]
    for ts, p, a in zip(np.asarray(times).reshape(-1), np.asarray(positions).reshape(-1, 3), q.reshape(-1, 4)):
        lines.append(" ".join(_num(v) for v in (ts, *p, *a)))
    return "\n".join(lines) + "\n"


def tum_files(result, run_id=None):
    """``{file name: text}`` of the true and the estimated trajectory (:data:`TUM_FILES`)."""
    times = path_times(result.positions)
    est = result.has_estimate
    return {
        TUM_FILES["true"]: tum_text(times, result.positions, result.rotations, "true", run_id),
        TUM_FILES["estimated"]: tum_text(times[est], result.estimated_positions[est],
                                         result.estimated_rotations[est], "estimated (colmap localizer)", run_id),
    }  # fmt: skip


# -- the map -------------------------------------------------------------------------------------


def map_cache_dir():
    """The cache folder of reconstructed scene maps: ``$XDG_CACHE_HOME/fisher-field-planner/maps``
    (``~/.cache/...`` when ``XDG_CACHE_HOME`` is unset or empty)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "fisher-field-planner", "maps")


def scene_map_key(world, recipe=None):
    """SHA-256 (hex) of what a scene's reconstructed map depends on: the mesh's triangles, the faces'
    "textured" tags, the solids and the reconstruction's ``recipe`` (a JSON-able dict: the survey
    and renderer settings, the pycolmap version)."""
    import hashlib

    geometry = world.geometry if hasattr(world, "geometry") else world
    h = hashlib.sha256(b"fisher-field-planner scene map 1\0")
    tri = np.ascontiguousarray(np.asarray(geometry.mesh.triangles, dtype=np.float64))
    h.update(f"{tri.shape}".encode())
    h.update(tri.tobytes())
    h.update(np.ascontiguousarray(np.asarray(geometry.textured, dtype=bool)).tobytes())
    h.update(repr([(b.center, b.half_extents, b.rotation) for b in geometry.solids]).encode())
    h.update(json.dumps(recipe or {}, sort_keys=True).encode())
    return h.hexdigest()


MAP_FILE = "map.npz"


def cached_scene_map(world, build, recipe=None, cache_dir=None):
    """The scene's :class:`scenes.feature_map.FeatureMap` from the cache (``cache_dir`` or
    :func:`map_cache_dir`, folder :func:`scene_map_key`), made by ``build(folder)`` on first use.

    ``build(folder)`` writes the reconstruction into the new, empty ``folder`` and returns its
    FeatureMap; the map is saved as ``folder/map.npz`` and the folder renamed into place at once
    (``os.rename`` of a temporary folder: a reader sees the whole entry or none; of two builders
    the first rename wins and the other uses it). A cache entry that exists but holds no readable
    ``map.npz`` is not ours: it is refused (``ValueError`` naming it), never overwritten.
    """
    import shutil
    import tempfile

    from scenes.feature_map import load_feature_map

    root = os.fspath(cache_dir) if cache_dir is not None else map_cache_dir()
    key = scene_map_key(world, recipe)
    entry = os.path.join(root, key)
    if os.path.lexists(entry):
        return _cached(entry, load_feature_map)
    os.makedirs(root, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=f".{key[:16]}.", suffix=".tmp", dir=root)
    try:
        fmap = build(tmp)
        fmap.save(os.path.join(tmp, MAP_FILE))
        with open(os.path.join(tmp, "recipe.json"), "w", encoding="utf-8") as fh:
            json.dump({"key": key, "recipe": recipe or {}}, fh, indent=2, sort_keys=True)
        try:
            os.rename(tmp, entry)
        except OSError:
            if not os.path.lexists(entry):
                raise
            log.info("map cache: %s was made meanwhile by another process; using it", entry)
            return _cached(entry, load_feature_map)
        log.info("map cache: reconstructed the scene's map into %s", entry)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return _cached(entry, load_feature_map)


def _cached(entry, load):
    p = os.path.join(entry, MAP_FILE)
    if os.path.islink(entry) or not os.path.isdir(entry) or not os.path.isfile(p):
        raise ValueError(f"map cache: {entry} exists but is not a map of ours (no {MAP_FILE}); it is left as it is: "
                         "remove it or set XDG_CACHE_HOME elsewhere")  # fmt: skip
    try:
        return load(p)
    except ValueError as exc:
        raise ValueError(f"map cache: {entry} holds an unreadable map ({exc}); it is left as it is: remove it") \
            from None


def localization_map(scenario, world, cache_dir=None, scenario_path=None):
    """The :class:`scenes.feature_map.FeatureMap` the real localizer uses for a scenario (module
    docstring): its own COLMAP model (``landmarks.source: colmap``, descriptors from its database
    or :mod:`scenes.reconstruction`'s ``descriptors.npz`` beside it), else the scene's map from the
    cache, reconstructed on first use from the scenario file ``scenario_path``."""
    spec = scenario.landmarks
    if spec.source == "colmap":
        from scenes.feature_map import feature_map_from_colmap

        return feature_map_from_colmap(spec.path, None, spec.scale, spec.transform, spec.min_track_length,
                                       spec.max_reprojection_error)  # fmt: skip
    build, recipe = _scene_reconstruction(scenario_path)
    return cached_scene_map(world, build, recipe, cache_dir)


def survey_texture_seed(model_path):
    """The texture seed the survey of a reconstruction was rendered with: ``seed`` of the
    ``reconstruction.json`` of :mod:`scenes.reconstruction` beside the model folder (in it or its
    parent), or None when there is none (the localizer must render the same texture to match)."""
    from field.safe_io import read_bounded
    from scenes.feature_map import RECONSTRUCTION_REPORT
    from scenes.tolerances import YAML_MAX_BYTES

    d = os.path.abspath(os.fspath(model_path))
    for folder in (d, os.path.dirname(d)):
        p = os.path.join(folder, RECONSTRUCTION_REPORT)
        if not os.path.isfile(p):
            continue
        try:
            seed = json.loads(read_bounded(p, "reconstruction", YAML_MAX_BYTES).decode("utf-8")).get("seed")
        except (ValueError, AttributeError, UnicodeDecodeError):
            raise ValueError(f"reconstruction: {p} is not a reconstruction report (JSON object)") from None
        if seed is None:
            return None
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise ValueError(f"reconstruction: {p}: seed must be an integer >= 0, got {seed!r}")
        return seed
    return None


def _scene_reconstruction(scenario_path):
    """``(build(folder) -> FeatureMap, recipe)`` of the scene's map: :mod:`scenes.reconstruction`'s
    survey (its default :class:`~scenes.reconstruction.SurveyOptions`) of the scenario file."""
    from dataclasses import asdict

    try:
        from scenes import reconstruction
    except ImportError:
        raise ValueError("localizer: this scenario has no COLMAP model (landmarks.source is not colmap) and this "
                         "installation cannot reconstruct the scene's map (scenes.reconstruction is missing); "
                         "pass a map (--map FILE.npz)") from None
    import pycolmap

    from scenes.feature_map import feature_map_from_reconstruction

    if scenario_path is None:
        raise ValueError("localizer: the scene's map is reconstructed from the scenario file; pass scenario_path "
                         "(or a map, --map FILE.npz)")  # fmt: skip
    options = reconstruction.SurveyOptions()
    recipe = {"builder": "scenes.reconstruction.reconstruct_scenario", "survey": asdict(options),
              "pycolmap": str(pycolmap.__version__)}  # fmt: skip

    def build(folder):
        log.warning("localizer: reconstructing the scene's map (first use; %d survey images, about a minute)",
                    options.n_images)  # fmt: skip
        reconstruction.reconstruct_scenario(os.fspath(scenario_path), folder, options)
        return feature_map_from_reconstruction(folder)

    return build, recipe
