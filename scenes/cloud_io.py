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


#: Names (lower case, ``_`` dropped) of LAS extra dimensions read as the normal's x, y, z.
LAS_NORMAL_NAMES = (("nx", "normalx"), ("ny", "normaly"), ("nz", "normalz"))


def _import_laspy(path):
    try:
        import laspy
    except ImportError:
        raise ValueError(f"landmark file {path}: reading .las/.laz needs the optional package laspy "
                         "(pip install laspy; .laz also needs lazrs)") from None  # fmt: skip
    return laspy


def _las_check_header(path, header, size):
    """Refuse a header whose points cannot be in the file (a truncated file, a forged count) before
    the points are read: laspy reads what is there and drops a partial last record silently."""
    n = int(header.point_count)
    if n > MAX_LANDMARKS:
        raise ValueError(f"landmark file {path}: the LAS header declares {n} points, more than {MAX_LANDMARKS}")
    if header.are_points_compressed:
        return n
    end = int(getattr(header, "start_of_first_evlr", 0) or 0) or size
    room = end - int(header.offset_to_point_data)
    need = n * int(header.point_format.size)
    if room < need:
        raise ValueError(f"cannot read landmark file {path}: truncated LAS file ({n} points of "
                         f"{header.point_format.size} bytes need {need} bytes of point data, "
                         f"the file has {max(room, 0)})")  # fmt: skip
    return n


def _las_normals(las):
    """``(M, 3)`` normals from the extra dimensions named in :data:`LAS_NORMAL_NAMES`, or None."""
    names = {n.lower().replace("_", ""): n for n in las.point_format.extra_dimension_names}
    cols = []
    for options in LAS_NORMAL_NAMES:
        found = next((names[o] for o in options if o in names), None)
        if found is None:
            return None
        cols.append(np.asarray(las[found], dtype=np.float64).reshape(-1))
    return np.column_stack(cols)


def _las(path):
    """Scaled ``x, y, z`` (float64, m) and the normals of a LAS/LAZ file (``laspy``)."""
    from field.safe_io import open_regular

    laspy = _import_laspy(path)
    fh, size = open_regular(path, "landmark file", LANDMARK_FILE_MAX_BYTES)
    with fh:
        try:
            with laspy.open(fh, closefd=False) as reader:
                n = _las_check_header(path, reader.header, size)
                if reader.header.are_points_compressed and not laspy.LazBackend.detect_available():
                    raise ValueError(f"landmark file {path}: a compressed LAZ file needs a LAZ backend for laspy "
                                     "(pip install lazrs)")  # fmt: skip
                las = reader.read()
            if len(las.points) != n:
                raise ValueError(f"cannot read landmark file {path}: truncated LAS file "
                                 f"({len(las.points)} of the {n} points in the header)")  # fmt: skip
            pts = np.column_stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)])
            normals = _las_normals(las)
        except Exception as exc:  # laspy raises many types for malformed files
            if isinstance(exc, ValueError) and str(exc).startswith(("cannot read landmark file", "landmark file")):
                raise  # ours, above
            raise ValueError(f"cannot read landmark file {path}: not a valid LAS/LAZ file "
                             f"({type(exc).__name__})") from None
    return pts, normals


def load_point_cloud(path):
    """Points (and normals) of a ``.ply`` or ``.las`` / ``.laz`` file.

    PLY: the vertices (a mesh's faces are ignored); normals from the vertex properties
    ``nx, ny, nz`` when present (normalized), else None. LAS/LAZ: the scaled ``x, y, z``
    (needs ``laspy``; ``.laz`` also a LAZ backend, ``lazrs``), normals from the extra dimensions
    ``nx, ny, nz`` (or ``normal_x, normal_y, normal_z``) when present; a header whose point count
    the file cannot hold (truncated) is refused.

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
