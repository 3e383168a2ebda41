"""A simulated survey written as a COLMAP model: the end-to-end example's map, made by our code.

:func:`simulate_survey` flies a pinhole camera along a closed loop through a scenario's scene
(default: ``scenes/examples/room.yaml``), observes the scenario's true landmarks (its surface
samples) with occlusion by the scene, image bounds and a range limit, adds Gaussian pixel
noise, keeps the landmarks seen by at least two images as tracks and triangulates them from the
noisy pixels (linear multi-view DLT with the true poses). :func:`write_survey` writes the result
with ``pycolmap`` in a gauge of its own (``x_model = s R x_world + t``: rotated, scaled,
translated, as a real reconstruction would be) plus the scene mesh as a PLY file, and returns
the ``landmarks.scale`` / ``landmarks.transform`` that map the model back to the world.

    python -m scenes.survey --out scenes/examples/colmap_room

writes ``colmap_room/sparse/{cameras,images,points3D,rigs,frames}.bin`` and
``colmap_room/room.ply`` (seeded: the same files every time). COLMAP point ids are the true
landmarks' indices plus one (:func:`truth` gives them back for the comparison benchmark).
"""

from __future__ import annotations

import argparse
import math
import os
from dataclasses import dataclass

import numpy as np

__all__ = ["Survey", "simulate_survey", "write_survey", "survey_gauge", "truth", "survey_poses", "path_poses",
           "DEFAULT_SCENARIO"]

DEFAULT_SCENARIO = os.path.join(os.path.dirname(__file__), "examples", "room.yaml")

#: The model's own gauge: ``x_model = GAUGE_SCALE * GAUGE_ROTATION @ x_world + GAUGE_TRANSLATION``.
GAUGE_SCALE = 0.5
GAUGE_AXIS_ANGLE = ((1.0, 2.0, 3.0), 40.0)  # axis, degrees
GAUGE_TRANSLATION = (12.0, -7.0, 3.5)


@dataclass
class Survey:
    """A simulated survey, world frame.

    Attributes
    ----------
    cam_from_world : (N, 3, 4) float64, ``x_cam = R x_world + t`` (x right, y down, z forward)
    centers : (N, 3) float64, camera centres
    intrinsics : dict fx, fy, cx, cy, width, height
    observations : list of (image index, landmark index, (u, v) noisy pixel)
    landmark_ids : (K,) int64, indices of the true landmarks with a track (>= 2 images)
    points : (K, 3) float64, their triangulated positions
    true_points, true_normals : (M, 3) float64, every true landmark
    """

    cam_from_world: np.ndarray
    centers: np.ndarray
    intrinsics: dict
    observations: list
    landmark_ids: np.ndarray
    points: np.ndarray
    true_points: np.ndarray
    true_normals: np.ndarray
    pixel_noise: float


def _rotation(axis, deg):
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    t = math.radians(deg)
    return np.eye(3) + math.sin(t) * K + (1 - math.cos(t)) * K @ K


def survey_gauge():
    """``(s, R, t)`` of the model's gauge ``x_model = s R x_world + t``."""
    return GAUGE_SCALE, _rotation(*GAUGE_AXIS_ANGLE), np.asarray(GAUGE_TRANSLATION, dtype=np.float64)


def gauge_to_world():
    """``(scale, transform)`` for the YAML: ``x_world = A (scale x_model) + b``."""
    s, R, t = survey_gauge()
    T = np.eye(4)
    T[:3, :3] = R.T
    T[:3, 3] = -R.T @ t / s
    return 1.0 / s, T


def _world(scenario_path):
    from .scenario import load_scenario
    from .world import build_world

    sc = load_scenario(scenario_path)
    return sc, build_world(sc)


def truth(scenario_path=DEFAULT_SCENARIO):
    """``(points, normals)`` of the scenario's true landmarks (the survey observes these)."""
    _, w = _world(scenario_path)
    return w.landmarks.copy(), w.landmark_normals.copy()


