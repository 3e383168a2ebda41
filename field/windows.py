"""Matchable windows: per landmark, the camera centres from which a feature matcher can match it.

A map built by structure from motion knows from where it saw each point: its track's images lie
at distances ``[d_min, d_max]`` from the point and within an angle ``spread`` of the point's
mean viewing direction (its normal). A descriptor such as SIFT matches over a limited change of
image scale and of viewpoint, so a landmark can be matched only from where its image scale is
within a ratio ``k`` of the scales the map saw it at and its viewing direction within an angle
of the directions it was seen from. A camera of focal length ``f`` (px) sees the point at scale
``f / d`` (px per m); the map's images (focal ``f_map``) saw it at ``f_map / d_min .. f_map / d_max``,
so the window is

    d in [d_min (f / f_map) / k, d_max (f / f_map) k]  and  angle(t - p, axis) <= spread + margin.

A :class:`LandmarkWindows` holds, per landmark, the distance range ``[min_distance,
max_distance]`` (m) and the cone ``angle(t - p, axis) <= half_angle``. The field
(:meth:`field.InformationField.build` with ``windows=``) decides it at each voxel centre, like the
range; :class:`field.PointCloudInformation` with the same windows decides it at each pose, so the
two agree exactly at voxel centres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._k_build_windows import window_mask
from .limits import MAX_MATCH_ANGLE_DEG, MAX_MATCH_SCALE_RATIO, MIN_MATCH_SCALE_RATIO
from .validation import as_normals, as_points

__all__ = ["LandmarkWindows", "check_windows", "check_scale_ratio", "check_angle_deg"]


def _vector(values, n, name):
    try:
        a = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a ({n},) array of numbers, got {type(values).__name__}") from None
    if a.shape != (n,):
        raise ValueError(f"{name}: expected shape ({n},) (one per landmark), got {a.shape}")
    bad = ~np.isfinite(a)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{name}[{i}]: must be finite, got {float(a[i])!r}")
    return np.ascontiguousarray(a)


def check_scale_ratio(value, name="scale_ratio"):
    """``value`` as a float in ``[MIN_MATCH_SCALE_RATIO, MAX_MATCH_SCALE_RATIO]``, else ``ValueError`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) or not (
        math.isfinite(value) and MIN_MATCH_SCALE_RATIO <= value <= MAX_MATCH_SCALE_RATIO
    ):
        raise ValueError(f"{name}: must be a number in [{MIN_MATCH_SCALE_RATIO:g}, {MAX_MATCH_SCALE_RATIO:g}], "
                         f"got {value!r}")  # fmt: skip
    return float(value)


def check_angle_deg(value, name="max_angle_deg"):
    """``value`` as a float in ``[0, MAX_MATCH_ANGLE_DEG]`` degrees, else ``ValueError`` naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) or not (
        math.isfinite(value) and 0.0 <= value <= MAX_MATCH_ANGLE_DEG
    ):
        raise ValueError(f"{name}: must be a number in [0, {MAX_MATCH_ANGLE_DEG:g}] deg, got {value!r}")
    return float(value)


@dataclass(frozen=True, eq=False)
class LandmarkWindows:
    """Per landmark, where it counts: ``min_distance <= |t - p| <= max_distance`` and
    ``angle(t - p, axis) <= half_angle`` (camera centre ``t``, landmark ``p``).

    Attributes
    ----------
    min_distance, max_distance : (M,) float64, m, ``0 <= min_distance <= max_distance``
    axis : (M, 3) float64, unit vectors (the landmark's mean viewing direction)
    half_angle : (M,) float64, rad in ``[0, pi]`` (``pi``: every direction)
    """

    min_distance: np.ndarray
    max_distance: np.ndarray
    axis: np.ndarray
    half_angle: np.ndarray

    def __post_init__(self):
        ax = as_points(self.axis, "windows.axis")
        n = ax.shape[0]
        ax = as_normals(ax, n, "windows.axis")
        lo = _vector(self.min_distance, n, "windows.min_distance")
        hi = _vector(self.max_distance, n, "windows.max_distance")
        ha = _vector(self.half_angle, n, "windows.half_angle")
        for name, bad in (("windows.min_distance", lo < 0), ("windows.max_distance", hi < lo),
                          ("windows.half_angle", (ha < 0) | (ha > math.pi))):  # fmt: skip
            if bad.any():
                i = int(np.argmax(bad))
                want = {"windows.min_distance": ">= 0 m", "windows.max_distance": f">= min_distance ({float(lo[i])!r} m)",
                        "windows.half_angle": "in [0, pi] rad"}[name]  # fmt: skip
                value = float({"windows.min_distance": lo, "windows.max_distance": hi, "windows.half_angle": ha}[name][i])
                raise ValueError(f"{name}[{i}]: must be {want}, got {value!r}")
        for k, v in (("min_distance", lo), ("max_distance", hi), ("axis", ax), ("half_angle", ha)):
            v.setflags(write=False)
            object.__setattr__(self, k, v)

    @classmethod
    def from_observations(cls, min_distance, max_distance, axis, spread, scale_ratio=2.0, max_angle_deg=45.0,
                          focal_ratio=1.0):  # fmt: skip
        """Windows of landmarks a map observed from distances ``[min_distance, max_distance]`` (m)
        within ``spread`` (rad) of ``axis``: ``[min_distance f / k, max_distance f k]`` with
        ``f = focal_ratio`` (the camera's focal length over the map images', so that the image
        scale is compared), ``k = scale_ratio``, and ``half_angle = min(spread + max_angle, pi)``.
        """
        k = check_scale_ratio(scale_ratio)
        ang = math.radians(check_angle_deg(max_angle_deg))
        if isinstance(focal_ratio, bool) or not isinstance(focal_ratio, (int, float, np.floating)) or not (
            math.isfinite(focal_ratio) and focal_ratio > 0
        ):
            raise ValueError(f"focal_ratio: must be a finite number > 0, got {focal_ratio!r}")
        ax = as_points(axis, "axis")
        n = ax.shape[0]
        lo = _vector(min_distance, n, "min_distance")
        hi = _vector(max_distance, n, "max_distance")
        sp = _vector(spread, n, "spread")
        f = float(focal_ratio)
        return cls(lo * f / k, hi * f * k, ax, np.minimum(sp + ang, math.pi))

    @property
    def n(self):
        return int(self.axis.shape[0])

    @property
    def reach(self):
        """The largest ``max_distance`` (m): no landmark counts farther (a field's range)."""
        return float(self.max_distance.max())

    def take(self, index):
        """The windows of the landmarks ``index`` (an index array or a boolean mask)."""
        return LandmarkWindows(self.min_distance[index], self.max_distance[index], self.axis[index],
                               self.half_angle[index])  # fmt: skip

    def kernel_args(self, order=None):
        """``(lo2 (M,), hi2 (M,), axis (3, M), cos_max (M,))`` for the numba kernels, in the
        landmark order ``order`` (None: as stored)."""
        idx = slice(None) if order is None else order
        lo2 = np.ascontiguousarray(self.min_distance[idx] ** 2)
        hi2 = np.ascontiguousarray(self.max_distance[idx] ** 2)
        axis = np.ascontiguousarray(self.axis[idx].T)
        cos_max = np.ascontiguousarray(np.cos(self.half_angle[idx]))
        cos_max[self.half_angle[idx] >= math.pi] = -np.inf  # every direction, whatever the rounding
        return lo2, hi2, axis, cos_max

    def mask(self, positions, landmarks):
        """(N, M) bool: landmark ``i`` counts from camera centre ``positions[q]``."""
        t = np.ascontiguousarray(positions, dtype=np.float64).reshape(-1, 3)
        lm = np.ascontiguousarray(np.asarray(landmarks, dtype=np.float64).reshape(-1, 3).T)
        if lm.shape[1] != self.n:
            raise ValueError(f"windows: {self.n} windows for {lm.shape[1]} landmarks")
        out = np.empty((t.shape[0], self.n), dtype=np.uint8)
        window_mask(t, lm, *self.kernel_args(), out)
        return out.view(bool)

    def arrays(self):
        """The arrays a saved field stores (``window_*``)."""
        return {"window_min_distance": self.min_distance, "window_max_distance": self.max_distance,
                "window_axis": self.axis, "window_half_angle": self.half_angle}  # fmt: skip


def check_windows(windows, n):
    """``windows`` (a :class:`LandmarkWindows` for ``n`` landmarks) or None, else ``ValueError`` naming ``windows``."""
    if windows is None:
        return None
    if not isinstance(windows, LandmarkWindows):
        raise ValueError(f"windows: expected a field.windows.LandmarkWindows or None, got {type(windows).__name__}")
    if windows.n != n:
        raise ValueError(f"windows: expected {n} windows (one per landmark), got {windows.n}")
    return windows
