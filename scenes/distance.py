"""Signed distance field of a scene on a regular grid, with trilinear interpolation and its gradient.

Used by the trajectory optimizer (:mod:`planner.trajectory.optimize`) for its collision cost.

The grid's nodes are ``lower + i * pitch`` over the planning bounds padded by ``pad``. Node
values:

- a scene whose mesh is exactly the union of its solid boxes (the built-in scenes,
  ``CollisionChecker.solids_cover_mesh``): the exact signed distance to the union of the boxes
  (``min`` over boxes of each box's signed distance: exact outside, inside it is the depth
  into the deepest box, a lower bound of the true depth);
- any other mesh: the Euclidean distance transform (``scipy.ndimage``) of an occupancy grid
  whose occupied nodes are those within half a pitch of a surface lattice point or inside a
  solid (strictly inside a solid box, or inside a closed component of the mesh,
  :class:`scenes.mesh_solids.MeshSolids`); nodes inside a solid get minus their distance to
  the free space. The error is about one pitch.

Between nodes the value is trilinear, its gradient the gradient of that trilinear cell
(one-sided on cell faces, as :func:`field.field_gradient`). Outside the grid the query clamps
to the border (gradient 0 along clamped axes).

Units: m; gradients are dimensionless (m per m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ._kernels import trilinear_distance
from .geometry import box_local_abs, points_in_boxes
from .tolerances import INSIDE_TOL

__all__ = ["DistanceField", "distance_field", "MAX_DISTANCE_NODES"]

#: Largest number of grid nodes; the pitch grows (x 1.25) until the grid fits.
MAX_DISTANCE_NODES = 4_000_000


@dataclass(frozen=True)
class DistanceField:
    """Signed distance (m) on grid nodes ``lower + i * pitch``, ``values`` of shape ``shape``."""

    lower: np.ndarray
    pitch: float
    values: np.ndarray
    exact_nodes: bool

    @property
    def shape(self):
        return self.values.shape

    def query(self, positions):
        """Distance ``(N,)`` m and its gradient ``(N, 3)`` at ``positions (N, 3)`` m (trilinear;
        the numba kernel :func:`scenes._kernels.trilinear_distance`, pinned to
        :meth:`query_reference` by a test)."""
        p = np.ascontiguousarray(np.asarray(positions, dtype=np.float64).reshape(-1, 3))
        d = np.empty(len(p))
        grad = np.empty((len(p), 3))
        trilinear_distance(self._values_c, np.asarray(self.lower, dtype=np.float64), float(self.pitch), p, d, grad)
        return d, grad

    @property
    def _values_c(self):
        v = self.values
        return v if v.flags.c_contiguous and v.dtype == np.float64 else np.ascontiguousarray(v, dtype=np.float64)

    def query_reference(self, positions):
        """The same as :meth:`query` in vectorized numpy (the independent reference of the tests)."""
        p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        shape = np.array(self.values.shape)
        u = (p - self.lower) / self.pitch
        inside = (u >= 0) & (u <= shape - 1)
        u = np.clip(u, 0.0, shape - 1)
        i0 = np.minimum(np.floor(u).astype(np.int64), shape - 2)
        f = u - i0
        v = self.values
        x0, y0, z0 = i0[:, 0], i0[:, 1], i0[:, 2]
        c = np.empty((len(p), 2, 2, 2))
        for a in (0, 1):
            for b in (0, 1):
                for k in (0, 1):
                    c[:, a, b, k] = v[x0 + a, y0 + b, z0 + k]
        fx, fy, fz = f[:, 0], f[:, 1], f[:, 2]
        # along z, then y, then x
        cz = c[:, :, :, 0] * (1 - fz)[:, None, None] + c[:, :, :, 1] * fz[:, None, None]  # (N, 2, 2)
        dz = c[:, :, :, 1] - c[:, :, :, 0]
        cy = cz[:, :, 0] * (1 - fy)[:, None] + cz[:, :, 1] * fy[:, None]  # (N, 2)
        dy = cz[:, :, 1] - cz[:, :, 0]
        d = cy[:, 0] * (1 - fx) + cy[:, 1] * fx
        gx = cy[:, 1] - cy[:, 0]
        gy = dy[:, 0] * (1 - fx) + dy[:, 1] * fx
        dzy = dz[:, :, 0] * (1 - fy)[:, None] + dz[:, :, 1] * fy[:, None]
        gz = dzy[:, 0] * (1 - fx) + dzy[:, 1] * fx
        grad = np.stack([gx, gy, gz], axis=1) / self.pitch
        grad = np.where(inside, grad, 0.0)
        return d, grad


def _box_signed_distance(points, arrays, chunk=20_000):
    """Signed distance (m) from points to the union of boxes (``min`` of the boxes' own)."""
    out = np.full(len(points), np.inf)
    half = arrays.half
    for s in range(0, len(points), chunk):
        loc = box_local_abs(np.ascontiguousarray(points[s : s + chunk]), arrays)  # (n, B, 3)
        excess = np.maximum(loc - half[None], 0.0)
        outside = np.sqrt(np.einsum("nbk,nbk->nb", excess, excess))
        depth = (half[None] - loc).min(axis=2)  # > 0 inside
        sd = np.where(depth > 0, -depth, outside)
        out[s : s + chunk] = sd.min(axis=1)
    return out


def distance_field(world, pitch=0.1, pad=0.5):
    """:class:`DistanceField` of a :class:`scenes.World` (its mesh, solids and bounds).

    ``pitch`` (m) is the node spacing (grows so the grid stays under :data:`MAX_DISTANCE_NODES`),
    ``pad`` (m) how far the grid extends beyond the planning bounds.
    """
    if not (math.isfinite(pitch) and pitch > 0):
        raise ValueError(f"pitch: must be a finite number > 0 (m), got {pitch!r}")
    coll = world.collision
    lo_b, hi_b = np.asarray(world.bounds, dtype=np.float64)
    lo, hi = lo_b - pad, hi_b + pad
    while np.prod(np.ceil((hi - lo) / pitch) + 1) > MAX_DISTANCE_NODES:
        pitch *= 1.25
    shape = tuple(int(n) for n in np.ceil((hi - lo) / pitch).astype(int) + 1)
    axes = [lo[a] + pitch * np.arange(shape[a]) for a in range(3)]
    nodes = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    arrays = coll._solid_arrays
    if coll.solids_cover_mesh:
        values = _box_signed_distance(nodes, arrays).reshape(shape)
        return DistanceField(lo, float(pitch), values, True)
    from .collision import _surface_lattice

    occupied = np.zeros(shape, dtype=bool)
    for pts in _surface_lattice(np.asarray(world.mesh.triangles, dtype=np.float64), pitch / 2):
        ijk = np.rint((pts - lo) / pitch).astype(np.int64)
        ok = np.all((ijk >= 0) & (ijk < np.array(shape)), axis=1)
        occupied[tuple(ijk[ok].T)] = True
    solid = np.zeros(shape, dtype=bool)
    if len(arrays.centers):
        solid = points_in_boxes(nodes, arrays, INSIDE_TOL).reshape(shape)
    if coll.mesh_solids is not None:
        solid |= coll.mesh_solids.contains(nodes).reshape(shape)
    occupied |= solid
    if not occupied.any():
        return DistanceField(lo, float(pitch), np.full(shape, 1e3), False)
    values = ndimage.distance_transform_edt(~occupied, sampling=pitch)
    if solid.any():
        values = values - ndimage.distance_transform_edt(solid, sampling=pitch) * solid
    return DistanceField(lo, float(pitch), values, False)
