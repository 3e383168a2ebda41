"""Scene geometry: solid boxes and the :class:`SceneGeometry` container.

Frames and units: world frame, metres, +z up, floor at ``z = 0`` for the built-in scenes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import trimesh

from . import _kernels
from .tolerances import INSIDE_TOL

__all__ = ["Box", "BoxArrays", "SceneGeometry", "assemble", "points_in_boxes", "points_vs_boxes", "box_arrays",
           "box_local_abs"]

# Vertices and outward-wound triangles of the unit cube [-1, 1]^3 (12 faces).
_CUBE_V = np.array(
    [[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1], [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]],
    dtype=np.float64,
)
_CUBE_F = np.array(
    [
        [0, 2, 1], [0, 3, 2],  # z-
        [4, 5, 6], [4, 6, 7],  # z+
        [0, 1, 5], [0, 5, 4],  # y-
        [3, 7, 6], [3, 6, 2],  # y+
        [0, 4, 7], [0, 7, 3],  # x-
        [1, 2, 6], [1, 6, 5],  # x+
    ],
    dtype=np.int64,
)


@dataclass(frozen=True)
class Box:
    """A solid box (obstacle) in the world frame.

    Attributes
    ----------
    center : (3,) float64, m
    half_extents : (3,) float64, m, all > 0
    rotation : (3, 3) float64
        ``R_world_box``; identity for an axis-aligned box.
    label : str
        Surface label of its faces (``"wall"``, ``"shelf"``, ...), used for landmark densities.
    textured : bool
        Whether its faces carry the "textured" tag.
    """

    center: tuple
    half_extents: tuple
    rotation: tuple = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    label: str = "solid"
    textured: bool = False

    def __post_init__(self):
        c = np.asarray(self.center, dtype=np.float64)
        h = np.asarray(self.half_extents, dtype=np.float64)
        R = np.asarray(self.rotation, dtype=np.float64)
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise ValueError(f"center: expected 3 finite numbers, got {self.center!r}")
        if h.shape != (3,) or not np.all(np.isfinite(h)) or np.any(h <= 0):
            raise ValueError(f"half_extents: expected 3 finite numbers > 0, got {self.half_extents!r}")
        if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-9):
            raise ValueError("rotation: expected a 3x3 rotation matrix")
        object.__setattr__(self, "center", tuple(float(v) for v in c))
        object.__setattr__(self, "half_extents", tuple(float(v) for v in h))
        object.__setattr__(self, "rotation", tuple(tuple(float(v) for v in row) for row in R))

    @classmethod
    def from_bounds(cls, lower, upper, label="solid", textured=False):
        """Axis-aligned box from its ``lower`` and ``upper`` corners ((3,) m each)."""
        lo = np.asarray(lower, dtype=np.float64)
        hi = np.asarray(upper, dtype=np.float64)
        if lo.shape != (3,) or hi.shape != (3,):
            raise ValueError(f"lower/upper: expected 3 numbers each, got {lower!r}, {upper!r}")
        if not np.all(hi > lo):
            raise ValueError(f"upper: must exceed lower on every axis, got {lower!r}, {upper!r}")
        return cls(tuple((lo + hi) / 2), tuple((hi - lo) / 2), label=label, textured=textured)

    @classmethod
    def oriented(cls, center_xy, z_range, yaw, u_range, v_range, label="solid", textured=False):
        """Box rotated by ``yaw`` (rad) about +z; ``u``/``v`` ranges (m) are in its own x/y axes
        measured from ``center_xy``; ``z_range`` is ``(z0, z1)`` in world z."""
        c, s = np.cos(yaw), np.sin(yaw)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        uc, vc = (u_range[0] + u_range[1]) / 2, (v_range[0] + v_range[1]) / 2
        center = np.array([center_xy[0], center_xy[1], 0.0]) + R @ np.array([uc, vc, 0.0])
        center[2] = (z_range[0] + z_range[1]) / 2
        half = ((u_range[1] - u_range[0]) / 2, (v_range[1] - v_range[0]) / 2, (z_range[1] - z_range[0]) / 2)
        return cls(tuple(center), half, tuple(map(tuple, R)), label=label, textured=textured)

    @property
    def is_axis_aligned(self):
        return bool(np.allclose(self.rotation, np.eye(3)))

    @property
    def lower(self):
        """(3,) float64: lower corner of the axis-aligned bounding box, m."""
        return np.asarray(self.center) - np.abs(np.asarray(self.rotation)) @ np.asarray(self.half_extents)

    @property
    def upper(self):
        """(3,) float64: upper corner of the axis-aligned bounding box, m."""
        return np.asarray(self.center) + np.abs(np.asarray(self.rotation)) @ np.asarray(self.half_extents)

    def vertices_faces(self):
        """(8, 3) float64 world vertices and (12, 3) int64 outward-wound triangles."""
        R = np.asarray(self.rotation)
        v = (_CUBE_V * np.asarray(self.half_extents)) @ R.T + np.asarray(self.center)
        return v, _CUBE_F.copy()

    def contains(self, points, tol=INSIDE_TOL):
        """(N,) bool: points ((N, 3) m) at least ``tol`` inside every face."""
        return points_in_boxes(points, [self], tol)


class BoxArrays(NamedTuple):
    """Stacked boxes: ``centers (B, 3)``, ``rotations (B, 3, 3)`` (R_world_box), ``half (B, 3)``."""

    centers: np.ndarray
    rotations: np.ndarray
    half: np.ndarray


def box_arrays(boxes):
    """:class:`BoxArrays` of a sequence of :class:`Box`."""
    if len(boxes) == 0:
        return BoxArrays(np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros((0, 3)))
    return BoxArrays(
        np.array([b.center for b in boxes], dtype=np.float64),
        np.array([b.rotation for b in boxes], dtype=np.float64),
        np.array([b.half_extents for b in boxes], dtype=np.float64),
    )


def box_local_abs(points, arrays):
    """``|R_box^T (p - c_box)|`` for every point and box: (N, B, 3) float64, m.

    Axis-aligned boxes skip the rotation; rotated ones use one batched matmul.
    """
    centers, rots, half = arrays
    d = points[:, None, :] - centers[None]  # (N, B, 3)
    rotated = ~np.all(np.abs(rots - np.eye(3)) == 0.0, axis=(1, 2))
    if np.any(rotated):
        k = np.flatnonzero(rotated)
        d[:, k] = np.matmul(d[:, k].transpose(1, 0, 2), rots[k]).transpose(1, 0, 2)
    return np.abs(d, out=d)


def points_in_boxes(points, boxes, tol=INSIDE_TOL):
    """Which points lie strictly inside any of the solid boxes.

    Parameters
    ----------
    points : (N, 3) float64, m, world frame
    boxes : sequence of :class:`Box`, or :class:`BoxArrays`
    tol : float, m
        A point must be at least this far inside every face of a box.

    Returns
    -------
    inside : (N,) bool
    """
    pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
    arrays = boxes if isinstance(boxes, BoxArrays) else box_arrays(boxes)
    return points_vs_boxes(pts, arrays, tol)[0]


def points_vs_boxes(points, arrays, tol=INSIDE_TOL):
    """Inside test and distance to the nearest box in one pass (:mod:`scenes._kernels`).

    Parameters
    ----------
    points : (N, 3) float64, m, C-contiguous
    arrays : :class:`BoxArrays`
    tol : float, m (the inside test's margin)

    Returns
    -------
    inside : (N,) bool
    distance : (N,) float64, m (0 on or inside a box, ``inf`` without boxes)
    """
    inside = np.zeros(len(points), dtype=bool)
    dist = np.full(len(points), np.inf)
    if len(arrays.centers) and len(points):
        _kernels.points_vs_boxes(points, arrays.centers, arrays.rotations, arrays.half, float(tol), inside, dist)
    return inside, dist


@dataclass
class SceneGeometry:
    """Triangle mesh of a scene plus its solid boxes and surface tags.

    Attributes
    ----------
    name : str
    mesh : trimesh.Trimesh
        Whole scene, world frame, m.
    solids : tuple of :class:`Box`
        Solid obstacles for the inside test (a body wholly inside a closed mesh is "free" for fcl).
    face_labels : (F,) object array of str
        Surface label of every mesh face.
    textured : (F,) bool
        "textured" tag of every mesh face.
    bounds : (2, 3) float64, m
        Free interior of the scene (the default planning and field bounds).
    solids_cover_mesh : bool
        True when the mesh is exactly the solids' surfaces (exact box distances apply).
    mesh_solids : :class:`scenes.mesh_solids.MeshSolids` or None
        Inside test of the closed components of a loaded mesh file (None: none, or a built-in).
    """

    name: str
    mesh: trimesh.Trimesh
    solids: tuple
    face_labels: np.ndarray
    textured: np.ndarray
    bounds: np.ndarray
    solids_cover_mesh: bool = False
    mesh_solids: object = None

    @property
    def labels(self):
        """Sorted tuple of the distinct surface labels."""
        return tuple(sorted(set(self.face_labels.tolist())))


def assemble(name, boxes, bounds, extra_mesh=None, extra_labels=None, extra_textured=None):
    """Build a :class:`SceneGeometry` from solid boxes (and optionally an extra mesh).

    Parameters
    ----------
    name : str
    boxes : sequence of :class:`Box`
        Each becomes 12 triangles and one solid.
    bounds : (2, 3) array-like, m
    extra_mesh : trimesh.Trimesh or None
        Mesh placed before the boxes' triangles (a loaded mesh file).
    extra_labels : (F_extra,) str array or None
    extra_textured : (F_extra,) bool array or None
    """
    verts, faces, labels, textured = [], [], [], []
    offset = 0
    if extra_mesh is not None:
        verts.append(np.asarray(extra_mesh.vertices, dtype=np.float64))
        faces.append(np.asarray(extra_mesh.faces, dtype=np.int64))
        labels.append(np.asarray(extra_labels, dtype=object))
        textured.append(np.asarray(extra_textured, dtype=bool))
        offset = len(verts[0])
    for b in boxes:
        v, f = b.vertices_faces()
        verts.append(v)
        faces.append(f + offset)
        offset += len(v)
        labels.append(np.full(len(f), b.label, dtype=object))
        textured.append(np.full(len(f), b.textured, dtype=bool))
    if not faces:
        raise ValueError(f"scene {name!r}: no geometry")
    mesh = trimesh.Trimesh(np.concatenate(verts), np.concatenate(faces), process=False)
    b = np.asarray(bounds, dtype=np.float64).reshape(2, 3)
    if not np.all(b[1] > b[0]):
        raise ValueError(f"scene {name!r}: bounds upper must exceed lower, got {b.tolist()}")
    return SceneGeometry(
        name=name,
        mesh=mesh,
        solids=tuple(boxes),
        face_labels=np.concatenate(labels),
        textured=np.concatenate(textured),
        bounds=b,
        solids_cover_mesh=extra_mesh is None,
    )
