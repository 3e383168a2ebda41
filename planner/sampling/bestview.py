"""Orientation-optimal planning: the best orientation at the field's voxel centers, interpolated.

The spaces ``xyz_best_yaw`` and ``xyz_best_view`` (:mod:`planner.sampling.spaces`) plan positions only;
the camera attitude at a position is the best one there. Solving for it per edge sample is too
slow inside RRT* (about 11 us per pose for the exact quadratic-trace yaw, about 200 us for the
harmonic / info-kernel search), so :class:`OrientationTable` solves once per
``(field, metric, mounting)`` on all voxel centers (one batched call) and interpolates between
them:

- ``best_yaw``: :func:`field.best_yaw` at each center; the table stores the vector
  ``w (cos yaw, sin yaw)``, interpolated trilinearly between centers (the field's own
  trilinear convention, clamped to the outermost centers), then ``atan2``. At a voxel center
  the yaw is the solver's yaw (exactly: interpolation fractions within 1e-9 voxel of a center
  snap to it); between centers it is a smooth blend, not the exact optimum there (which can
  jump by up to pi where two yaws are equally good).
- ``best_view``: :func:`field.best_view` at each center; the table stores ``w`` times the
  unit optical axis, interpolated trilinearly and normalized; ``R_world_cam = look_at(axis)``
  (roll does not change the information).

The weight ``w = max(value, VOTE_FLOOR * max|value|)`` is the metric at the center's best
orientation: the field's kernels are themselves interpolated trilinearly, so between centers
the information is dominated by the more informative neighbours, and a neighbour that sees
nothing (whose "best" yaw is arbitrary) must not pull the blend. Measured on 20000 random
positions of the two_walls / room examples (trace): the interpolated yaw reaches at least
99.8 % / 96.7 % of the exact best-yaw trace at 99 % of the positions (median 100 %), where
unit vectors without the weight reach only 3.6 % / 34 % at the 1st percentile.

Tables are cached in ``Problem.cache`` (and, for scenarios, with the cached world and field),
so replanning the same scenario does not solve again.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from . import _kernels as pk

__all__ = ["OrientationTable", "orientation_table", "TABLE_KINDS"]

#: What a table stores per voxel center: the best yaw for the mounting, or the best optical axis.
TABLE_KINDS = ("best_yaw", "best_view")
#: Smallest interpolation weight of a center, as a fraction of the largest |metric| in the table.
VOTE_FLOOR = 1e-6


@dataclass(frozen=True, eq=False)
class OrientationTable:
    """The best orientation at every voxel center of a field.

    Attributes
    ----------
    kind : ``"best_yaw"`` or ``"best_view"``
    metric : str
    lower : (3,) float64, m, the field's lower corner
    voxel_size : float, m
    shape : (3,) int64, voxels along x, y, z
    table : (nx, ny, nz, K) float64, the interpolated quantity: ``w (cos, sin)`` of the best yaw
        (K = 2) or ``w`` times the best optical axis (K = 3), ``w`` the voting weight
    yaw : (nx, ny, nz) float64 rad, the best yaw (``best_yaw`` only, else None)
    value : (nx, ny, nz) float64, the metric at the best orientation at each center
    R_body_cam : (3, 3) float64, the mounting the yaw was solved for
    build_time : float, s
    """

    kind: str
    metric: str
    lower: np.ndarray
    voxel_size: float
    shape: np.ndarray
    table: np.ndarray
    yaw: np.ndarray | None
    value: np.ndarray
    R_body_cam: np.ndarray
    build_time: float = 0.0

    @classmethod
    def build(cls, field, metric=None, kind="best_yaw", R_body_cam=None, interpolation="trilinear"):
        """Solve the best orientation on all of ``field.voxel_centers`` (one batched call).

        ``interpolation`` is the field query mode the solver maximizes (at a voxel center both
        modes give the voxel's own kernel, so it does not change the result there).
        """
        from field import best_view, best_yaw
        from field.rotations import CAMERA_FORWARD_MOUNT

        if kind not in TABLE_KINDS:
            raise ValueError(f"orientation table: kind must be one of {TABLE_KINDS}, got {kind!r}")
        M = np.ascontiguousarray(CAMERA_FORWARD_MOUNT if R_body_cam is None else R_body_cam, dtype=np.float64)
        shape = tuple(int(s) for s in field.shape)
        centers = field.voxel_centers  # x slowest, z fastest: reshapes to (nx, ny, nz)
        t0 = time.perf_counter()
        if kind == "best_yaw":
            yaw, value = best_yaw(field, centers, metric=metric, R_body_cam=M, interpolation=interpolation,
                                  return_value=True)
            yaw = np.asarray(yaw, dtype=np.float64).reshape(shape)
            table = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
        else:
            bv = best_view(field, centers, metric=metric, interpolation=interpolation)
            yaw, value = None, bv.value
            table = np.asarray(bv.optical_axis, dtype=np.float64).reshape(shape + (3,))
        value = np.asarray(value, dtype=np.float64).reshape(shape)
        finite = value[np.isfinite(value)]
        top = float(np.max(np.abs(finite))) if finite.size else 0.0
        floor = VOTE_FLOOR * top if top > 0 else 1.0
        weight = np.maximum(np.nan_to_num(value, nan=floor, neginf=floor, posinf=floor), floor)
        table = table * weight[..., None]
        return cls(kind, metric, np.asarray(field.lower, dtype=np.float64).copy(), float(field.voxel_size),
                   np.array(shape, dtype=np.int64), np.ascontiguousarray(table),
                   None if yaw is None else np.ascontiguousarray(yaw),
                   value, M, time.perf_counter() - t0)

    @property
    def centers(self):
        """(nx, ny, nz, 3) float64: the voxel centers (m)."""
        axes = [self.lower[a] + (np.arange(self.shape[a]) + 0.5) * self.voxel_size for a in range(3)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)

    def _args(self):
        return self.table, self.lower, self.voxel_size, self.shape

    def yaw_at(self, positions):
        """Interpolated best yaw ``(N,)`` rad at ``positions (N, 3)`` (``best_yaw`` tables)."""
        if self.kind != "best_yaw":
            raise ValueError("yaw_at: this table stores optical axes (kind='best_view')")
        p = np.ascontiguousarray(np.atleast_2d(positions), dtype=np.float64)
        return pk.table_yaw(p, *self._args())

    def axis_at(self, positions):
        """Interpolated unit optical axis ``(N, 3)`` at ``positions (N, 3)``."""
        p = np.ascontiguousarray(np.atleast_2d(positions), dtype=np.float64)
        if self.kind == "best_view":
            return pk.table_axis(p, *self._args())
        from field.rotations import yaw_to_matrix

        return yaw_to_matrix(self.yaw_at(p), self.R_body_cam)[:, :, 2]


def orientation_table(problem, kind, metric, interpolation="trilinear"):
    """The :class:`OrientationTable` of ``problem`` (cached in ``problem.cache``).

    Needs ``problem.field_fn`` (a zero-argument callable returning the information field).
    """
    fn = getattr(problem, "field_fn", None)
    if fn is None:
        raise ValueError(
            f"planner.space: the {kind.replace('best_', 'best ')} spaces need an information field "
            "(Problem.field_fn); this problem has none"
        )
    R = np.ascontiguousarray(problem.R_body_cam, dtype=np.float64)
    key = ("orientation_table", kind, metric, interpolation, R.tobytes() if kind == "best_yaw" else b"")
    cache = problem.cache if getattr(problem, "cache", None) is not None else {}
    hit = cache.get(key)
    field = fn()
    if getattr(field, "blocks", False):
        raise ValueError(
            f"planner.space: the {kind.replace('best_', 'best ')} spaces solve a table over every voxel of the "
            "planning box, which needs the dense field; this scenario reads its tiled store block by block "
            "(field.access: blocks, or auto over the budget): choose planner.space xyz_yaw or se3, or field.access: "
            "dense with a smaller field.lower/upper"
        )
    # the table belongs to one field object: rebuild if the problem now serves another one
    if hit is not None and hit[0] is field:
        return hit[1]
    table = OrientationTable.build(field, metric, kind, R, interpolation)
    cache[key] = (field, table)
    return table