def _loop_poses(n, bounds, height, seed, facing="outward"):
    """Camera poses on an ellipse inside ``bounds``, looking outwards (or inwards, across the
    interior) with a swinging yaw."""
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(bounds, dtype=np.float64)
    c = (lo + hi) / 2
    ax = (hi - lo)[:2] / 2 - 1.2
    s = np.linspace(0, 2 * math.pi, n, endpoint=False)
    pos = np.column_stack([c[0] + ax[0] * np.cos(s), c[1] + ax[1] * np.sin(s),
                           height + 0.25 * np.sin(3 * s)])  # fmt: skip
    yaw = np.arctan2(np.sin(s) * ax[0], np.cos(s) * ax[1]) + np.radians(50.0) * np.sin(5 * s)
    if facing == "inward":
        yaw = np.arctan2(c[1] - pos[:, 1], c[0] - pos[:, 0]) + np.radians(40.0) * np.sin(3 * s)
    yaw = yaw + rng.normal(0.0, np.radians(3.0), n)
    pitch = np.radians(-5.0) + np.radians(10.0) * np.sin(2 * s)
    fwd = np.column_stack([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), np.sin(pitch)])
    up = np.array([0.0, 0.0, 1.0])
    poses = []
    for p, d in zip(pos, fwd):
        x = np.cross(d, up)
        x /= np.linalg.norm(x)
        y = np.cross(d, x)
        R_wc = np.column_stack([x, y, d])
        R = R_wc.T
        poses.append(np.column_stack([R, -R @ p]))
    return pos, np.array(poses)


def survey_poses(bounds, n_images, camera_height=1.3, seed=0, facing="outward"):
    """The survey loop's camera poses for rendering: ``(R_world_cam (N, 3, 3), t_world_cam (N, 3))``.

    An ellipse 1.2 m inside the ``bounds`` ((2, 3) m; x and y), at ``camera_height`` m (+-0.25 m),
    pitch -15..5 degrees. ``facing="outward"``: the camera looks outwards with a swinging yaw
    (+-50 degrees), the poses :func:`simulate_survey` flies; ``"inward"``: it looks towards the
    loop's centre, across the interior, swinging +-40 degrees (far walls stay in view from pose
    to pose: more overlap for a reconstruction). Camera x right, y down, z forward.
    """
    if facing not in ("outward", "inward"):
        raise ValueError(f"facing: expected 'outward' or 'inward', got {facing!r}")
    if isinstance(n_images, bool) or not isinstance(n_images, (int, np.integer)) or n_images < 1:
        raise ValueError(f"n_images: expected an int >= 1, got {n_images!r}")
    lo, hi = np.asarray(bounds, dtype=np.float64).reshape(2, 3)
    if np.any((hi - lo)[:2] <= 2.4):
        raise ValueError(f"bounds: the loop keeps 1.2 m from the sides; need more than 2.4 m in x and y, got "
                         f"{(hi - lo)[:2].tolist()}")  # fmt: skip
    centers, cams = _loop_poses(int(n_images), (lo, hi), float(camera_height), seed, facing)
    return cams[:, :, :3].transpose(0, 2, 1).copy(), centers


