"""Layer rules of the 3D view (:mod:`planner.presentation.view`): how long the frustums along
the path are drawn, and which faces of the scene mesh are its ceiling (a layer of its own that
starts hidden). Units: m, world frame."""

from __future__ import annotations

import numpy as np

__all__ = ["FRUSTUM_SCENE_FRACTION", "FRUSTUM_MIN_M", "FRUSTUM_MAX_M", "CEILING_NORMAL_Z", "CEILING_TOP_FRACTION",
           "path_frustum_length", "split_ceiling"]

#: Length of the frustums along the path, as a fraction of the bounds' diagonal (a 12 m room: 0.6 m).
FRUSTUM_SCENE_FRACTION = 0.05
#: Shortest and longest frustum (m) along the path (never longer than ``camera.max_range``).
FRUSTUM_MIN_M, FRUSTUM_MAX_M = 0.2, 2.0
#: A face is horizontal (a ceiling candidate) when its normal is within about 25 deg of vertical.
CEILING_NORMAL_Z = 0.9
#: Ceiling faces: horizontal faces in this top fraction of the bounds' height, or (a loaded mesh,
#: whose planning bounds may end below or above its ceiling) of the mesh's own height.
CEILING_TOP_FRACTION = 0.05


def path_frustum_length(bounds, max_range=None):
    """Length (m) of the frustums drawn along the path: :data:`FRUSTUM_SCENE_FRACTION` of the
    diagonal of ``bounds`` ((2, 3) m), clamped to :data:`FRUSTUM_MIN_M` .. :data:`FRUSTUM_MAX_M`
    and to ``max_range`` (m, None: no cap)."""
    lo, hi = np.asarray(bounds, dtype=np.float64)
    length = float(np.clip(FRUSTUM_SCENE_FRACTION * np.linalg.norm(hi - lo), FRUSTUM_MIN_M, FRUSTUM_MAX_M))
    return min(length, float(max_range)) if max_range is not None else length


def split_ceiling(tris, bounds, loaded_mesh):
    """(T,) bool: the ceiling's triangles of ``tris`` (T, 3, 3) m: horizontal faces
    (:data:`CEILING_NORMAL_Z`) whose centre lies in the top :data:`CEILING_TOP_FRACTION` of the
    bounds' height or above it, or (``loaded_mesh``) in that top fraction of the mesh's own height."""
    if not len(tris):
        return np.zeros(0, dtype=bool)
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    horiz = np.abs(n[:, 2]) > CEILING_NORMAL_Z * np.linalg.norm(n, axis=1)
    lo_b, hi_b = np.asarray(bounds[0], dtype=np.float64), np.asarray(bounds[1], dtype=np.float64)
    zc = tris[:, :, 2].mean(axis=1)
    top = zc >= hi_b[2] - CEILING_TOP_FRACTION * (hi_b[2] - lo_b[2])
    if loaded_mesh:
        z_lo, z_hi = float(tris[:, :, 2].min()), float(tris[:, :, 2].max())
        top |= zc >= z_hi - CEILING_TOP_FRACTION * (z_hi - z_lo)
    return horiz & top
