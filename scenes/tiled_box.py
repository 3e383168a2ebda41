"""A tiled field seen over the planning box and queried block by block (``field.access: blocks``).

:func:`scenes.world.tiled_field_of` returns a :class:`TiledBox` when the planning box is read
from a tiled store without a dense array: the planner's objective, validity floor, path
evaluation and the trajectory optimizer's cost query it like the dense sub-field
``TiledField.subfield(lower, upper)`` would be queried, and every query reads the blocks it
needs through the store's block cache (:class:`field.TiledField`, bounded by its
``cache_bytes``). Nothing of the size of the box is allocated.

Equal to the dense sub-field: a :class:`TiledBox` covers the same voxel box ``[lo, hi)`` of the
store's grid as ``subfield`` would, and clips each position into the box of its voxel centres
``[lower + vs / 2, upper - vs / 2]`` before asking the store. There the dense sub-field's
trilinear interpolation clamps (the value of its face voxels, derivative 0 across the face);
the store's own field continues beyond the box, so without the clip a position within half a
voxel of a face of the planning box would interpolate towards voxels outside it. With the clip
and the position derivative set to 0 along a clipped axis, the values and gradients equal the
dense sub-field's to rounding (the store answers with the dense field's numbers to rounding,
:mod:`field.tiled`).
"""

from __future__ import annotations

import numpy as np

from field.validation import apply_outside_policy, as_poses

__all__ = ["TiledBox"]