def _look_rotations(yaw, pitch):
    """``R_world_cam (N, 3, 3)`` of cameras with heading ``yaw`` and ``pitch`` (rad; world +z up)."""
    fwd = np.column_stack([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), np.sin(pitch)])
    x = np.cross(fwd, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return np.stack([x, np.cross(fwd, x), fwd], axis=2)


def path_poses(waypoints, spacing=0.75, camera_height=1.3, look_deg=-60.0, swing_deg=20.0, seed=0):
    """Survey poses along the closed polyline through ``waypoints`` ((K, 2) m, world x y, K >= 2).

    One pose every ``spacing`` m along the path (the last segment closes the loop); the camera
    looks ``look_deg`` degrees from the direction of travel (negative: to the right; -60 looks
    right and ahead, at the inside of a clockwise loop), swinging ``+-swing_deg``, pitch -5..5
    degrees, height ``camera_height`` +-0.15 m. Returns ``(R_world_cam (N, 3, 3), t_world_cam (N, 3))``.
    """
    w = np.asarray(waypoints, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] != 2 or len(w) < 2 or not np.all(np.isfinite(w)):
        raise ValueError(f"waypoints: expected K >= 2 finite (x, y) pairs, got shape {w.shape}")
    if not (np.isfinite(spacing) and spacing > 0):
        raise ValueError(f"spacing: must be > 0 (m), got {spacing!r}")
    loop = np.vstack([w, w[:1]])
    seg = np.diff(loop, axis=0)
    length = np.linalg.norm(seg, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(length)])
    n = int(max(3, round(cum[-1] / spacing)))
    if n > 100_000:
        raise ValueError(f"spacing: {n} poses along {cum[-1]:.4g} m, more than 100000")
    s = np.linspace(0.0, cum[-1], n, endpoint=False)
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    frac = (s - cum[k]) / np.where(length[k] > 0, length[k], 1.0)
    xy = loop[k] + frac[:, None] * seg[k]
    heading = np.arctan2(seg[k, 1], seg[k, 0])
    rng = np.random.default_rng(seed)
    phase = 2 * math.pi * s / max(cum[-1], 1e-9)
    yaw = heading + np.radians(look_deg) + np.radians(swing_deg) * np.sin(7 * phase) + rng.normal(0, np.radians(2), n)
    pitch = np.radians(5.0) * np.sin(3 * phase)
    t = np.column_stack([xy, camera_height + 0.15 * np.sin(5 * phase)])
    return _look_rotations(yaw, pitch), t


def _triangulate(P_list, uv_list):
    """Linear multi-view triangulation (normalized DLT) of one point."""
    A = []
    for P, (u, v) in zip(P_list, uv_list):
        A.append(u * P[2] - P[0])
        A.append(v * P[2] - P[1])
    _, _, vt = np.linalg.svd(np.asarray(A))
    X = vt[-1]
    return X[:3] / X[3]


def simulate_survey(scenario_path=DEFAULT_SCENARIO, n_images=90, seed=0, width=640, height=480, focal=320.0,
                    pixel_noise=0.5, max_range=6.0, camera_height=1.3):  # fmt: skip
    """Simulate the survey (see the module docstring). Seeded: the same survey every time."""
    sc, w = _world(scenario_path)
    rng = np.random.default_rng(seed)
    L = w.landmarks
    centers, cams = _loop_poses(n_images, w.bounds, camera_height, seed)
    K = dict(fx=float(focal), fy=float(focal), cx=width / 2.0, cy=height / 2.0, width=int(width), height=int(height))
    vis = w.occlusion.visible(centers, L)
    obs = []
    for i, P in enumerate(cams):
        xc = L @ P[:, :3].T + P[:, 3]
        z = xc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = K["fx"] * xc[:, 0] / z + K["cx"]
            v = K["fy"] * xc[:, 1] / z + K["cy"]
        d = np.linalg.norm(L - centers[i], axis=1)
        ok = vis[i] & (z > 0.1) & (u >= 0) & (u < width) & (v >= 0) & (v < height) & (d <= max_range)
        for j in np.flatnonzero(ok):
            obs.append((i, int(j), (u[j] + rng.normal(0, pixel_noise), v[j] + rng.normal(0, pixel_noise))))
    by_point = {}
    for i, j, uv in obs:
        by_point.setdefault(j, []).append((i, uv))
    ids = np.array(sorted(j for j, t in by_point.items() if len(t) >= 2), dtype=np.int64)
    pts = np.zeros((len(ids), 3))
    for k, j in enumerate(ids):
        track = by_point[int(j)]
        P_list = [cams[i] for i, _ in track]
        uv_n = [((u - K["cx"]) / K["fx"], (v - K["cy"]) / K["fy"]) for _, (u, v) in track]
        pts[k] = _triangulate(P_list, uv_n)
    keep_obs = set(int(j) for j in ids)
    obs = [o for o in obs if o[1] in keep_obs]
    return Survey(cam_from_world=cams, centers=centers, intrinsics=K, observations=obs, landmark_ids=ids,
                  points=pts, true_points=L.copy(), true_normals=w.landmark_normals.copy(),
                  pixel_noise=float(pixel_noise))  # fmt: skip


