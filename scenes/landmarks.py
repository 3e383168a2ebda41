"""Landmarks: sampled on scene surfaces, or loaded from a file; rejected inside solids.

Landmarks are ``(M, 3)`` float64 positions in the world frame, metres.
"""

from __future__ import annotations

import logging
import os
import re

import numpy as np
from scipy.spatial import cKDTree

from field.safe_io import check_regular_file, read_bounded

from .geometry import points_in_boxes
from .tolerances import (
    BOUNDS_TOL,
    INSIDE_TOL,
    LANDMARK_FILE_MAX_BYTES,
    LANDMARK_INSIDE_TOL,
    MAX_LANDMARKS,
    SAMPLE_OVERSAMPLE,
)

__all__ = ["sample_landmarks", "load_landmarks", "reject_inside", "select_min_spacing"]

log = logging.getLogger(__name__)

_HEADER = re.compile(r"^#\s*(\d+)\s*$")


def _rng(seed):
    if isinstance(seed, np.random.Generator):
        return seed
    return np.random.default_rng(seed)


def select_min_spacing(points, min_spacing, seed=0):
    """Indices of a maximal subset of ``points`` whose pairwise distances are ``>= min_spacing``.

    Luby's parallel maximal-independent-set rounds on the ``min_spacing`` neighbour graph
    (random priorities, vectorized per round).

    Parameters
    ----------
    points : (N, 3) float64, m
    min_spacing : float, m, >= 0 (0 keeps everything)
    seed : int or numpy.random.Generator

    Returns
    -------
    index : (K,) int64, sorted
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    n = len(pts)
    if min_spacing <= 0 or n < 2:
        return np.arange(n)
    pairs = cKDTree(pts).query_pairs(float(min_spacing) * (1 - 1e-12), output_type="ndarray")
    prio = _rng(seed).permutation(n)
    alive = np.ones(n, dtype=bool)
    selected = np.zeros(n, dtype=bool)
    while alive.any():
        i, j = pairs[:, 0], pairs[:, 1]
        nb_max = np.full(n, -1)
        np.maximum.at(nb_max, i, prio[j])
        np.maximum.at(nb_max, j, prio[i])
        win = alive & (prio > nb_max)
        selected |= win
        alive &= ~win
        alive[j[win[i]]] = False
        alive[i[win[j]]] = False
        pairs = pairs[alive[i] & alive[j]]
    return np.flatnonzero(selected)


def reject_inside(points, solids, what="landmarks", tolerance=LANDMARK_INSIDE_TOL):
    """Drop points that lie deep inside a solid box, with a warning count.

    A point is dropped when it lies more than ``tolerance`` inside every face of some solid; a
    point within ``tolerance`` of a solid's surface is kept (a reconstructed point a little
    behind the wall it was seen on).

    Parameters
    ----------
    points : (M, 3) float64, m
    solids : sequence of :class:`~scenes.geometry.Box`
    tolerance : float, m, >= 0 (default ``LANDMARK_INSIDE_TOL``; ``INSIDE_TOL`` for the strict test)

    Returns
    -------
    kept : (K, 3) float64
    keep : (M,) bool
    """
    if isinstance(tolerance, bool) or not isinstance(tolerance, (int, float)) or not (
            np.isfinite(tolerance) and tolerance >= 0):  # fmt: skip
        raise ValueError(f"tolerance: must be a finite number >= 0 (m), got {tolerance!r}")
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    keep = ~points_in_boxes(pts, solids, max(float(tolerance), INSIDE_TOL))
    n_bad = int((~keep).sum())
    if n_bad:
        log.warning("%s: rejected %d of %d more than %.3g m inside solid obstacles", what, n_bad, len(pts),
                    float(tolerance))  # fmt: skip
    return pts[keep], keep


def _in_region(points, region):
    if region is None:
        return np.ones(len(points), dtype=bool)
    lo, hi = np.asarray(region, dtype=np.float64)
    return np.all((points >= lo - BOUNDS_TOL) & (points <= hi + BOUNDS_TOL), axis=1)


def sample_landmarks(geometry, count, seed=0, min_spacing=0.0, textured_only=False, density=None, region=None):
    """Sample landmarks on the surfaces of a scene, area-weighted.

    Candidates are drawn on the faces with probability ``area * density[label]`` (times the
    face's "textured" tag if ``textured_only``), then dropped if they lie inside a solid or
    outside ``region``, then thinned to ``min_spacing``; ``count`` of the survivors are kept.

    Parameters
    ----------
    geometry : :class:`~scenes.geometry.SceneGeometry`
    count : int, > 0
    seed : int or numpy.random.Generator
    min_spacing : float, m, >= 0
    textured_only : bool
    density : dict str -> float >= 0, or None
        Relative density per surface label; labels not listed get 1.0.
    region : (2, 3) array-like or None, m
        Keep only landmarks inside this box (default: the scene's bounds, which excludes the
        outside faces of the built-in scenes' walls).

    Returns
    -------
    points : (M, 3) float64, m, ``M <= count`` (a warning is logged when ``M < count``)
    faces : (M,) int64, the face each landmark lies on
    """
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or not 0 < count <= MAX_LANDMARKS:
        raise ValueError(f"count: must be an int in (0, {MAX_LANDMARKS}], got {count!r}")
    if not np.isfinite(min_spacing) or min_spacing < 0:
        raise ValueError(f"min_spacing: must be a finite number >= 0 (m), got {min_spacing!r}")
    rng = _rng(seed)
    region = geometry.bounds if region is None else region
    mesh = geometry.mesh
    area = np.asarray(mesh.area_faces, dtype=np.float64)
    weight = area.copy()
    density = dict(density or {})
    for label, w in density.items():
        if label not in geometry.labels:
            raise ValueError(f"density.{label}: unknown surface label; the scene has {list(geometry.labels)}")
        if not (np.isfinite(w) and w >= 0):
            raise ValueError(f"density.{label}: must be a finite number >= 0, got {w!r}")
        weight[geometry.face_labels == label] *= float(w)
    if textured_only:
        weight = weight * geometry.textured
    if not np.any(weight > 0):
        raise ValueError("no surface to sample landmarks on (all weights are zero)")
    p = weight / weight.sum()
    tri = np.asarray(mesh.triangles, dtype=np.float64)
    n_max = 50 * count
    if min_spacing > 0:  # more candidates than ~12 per spacing disc only add neighbour pairs
        n_max = int(min(n_max, max(count, np.ceil(12.0 * area[weight > 0].sum() / min_spacing**2))))
    n_cand = min(count * SAMPLE_OVERSAMPLE, n_max)
    points = np.zeros((0, 3))
    faces = np.zeros(0, dtype=np.int64)
    for _ in range(4):  # grow the candidate set when rejection or spacing thins it too much
        f = rng.choice(len(p), size=n_cand, p=p)
        r1 = np.sqrt(rng.random(n_cand))
        r2 = rng.random(n_cand)
        a, b, c = tri[f, 0], tri[f, 1], tri[f, 2]
        pts = (1 - r1)[:, None] * a + (r1 * (1 - r2))[:, None] * b + (r1 * r2)[:, None] * c
        ok = _in_region(pts, region) & ~points_in_boxes(pts, geometry.solids, INSIDE_TOL)
        points = np.concatenate([points, pts[ok]])
        faces = np.concatenate([faces, f[ok]])
        keep = select_min_spacing(points, min_spacing, rng)
        points, faces = points[keep], faces[keep]
        if len(points) >= count or n_cand >= n_max:
            break
        n_cand = min(n_cand * 4, n_max)
    if len(points) > count:
        pick = np.sort(rng.choice(len(points), size=count, replace=False))
        points, faces = points[pick], faces[pick]
    if len(points) < count:
        log.warning("sample_landmarks: only %d of %d landmarks fit (min_spacing %.3g m)", len(points), count, min_spacing)
    return points, faces


def load_landmarks(path):
    """Landmarks from a text file of ``x y z`` rows, a NumPy ``.npy`` file, or a point cloud
    (``.ply``, ``.las`` / ``.laz``: :func:`scenes.cloud_io.load_point_cloud`, points only).

    A text file may start with a ``# N`` header line (N = number of rows, checked); other lines
    starting with ``#`` are comments. Values are metres in the world frame.

    Returns
    -------
    points : (M, 3) float64

    Raises
    ------
    FileNotFoundError, ValueError (malformed file, wrong shape, non-finite values, bad header)
    """
    path = os.fspath(path)
    if not os.path.lexists(path):
        raise FileNotFoundError(f"landmark file not found: {path}")
    # a FIFO, a device or a socket (also behind a symlink) is refused by stat, before it is opened;
    # messages name the file and the line, never the file's content
    check_regular_file(path, "landmark file", LANDMARK_FILE_MAX_BYTES)
    expected = None
    from .cloud_io import POINT_CLOUD_EXTENSIONS, load_point_cloud

    if os.path.splitext(path)[1].lower() in POINT_CLOUD_EXTENSIONS:
        return load_point_cloud(path)[0]
    if path.lower().endswith(".npy"):
        try:
            pts = np.load(path, allow_pickle=False, mmap_mode="r")
        except Exception as exc:  # numpy raises several types for corrupt files
            raise ValueError(f"cannot read landmark file {path}: not a valid .npy file ({type(exc).__name__})") from None
        if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] == 0:
            raise ValueError(f"landmark file {path}: expected an (M, 3) array with M > 0, got shape {pts.shape}")
        if pts.shape[0] > MAX_LANDMARKS:
            raise ValueError(f"landmark file {path}: {pts.shape[0]} landmarks, more than {MAX_LANDMARKS}")
        if not (np.issubdtype(pts.dtype, np.floating) or np.issubdtype(pts.dtype, np.integer)):
            raise ValueError(f"landmark file {path}: expected numbers, got dtype {pts.dtype}")
        try:
            pts = np.array(pts, dtype=np.float64)
        except (OSError, ValueError) as exc:  # truncated data behind a valid header
            raise ValueError(f"cannot read landmark file {path}: truncated or corrupt ({type(exc).__name__})") from None
    else:
        try:
            text = read_bounded(path, "landmark file", LANDMARK_FILE_MAX_BYTES).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ValueError(f"cannot read landmark file {path}: not UTF-8 text (byte {exc.start})") from None
        lines = text.splitlines()
        rows = []
        for k, line in enumerate(lines):
            s = line.strip()
            if not s:
                continue
            if s.startswith("#"):
                m = _HEADER.match(s)
                if m and expected is None and not rows:
                    expected = int(m.group(1))
                continue
            parts = s.split()
            if len(parts) != 3:
                raise ValueError(f"landmark file {path}, line {k + 1}: expected 3 numbers 'x y z', "
                                 f"got {len(parts)} fields")  # fmt: skip
            try:
                rows.append([float(v) for v in parts])
            except ValueError:
                raise ValueError(f"landmark file {path}, line {k + 1}: expected 3 numbers 'x y z', "
                                 "got something else") from None  # fmt: skip
            if len(rows) > MAX_LANDMARKS:
                raise ValueError(f"landmark file {path}: more than {MAX_LANDMARKS} landmarks")
        pts = np.array(rows, dtype=np.float64).reshape(-1, 3)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] == 0:
        raise ValueError(f"landmark file {path}: expected an (M, 3) array with M > 0, got shape {pts.shape}")
    if not np.issubdtype(pts.dtype, np.number):
        raise ValueError(f"landmark file {path}: expected numbers, got dtype {pts.dtype}")
    pts = pts.astype(np.float64)
    if not np.all(np.isfinite(pts)):
        raise ValueError(f"landmark file {path}: non-finite values")
    if expected is not None and expected != len(pts):
        raise ValueError(f"landmark file {path}: header says {expected} landmarks, found {len(pts)}")
    if len(pts) > MAX_LANDMARKS:
        raise ValueError(f"landmark file {path}: more than {MAX_LANDMARKS} landmarks")
    return pts
