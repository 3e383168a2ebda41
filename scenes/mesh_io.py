"""Scenes from mesh files (any format trimesh reads: OBJ, STL, PLY, GLB/GLTF, OFF, ...)."""

from __future__ import annotations

import io
import logging
import os

import numpy as np
import trimesh

from field.safe_io import check_regular_file, read_bounded

from .geometry import assemble
from .tolerances import MESH_FILE_MAX_BYTES

__all__ = ["load_mesh", "mesh_scene", "check_transform"]

log = logging.getLogger(__name__)


def check_transform(transform, name="transform"):
    """(4, 4) float64 affine transform from a 4x4 nested list; raises ``ValueError`` naming it.

    The last row must be ``[0, 0, 0, 1]`` and the 3x3 block invertible.
    """
    try:
        T = np.asarray(transform, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a 4x4 list of numbers, got {transform!r}") from None
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"{name}: expected a 4x4 list of finite numbers, got shape {T.shape}")
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0]):
        raise ValueError(f"{name}: last row must be [0, 0, 0, 1], got {T[3].tolist()}")
    if abs(np.linalg.det(T[:3, :3])) < 1e-12:
        raise ValueError(f"{name}: the 3x3 block is singular")
    return T


def check_stl_bytes(path, data):
    """``ValueError`` unless ``data`` (the bytes of ``path``) is an STL file: binary (an 80-byte
    header, a uint32 triangle count ``n`` and exactly ``84 + 50 n`` bytes) or ASCII (``solid``
    first, ``facet`` and ``endsolid`` in the text). trimesh reads any byte soup as a binary STL
    of whatever it finds; this is checked first so a corrupt file is named as such."""
    if len(data) >= 84:
        n = int.from_bytes(data[80:84], "little")
        if len(data) == 84 + 50 * n:
            return
    head = data[:1024].lstrip().lower()
    if head.startswith(b"solid") and b"facet" in data[:65536].lower() and b"endsolid" in data[-1024:].lower():
        return
    size = len(data)
    need = f"; its binary header's count {int.from_bytes(data[80:84], 'little')} needs {84 + 50 * int.from_bytes(data[80:84], 'little')} bytes" if size >= 84 else ""
    raise ValueError(f"cannot read mesh file {path}: not a valid STL file ({size} bytes{need}; not ASCII STL either)")


def load_mesh(path, scale=1.0, transform=None):
    """Load a mesh file as one triangle mesh, scaled then transformed.

    Parameters
    ----------
    path : str or os.PathLike
        Any file trimesh reads; multi-mesh files (GLB/GLTF scenes) are flattened into one mesh.
    scale : float, > 0
        Uniform scale applied first (e.g. 0.01 for a file in centimetres).
    transform : (4, 4) array-like or None
        Affine transform (row-major) applied after the scale, mapping file to world frame.

    Returns
    -------
    mesh : trimesh.Trimesh

    Raises
    ------
    FileNotFoundError
        ``path`` does not exist.
    ValueError
        Unreadable or empty file, bad ``scale`` or ``transform``.
    """
    path = os.fspath(path)
    if not os.path.lexists(path):
        raise FileNotFoundError(f"mesh file not found: {path}")
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not np.isfinite(scale) or scale <= 0:
        raise ValueError(f"scale: must be a finite number > 0, got {scale!r}")
    ext = os.path.splitext(path)[1].lower().lstrip(".")
    if ext not in trimesh.available_formats():
        raise ValueError(f"mesh file {path}: unsupported format {ext!r}; trimesh reads "
                         f"{', '.join(sorted(trimesh.available_formats()))}")  # fmt: skip
    # a FIFO, a device or a socket (also behind a symlink) is refused by stat, before trimesh opens it
    check_regular_file(path, "mesh file", MESH_FILE_MAX_BYTES)
    data = None
    if ext == "ply":  # header counts checked against the body first; trimesh parses the checked bytes
        from .cloud_io import check_ply_bytes

        data = read_bounded(path, "mesh file", MESH_FILE_MAX_BYTES)
        check_ply_bytes(path, data, "mesh file", max_vertices=None)
    if ext == "stl":  # the binary header's triangle count against the size, else ASCII STL
        data = read_bounded(path, "mesh file", MESH_FILE_MAX_BYTES)
        check_stl_bytes(path, data)
    try:
        if data is not None:
            mesh = trimesh.load(io.BytesIO(data), file_type=ext, force="mesh", process=False)
        else:
            mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for malformed files
        # the exception text may quote the file (or name an optional module trimesh tried as a
        # fallback reader): report the file, its format and the exception type only
        why = "" if isinstance(exc, ImportError) else f" ({type(exc).__name__})"
        raise ValueError(f"cannot read mesh file {path}: not a valid {ext.upper()} file{why}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"mesh file {path}: no triangles")
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"mesh file {path}: not a triangle mesh (vertices {vertices.shape}, faces {faces.shape})")
    if not np.all(np.isfinite(vertices)):
        raise ValueError(f"mesh file {path}: non-finite vertices")
    if not np.issubdtype(faces.dtype, np.integer) or faces.min() < 0 or faces.max() >= len(vertices):
        raise ValueError(f"mesh file {path}: face indices outside the {len(vertices)} vertices")
    mesh = trimesh.Trimesh(vertices, faces.astype(np.int64), process=False)
    mesh.apply_scale(float(scale))
    if transform is not None:
        mesh.apply_transform(check_transform(transform))
    log.info("loaded %s: %d vertices, %d faces", path, len(mesh.vertices), len(mesh.faces))
    return mesh


def mesh_scene(path, scale=1.0, transform=None, solids=(), name=None):
    """:class:`~scenes.geometry.SceneGeometry` of a mesh file plus optional solid boxes.

    All mesh faces get the label ``"mesh"`` and the "textured" tag; the extra ``solids`` (boxes
    of :class:`~scenes.geometry.Box`) add their triangles and solids. The mesh's own closed
    (watertight, outward-wound) components are solids too
    (:class:`~scenes.mesh_solids.MeshSolids`, ``SceneGeometry.mesh_solids``); when some
    components are not closed one warning says so (their obstacles need ``solids``). The
    bounds are the bounding box of everything.
    """
    from .mesh_solids import MeshSolids

    mesh = load_mesh(path, scale, transform)
    mesh_solids, _ = MeshSolids.from_mesh(mesh, f"mesh file {os.fspath(path)}")
    boxes = list(solids)
    lo = mesh.bounds[0].copy()
    hi = mesh.bounds[1].copy()
    for b in boxes:
        lo = np.minimum(lo, b.lower)
        hi = np.maximum(hi, b.upper)
    flat = hi - lo <= 0
    hi[flat] = lo[flat] + 1e-3  # a flat mesh (a single plane) still gets a volume
    n = len(mesh.faces)
    geometry = assemble(
        name or os.path.splitext(os.path.basename(os.fspath(path)))[0],
        boxes,
        [lo, hi],
        extra_mesh=mesh,
        extra_labels=np.full(n, "mesh", dtype=object),
        extra_textured=np.ones(n, dtype=bool),
    )
    geometry.mesh_solids = mesh_solids
    return geometry