def write_survey(survey, out_dir, mesh=None, text=False):
    """Write ``survey`` as a COLMAP model (``out_dir/sparse``, binary or text) in the gauge of
    :func:`survey_gauge`, and ``mesh`` (a trimesh, world frame) as ``out_dir/room.ply``.

    Returns
    -------
    (scale, transform) : the ``landmarks.scale`` / ``landmarks.transform`` back to the world
    """
    from .colmap import _require_pycolmap

    pycolmap = _require_pycolmap()
    s, Rg, tg = survey_gauge()
    sparse = os.path.join(out_dir, "sparse")
    os.makedirs(sparse, exist_ok=True)
    K = survey.intrinsics
    rec = pycolmap.Reconstruction()
    cam = pycolmap.Camera.create_from_model_name(1, "PINHOLE", K["fx"], K["width"], K["height"])
    cam.params = [K["fx"], K["fy"], K["cx"], K["cy"]]
    rec.add_camera_with_trivial_rig(cam)
    per_image = {}
    for i, j, uv in survey.observations:
        per_image.setdefault(i, []).append((j, uv))
    index = {}  # (image, landmark) -> point2D idx
    for i, P in enumerate(survey.cam_from_world):
        items = per_image.get(i, [])
        kp = np.array([uv for _, uv in items], dtype=np.float64).reshape(-1, 2)
        for k, (j, _) in enumerate(items):
            index[(i, j)] = k
        image = pycolmap.Image(name=f"frame{i:04d}.png", keypoints=kp, camera_id=1, image_id=i + 1)
        R, t = P[:, :3], P[:, 3]
        R_m = R @ Rg.T
        t_m = s * t - R_m @ tg
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(np.column_stack([R_m, t_m])))
    tracks = {}
    for i, j, _ in survey.observations:
        tracks.setdefault(j, []).append(i)
    for j, X in zip(survey.landmark_ids, survey.points):
        track = pycolmap.Track()
        for i in tracks[int(j)]:
            track.add_element(i + 1, index[(i, int(j))])
        pt = pycolmap.Point3D()
        pt.xyz = s * Rg @ X + tg
        pt.track = track
        rec.add_point3D_with_id(int(j) + 1, pt)
    rec.update_point_3d_errors()
    for name in os.listdir(sparse):
        if name.endswith((".bin", ".txt")):
            os.remove(os.path.join(sparse, name))
    (rec.write_text if text else rec.write_binary)(sparse)
    if mesh is not None:
        mesh.export(os.path.join(out_dir, "room.ply"))
    return gauge_to_world()


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m scenes.survey", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default=DEFAULT_SCENARIO, help="scenario whose scene and landmarks are surveyed")
    parser.add_argument("--out", required=True, help="output folder (sparse/ model and room.ply)")
    parser.add_argument("--images", type=int, default=90)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--pixel-noise", type=float, default=0.5)
    parser.add_argument("--text", action="store_true", help="write a text model instead of binary")
    args = parser.parse_args(argv)
    sv = simulate_survey(args.scenario, n_images=args.images, seed=args.seed, pixel_noise=args.pixel_noise)
    _, w = _world(args.scenario)
    scale, T = write_survey(sv, args.out, mesh=w.mesh, text=args.text)
    err = np.linalg.norm(sv.points - sv.true_points[sv.landmark_ids], axis=1)
    print(f"{len(sv.centers)} images, {len(sv.observations)} observations, {len(sv.landmark_ids)} of "
          f"{len(sv.true_points)} landmarks triangulated (median error {np.median(err) * 1000:.1f} mm) -> {args.out}")
    print(f"landmarks.scale: {scale!r}")
    print("landmarks.transform: " + str(np.round(T, 12).tolist()))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
