"""The exact baseline: visit every landmark at every pose and sum its information.

Cost grows linearly with the number of landmarks; that is what the field removes. The
implementation is as fast as we can make it (numba, parallel over poses, the cone test
without a square root, early rejection before the 21-number information is formed), because
it is the comparison, not a strawman.
"""

from __future__ import annotations

import math

import numpy as np

from . import kernels
from .metrics import DEFAULT_PERTURBATION, check_perturbation, get_metric
from .validation import as_normals, as_points, as_poses, check_sigma, optional_range
from .visibility import ConeVisibility, PinholeCamera
from .windows import check_windows

__all__ = ["PointCloudInformation"]


class PointCloudInformation:
    """Exact sums of per-landmark Fisher information.

    Parameters
    ----------
    landmarks : (M, 3) float64
        Landmark positions, world frame, m.
    sigma : float, rad
        Bearing noise standard deviation.
    normals : (M, 3) float64 or None
        Unit normals of the landmarks' surfaces. Given, a landmark counts at a pose only when
        it faces the camera (``n . (t - p) > 0``, back-face culling), as in a field built with
        the same normals.
    perturbation : {"centred", "global"}
        ``centred`` (default): the camera turns about its own centre, ``M = [-I3, [p - t]x]``;
        ``global``: about the world origin, ``M = [-I3, [p]x]`` (the paper's form).
    windows : field.windows.LandmarkWindows or None
        Matchable windows, one per landmark: given, a landmark counts at a pose only when the
        camera centre lies in its window, as in a field built with the same windows.
    """

    def __init__(self, landmarks, sigma=1.0, normals=None, perturbation=DEFAULT_PERTURBATION, windows=None):
        self.perturbation = check_perturbation(perturbation)
        self.landmarks = as_points(landmarks, "landmarks")
        self.sigma = check_sigma(sigma)
        self.normals = as_normals(normals, self.landmarks.shape[0])
        self.windows = check_windows(windows, self.landmarks.shape[0])
        # n . p per landmark: the back-face test n . (t - p) > 0 is then one matrix product
        self._pn = None if self.normals is None else np.einsum("ij,ij->i", self.landmarks, self.normals)
        self._lm = np.ascontiguousarray(self.landmarks.T)
        self._pp = np.einsum("ij,ij->j", self._lm, self._lm)

    def _visibility_args(self, visibility, min_range, max_range):
        """Kernel arguments ``(kind, params, poly, rmin2, rmax2)`` for a visibility model."""
        if isinstance(visibility, ConeVisibility):
            lo, hi = _merge_ranges(visibility, min_range, max_range)
            params = np.array([math.cos(visibility.half_fov)])
            return kernels.VIS_CONE, params, np.zeros(1), lo, hi
        if isinstance(visibility, PinholeCamera):
            lo, hi = _merge_ranges(visibility, min_range, max_range)
            v = visibility
            params = np.array([v.fx, v.fy, v.cx, v.cy, float(v.width), float(v.height)])
            return kernels.VIS_PINHOLE, params, np.zeros(1), lo, hi
        if hasattr(visibility, "power_coefficients"):
            lo, hi = optional_range(min_range, max_range)
            poly = np.ascontiguousarray(visibility.power_coefficients, dtype=np.float64)
            return kernels.VIS_SMOOTH, np.zeros(1), poly, lo, hi
        raise ValueError(
            "visibility: must be a QuadraticVisibility, HarmonicVisibility, ConeVisibility or "
            f"PinholeCamera, got {type(visibility).__name__}"
        )

    def _mask(self, visible_mask, t):
        """(N, M) uint8 mask of the landmarks that count at the poses ``t`` (occlusion given by
        the caller, back-face culling with :attr:`normals`, the :attr:`windows`), and whether there is one."""
        n = t.shape[0]
        if visible_mask is None and self.normals is None and self.windows is None:
            return np.zeros((1, 1), dtype=np.uint8), False
        mask = np.ones((n, self.landmarks.shape[0]), dtype=bool)
        if visible_mask is not None:
            vm = np.asarray(visible_mask)
            if vm.ndim == 1 and n == 1:
                vm = vm[None, :]
            if vm.shape != (n, self.landmarks.shape[0]):
                raise ValueError(f"visible_mask: expected shape ({n}, {self.landmarks.shape[0]}), got {vm.shape}")
            mask &= vm.astype(bool)
        if self.normals is not None:  # faces the camera: n . (t - p) > 0
            mask &= (t @ self.normals.T) - self._pn[None, :] > 0.0
        if self.windows is not None:
            mask &= self.windows.mask(t, self.landmarks)
        return np.ascontiguousarray(mask, dtype=np.uint8), True

    def information(self, positions, rotations, visibility, min_range=0.0, max_range=None, visible_mask=None):
        """Exact ``sum_i v_i I_i`` at camera poses.

        Parameters
        ----------
        positions : (N, 3) or (3,) float64, world frame, m
        rotations : (N, 3, 3) or (3, 3) float64, ``R_world_cam``
        visibility : QuadraticVisibility, HarmonicVisibility, ConeVisibility or PinholeCamera
            Smooth models weight each landmark by ``v(c)``; exact models by 0 or 1.
        min_range, max_range : float, m
            Distance range (smooth models). Exact models carry their own range; these further
            restrict it.
        visible_mask : (N, M) bool, optional
            Occlusion: ``visible_mask[q, i]`` False drops landmark ``i`` at pose ``q``.

        Returns
        -------
        information : (N, 6, 6) or (6, 6) float64, order ``[translation, rotation]``
        """
        t, R, single, _ = as_poses(positions, rotations)
        kind, params, poly, lo, hi = self._visibility_args(visibility, min_range, max_range)
        mask, use_mask = self._mask(visible_mask, t)
        packed = np.empty((t.shape[0], 21))
        inv_s2 = 1.0 / (self.sigma * self.sigma)
        kernels.for_batch(kernels.pointcloud_info, t.shape[0])(
            self._lm, t, R, inv_s2, self.perturbation == "centred", lo * lo, hi * hi, kind, params, poly, mask,
            use_mask, packed,
        )  # fmt: skip
        out = np.empty((t.shape[0], 6, 6))
        kernels.for_batch(kernels.unpack_many, t.shape[0])(packed, out)
        return out[0] if single else out

    def metric(self, positions, rotations, visibility, metric="trace", min_range=0.0, max_range=None,
               visible_mask=None):  # fmt: skip
        """A metric of the exact information (see :meth:`information` for the arguments).

        Returns
        -------
        values : (N,) float64, or a float for a single pose
        """
        m = get_metric(metric)
        t, R, single, _ = as_poses(positions, rotations)
        kind, params, poly, lo, hi = self._visibility_args(visibility, min_range, max_range)
        mask, use_mask = self._mask(visible_mask, t)
        inv_s2 = 1.0 / (self.sigma * self.sigma)
        out = np.empty(t.shape[0])
        centred = self.perturbation == "centred"
        if m.name in _TRACE_WEIGHTS:
            wkind = _TRACE_WEIGHTS[m.name][centred]
            kernels.for_batch(kernels.pointcloud_trace, t.shape[0])(
                self._lm, self._pp, t, R, inv_s2, wkind, lo * lo, hi * hi, kind, params, poly, mask, use_mask, out
            )
        else:
            packed = np.empty((t.shape[0], 21))
            kernels.for_batch(kernels.pointcloud_info, t.shape[0])(
                self._lm, t, R, inv_s2, centred, lo * lo, hi * hi, kind, params, poly, mask, use_mask, packed
            )
            kernels.for_batch(kernels.packed_metric_many, t.shape[0])(packed, m.code, out)
        return float(out[0]) if single else out


#: Metrics with a per-landmark scalar weight (no 6x6 needed): weight kind by ``centred``.
_TRACE_WEIGHTS = {
    "trace": {True: kernels.TRACE_CENTRED, False: kernels.TRACE_GLOBAL},
    "position_trace": {True: kernels.TRACE_POSITION, False: kernels.TRACE_POSITION},
}


def _merge_ranges(visibility, min_range, max_range):
    lo, hi = optional_range(min_range, max_range)
    vlo = visibility.min_range
    vhi = math.inf if visibility.max_range is None else visibility.max_range
    return max(lo, vlo), min(hi, vhi)
