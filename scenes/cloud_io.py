"""Point-cloud landmark files: PLY (vertices, normals if present) and LAS/LAZ (``laspy``, optional).

:func:`load_point_cloud` returns ``(points (M, 3) float64, normals (M, 3) float64 or None)``;
:func:`scenes.landmark_sources.load_landmark_points` dispatches on the extension to it or to
:func:`scenes.landmarks.load_landmarks` (text, ``.npy``). Errors are ``ValueError`` /
``FileNotFoundError`` naming the file, never quoting its contents; the size limits of
:mod:`scenes.tolerances` apply.
"""

from __future__ import annotations

import os

import numpy as np

from .tolerances import LANDMARK_FILE_MAX_BYTES, MAX_LANDMARKS

__all__ = ["POINT_CLOUD_EXTENSIONS", "load_point_cloud"]

#: Extensions read as point clouds (lower case).
POINT_CLOUD_EXTENSIONS = (".ply", ".las", ".laz")


def _ext(path):
    return os.path.splitext(os.fspath(path))[1].lower()


def _check_file(path):
    if not os.path.isfile(path):
        raise FileNotFoundError(f"landmark file not found: {path}")
    size = os.path.getsize(path)
    if size > LANDMARK_FILE_MAX_BYTES:
        raise ValueError(f"landmark file {path}: {size} bytes, more than the limit of {LANDMARK_FILE_MAX_BYTES}")


def _finish(path, pts, normals):
    pts = np.asarray(pts, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] == 0:
        raise ValueError(f"landmark file {path}: expected M > 0 points, got shape {pts.shape}")
    if pts.shape[0] > MAX_LANDMARKS:
        raise ValueError(f"landmark file {path}: {pts.shape[0]} landmarks, more than {MAX_LANDMARKS}")
    if not np.all(np.isfinite(pts)):
        raise ValueError(f"landmark file {path}: non-finite values")
    if normals is not None:
        n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
        norm = np.linalg.norm(n, axis=1)
        if len(n) != len(pts) or not np.all(np.isfinite(n)) or np.any(norm < 1e-9):
            raise ValueError(f"landmark file {path}: normals (nx, ny, nz) must be finite and non-zero for every point")
        normals = n / norm[:, None]
    return pts, normals


def _ply(path):
    import trimesh

    try:
        obj = trimesh.load(path, file_type="ply", process=False)
    except Exception as exc:  # trimesh raises many types for malformed files
        raise ValueError(f"cannot read landmark file {path}: not a valid PLY file ({type(exc).__name__})") from None
    if not isinstance(obj, (trimesh.PointCloud, trimesh.Trimesh)):
        raise ValueError(f"landmark file {path}: no vertices")
    pts = np.asarray(obj.vertices)
    normals = None
    raw = obj.metadata.get("_ply_raw", {}) if isinstance(obj.metadata, dict) else {}
    vertex = raw.get("vertex", {}) if isinstance(raw, dict) else {}
    data = vertex.get("data") if isinstance(vertex, dict) else None
    # binary PLY: a structured array; ASCII PLY: a dict of columns
    names = tuple(data) if isinstance(data, dict) else (getattr(getattr(data, "dtype", None), "names", None) or ())
    if all(k in names for k in ("nx", "ny", "nz")):
        normals = np.column_stack([np.asarray(data[k], dtype=np.float64).reshape(-1) for k in ("nx", "ny", "nz")])
    return pts, normals


def _las(path):
    try:
        import laspy
    except ImportError:
        raise ValueError(f"landmark file {path}: reading .las/.laz needs the optional package laspy "
                         "(pip install laspy; .laz also needs lazrs)") from None  # fmt: skip
    try:
        las = laspy.read(path)
        pts = np.column_stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)])
    except Exception as exc:
        raise ValueError(f"cannot read landmark file {path}: not a valid LAS/LAZ file ({type(exc).__name__})") from None
    return pts, None


def load_point_cloud(path):
    """Points (and normals) of a ``.ply`` or ``.las`` / ``.laz`` file.

    PLY: the vertices (a mesh's faces are ignored); normals from the vertex properties
    ``nx, ny, nz`` when present (normalized), else None. LAS/LAZ: the scaled ``x, y, z``
    (needs ``laspy``; no normals).

    Returns
    -------
    points : (M, 3) float64
    normals : (M, 3) float64 or None

    Raises
    ------
    FileNotFoundError, ValueError
    """
    path = os.fspath(path)
    _check_file(path)
    ext = _ext(path)
    if ext == ".ply":
        pts, normals = _ply(path)
    elif ext in (".las", ".laz"):
        pts, normals = _las(path)
    else:
        raise ValueError(f"landmark file {path}: not a point cloud extension ({', '.join(POINT_CLOUD_EXTENSIONS)})")
    return _finish(path, pts, normals)