class TiledBox:
    """The voxel box ``[lo, hi)`` (per-axis indices into ``tiled``'s grid) of a tiled field.

    Attributes as :class:`field.InformationField` (``lower``, ``upper``, ``voxel_size``,
    ``shape``, ``n_voxels``, ``kernel``, ``perturbation``, ``visibility``, ``sigma``,
    ``min_range``, ``max_range``, ``dtype``, ``occlusion``), plus ``tiled`` (the store) and
    ``blocks = True`` (read block by block: no ``kernel_data``, no ``voxel_centers``, no fused
    point query). Queries: :meth:`metric`, :meth:`information`, :meth:`gradient`,
    :meth:`unchecked_metric_function`.
    """

    #: Read block by block (the planner's switch: no fused kernels, no orientation tables).
    blocks = True

    def __init__(self, tiled, lo, hi):
        lo = tuple(int(x) for x in lo)
        hi = tuple(int(x) for x in hi)
        if not all(0 <= lo[a] < hi[a] <= tiled.shape[a] for a in range(3)):
            raise ValueError(f"voxel box: [{list(lo)}, {list(hi)}) is not a non-empty box of the grid {tiled.shape}")
        self.tiled = tiled
        self.lo_index, self.hi_index = lo, hi
        self.voxel_size = float(tiled.voxel_size)
        # as TiledField.subfield computes the sub-field's corner: lower + i0 * voxel_size
        self.lower = np.array([tiled.lower[a] + lo[a] * self.voxel_size for a in range(3)])
        self.shape = tuple(hi[a] - lo[a] for a in range(3))
        self._centre_lo = self.lower + 0.5 * self.voxel_size
        self._centre_hi = self.lower + (np.array(self.shape) - 0.5) * self.voxel_size
        for name in ("kernel", "perturbation", "visibility", "sigma", "min_range", "max_range", "dtype", "occlusion"):
            setattr(self, name, getattr(tiled, name))

    @property
    def upper(self):
        """(3,) float64: ``lower + shape * voxel_size`` (m), as the dense sub-field's."""
        return self.lower + np.array(self.shape) * self.voxel_size

    @property
    def n_voxels(self):
        return int(np.prod(self.shape))

    @property
    def dense_nbytes(self):
        """Bytes the dense sub-field's kernels would take (not allocated here)."""
        return self.n_voxels * self.tiled.numbers_per_voxel * self.tiled.dtype.itemsize

    @property
    def cache_stats(self):
        """The store's block cache: ``bytes``, ``budget``, ``hits``, ``misses``, ``entries``."""
        return self.tiled.cache_stats

    def stored_blocks_in_box(self):
        """Keys ``(i, j, k)`` of the stored blocks that overlap the box (the others are zeros)."""
        bv = self.tiled.block_voxels
        b0 = [self.lo_index[a] // bv[a] for a in range(3)]
        b1 = [(self.hi_index[a] - 1) // bv[a] for a in range(3)]
        return [b for b in self.tiled.stored_blocks if all(b0[a] <= b[a] <= b1[a] for a in range(3))]

    def __repr__(self):
        return (f"TiledBox({self.tiled.path!r}, voxels [{list(self.lo_index)}, {list(self.hi_index)}), "
                f"{self.kernel}, cache {self.tiled.cache_bytes} B)")  # fmt: skip

    # ------------------------------------------------------------------------------- queries
    def _clip(self, t):
        """Positions ``(N, 3)`` clipped into the box of the voxel centres, and ``(N, 3) bool``:
        where an axis was clipped (or lies on the centre box's face)."""
        tc = np.clip(t, self._centre_lo, self._centre_hi)
        return np.ascontiguousarray(tc), (t <= self._centre_lo) | (t >= self._centre_hi)

    def _poses(self, positions, rotations, outside):
        t, R, single, mask = as_poses(positions, rotations, box=(self.lower, self.upper))
        t, nan_mask = apply_outside_policy(t, single, mask, outside, self.lower, self.upper)
        return t, R, single, nan_mask

    def metric(self, positions, rotations, metric=None, interpolation="nearest", outside="raise"):
        """As :meth:`field.InformationField.metric` of the dense sub-field over the box."""
        t, R, single, nan_mask = self._poses(positions, rotations, outside)
        out = np.asarray(self.tiled.metric(self._clip(t)[0], R, metric=metric, interpolation=interpolation,
                                           outside="clip"), dtype=np.float64).reshape(-1)  # fmt: skip
        if nan_mask is not None:
            out[nan_mask] = np.nan
        return float(out[0]) if single else out

    def information(self, positions, rotations, interpolation="nearest", outside="raise"):
        """As :meth:`field.InformationField.information` (info kernel only)."""
        t, R, single, nan_mask = self._poses(positions, rotations, outside)
        out = np.array(self.tiled.information(self._clip(t)[0], R, interpolation=interpolation, outside="clip"))
        if nan_mask is not None:
            out[nan_mask] = np.nan
        return out[0] if single else out

    def gradient(self, positions, rotations, metric=None, interpolation="trilinear", outside="raise"):
        """As :func:`field.field_gradient` on the dense sub-field: a :class:`field.Gradient`
        (``d_position`` 0 along an axis clipped to the voxel centres' box, as the dense field's)."""
        from field import Gradient

        t, R, single, nan_mask = self._poses(positions, rotations, outside)
        tc, edge = self._clip(t)
        g = self.tiled.gradient(tc, R, metric=metric, interpolation=interpolation, outside="clip")
        value = np.array(g.value, dtype=np.float64).reshape(-1)
        d_position = np.array(g.d_position, dtype=np.float64).reshape(-1, 3)
        d_rotation = np.array(g.d_rotation, dtype=np.float64).reshape(-1, 3)
        d_position[edge] = 0.0
        if nan_mask is not None:
            value[nan_mask] = np.nan
            d_position[nan_mask] = np.nan
            d_rotation[nan_mask] = np.nan
        if single:
            return Gradient(float(value[0]), d_position[0], d_rotation[0])
        return Gradient(value, d_position, d_rotation)

    def unchecked_metric_function(self, metric=None, interpolation="trilinear"):
        """``fn(positions (N, 3), R_world_cam (N, 3, 3)) -> (N,)``: the planner's query (poses it
        built: inside the box, orthonormal rotations), clipped as :meth:`metric`."""
        tiled = self.tiled
        lo, hi = self._centre_lo, self._centre_hi

        def query(positions, rotations):
            return np.asarray(tiled.metric(np.clip(positions, lo, hi), rotations, metric=metric,
                                           interpolation=interpolation, outside="clip"), dtype=np.float64)  # fmt: skip

        return query

    def point_query(self, metric=None, interpolation="trilinear"):
        """None: a box read block by block has no fused form (the planner takes its general edge path)."""
        return None
