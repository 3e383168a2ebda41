"""The Fisher information field: kernels on a voxel grid, queried in constant time.

A voxel at center ``c`` stores sums over all landmarks of the per-landmark information
(or its trace, or the trace of its translation block) times a basis of the bearing ``u``
(see :mod:`field.kernels`), each landmark taken relative to that voxel's centre, ``d = p - c``
(camera-centred information; the paper's global form is ``perturbation="global"``). A query at a
pose ``(t, R_world_cam)`` fetches the kernel at ``t`` (nearest voxel, or trilinear
interpolation of the 8 neighbouring voxels) and contracts it with coefficients that depend
only on the optical axis ``z = R_world_cam[:, 2]`` and the visibility model. The result equals
``sum_i v(z . u_i) I_i`` exactly at voxel centers.
"""

from __future__ import annotations

import json
import logging
import math
import os
import warnings
from dataclasses import dataclass

import numpy as np

from . import kernels
from ._k_build import NO_MASK
from .atomic import atomic_path
from .fileio import arrays_checksum, read_field_file
from .limits import check_field_size
from .metrics import DEFAULT_PERTURBATION, KERNELS, SCALAR_KERNELS, check_perturbation, metric_for_kernel
from .pair_blocks import masked_blocks
from .tolerances import LANDMARK_MATCH_TOL
from .validation import (
    OUTSIDE_POLICIES,
    apply_outside_policy,
    as_bounds,
    as_normals,
    as_points,
    as_poses,
    check_outside_policy,
    check_sigma,
    check_voxel_size,
    optional_range,
)
from .visibility import BASIS_QUADRATIC
from .windows import check_windows

__all__ = ["InformationField", "KernelSpec", "kernel_spec", "KERNELS", "INTERPOLATIONS", "OUTSIDE_POLICIES"]


@dataclass(frozen=True, eq=False)
class KernelSpec:
    """A field described to a numba kernel of another module: the kernel storage and one float64
    spec array (layout ``field.kernel_api.SPEC_*``). Built by :func:`kernel_spec` only.

    Attributes
    ----------
    data : (V, C) float64 or float32
        The kernel, C-contiguous (the info kernel flattened to ``(V, K * 21)``); a view of
        the field's storage, so it follows later ``add_landmarks`` / ``remove_landmarks``.
    spec : (SPEC_PARAMS + P + K,) float64, read-only
        Mode, basis, grid and metric header, the visibility's ``P`` query parameters, the
        gradient kernels' ``K`` coefficient scales (see :mod:`field.kernel_api`).
    n_coefficients : int
        ``K``, the scratch size the caller allocates for the query coefficients.
    mode : int
        ``kernel_api.POINT_TRACE_QUADRATIC`` / ``POINT_TRACE`` / ``POINT_INFO``.
    """

    data: np.ndarray
    spec: np.ndarray
    n_coefficients: int
    mode: int

    @property
    def kernel(self):
        """``data`` as ``(V, K, J)`` (``J = 1`` for a trace kernel, 21 for an info kernel): the
        view of the gradient kernels (``kernel_api.gradient_pose``)."""
        return self.data.reshape(self.data.shape[0], self.n_coefficients, int(self.spec[kernels.SPEC_J]))


log = logging.getLogger(__name__)

# KERNELS (what a voxel stores: "trace", "position_trace", "info") is defined in field.metrics.
#: Interpolation modes of a query.
INTERPOLATIONS = {"nearest": False, "trilinear": True}

#: Batches at least this large, on fields at least this large, are queried in voxel order
#: (a counting sort): the kernels then come from cache instead of memory. Results are the same.
SORT_MIN_BATCH = 16384
SORT_MIN_FIELD_BYTES = 8 * 2**20

_FORMAT = "fisher-information-field"
#: v2 records ``perturbation``; a v1 file (before it existed) holds the global form.
_FORMAT_VERSION = 2


class InformationField:
    """A voxel grid of Fisher information kernels.

    Build with :meth:`build` (or :meth:`load`); the constructor takes already computed parts.

    Attributes
    ----------
    lower : (3,) float64, m
        World position of the grid's lower corner.
    voxel_size : float, m
    shape : (3,) tuple of int
        Voxels along x, y, z. ``upper = lower + shape * voxel_size`` (the requested upper
        corner is rounded up to whole voxels).
    kernel : str
        ``"trace"``, ``"position_trace"`` or ``"info"`` (:data:`field.metrics.KERNELS`).
    perturbation : str
        ``"centred"`` (the camera turns about its own centre; the default) or ``"global"``
        (about the world origin, the paper's form).
    visibility : visibility model
        The smooth, separable model this field represents (owned by the field).
    sigma : float, rad
        Bearing noise standard deviation.
    min_range, max_range : float, m
        Landmarks outside this distance range from a voxel center add nothing there.
    landmarks : (M, 3) float64
        The landmarks summed into the kernels (world frame, m).
    occlusion : bool
        True when each voxel's kernel counts only the landmarks visible from its centre (built
        with an ``occluder``, see :meth:`build`). Recorded in saved fields.
    matchable : bool
        True when built with matchable ``windows`` (:meth:`build`). Recorded in saved fields (older files: False).
    """

    def __init__(self, lower, voxel_size, shape, kernel, visibility, sigma, min_range, max_range, data, landmarks,
                 normals=None, perturbation=DEFAULT_PERTURBATION, occlusion=False, matchable=False):
        self.perturbation = check_perturbation(perturbation)
        self.occlusion = bool(occlusion)
        self.matchable = bool(matchable)
        self.lower = np.asarray(lower, dtype=np.float64)
        self.voxel_size = float(voxel_size)
        self.shape = tuple(int(s) for s in shape)
        self.kernel = kernel
        self.visibility = visibility
        self.sigma = float(sigma)
        self.min_range = float(min_range)
        self.max_range = None if max_range is None or math.isinf(max_range) else float(max_range)
        self._data = data
        self._landmarks = np.ascontiguousarray(landmarks, dtype=np.float64).reshape(-1, 3)
        #: (M, 3) unit normals of the landmarks' surfaces (back-face culling), or None.
        self._normals = None if normals is None else np.ascontiguousarray(normals, dtype=np.float64).reshape(-1, 3)
        self._shape_arr = np.array(self.shape, dtype=np.int64)
        self._params = np.ascontiguousarray(visibility.query_params(), dtype=np.float64)
        self._kind = int(visibility.basis_kind)
        self._degree = int(visibility.degree)
        self._upper = self.lower + np.array(self.shape) * self.voxel_size
        #: True for the scalar (trace-type) kernels, one number per basis function.
        self._scalar = kernel in SCALAR_KERNELS

    # ------------------------------------------------------------------------------------------
    # construction
    # ------------------------------------------------------------------------------------------

    @classmethod
    def build(
        cls,
        landmarks,
        lower,
        upper,
        voxel_size,
        visibility,
        kernel="trace",
        sigma=1.0,
        min_range=0.0,
        max_range=None,
        dtype=np.float64,
        normals=None,
        perturbation=DEFAULT_PERTURBATION,
        occluder=None,
        windows=None,
    ):
        """Build a field over the box ``[lower, upper]``.

        Parameters
        ----------
        landmarks : (M, 3) float64
            Landmark positions, world frame, m. At least one.
        lower, upper : (3,) float64, m
            Corners of the box. ``upper`` is rounded up to a whole number of voxels.
        voxel_size : float, m (> 0)
        visibility : QuadraticVisibility or HarmonicVisibility
            The separable visibility model.
        kernel : {"trace", "position_trace", "info"}
            ``trace`` stores 10 numbers per voxel (quadratic; ``(L+1)^2`` harmonic) and answers
            only the ``trace`` metric; ``position_trace`` as many, for the trace of the
            translation block (metric ``position_trace``); ``info`` stores 210
            (``(L+1)^2 x 21``) and answers every metric.
        sigma : float, rad (> 0)
            Bearing noise standard deviation.
        min_range, max_range : float, m
            Distance range of landmarks that count (``max_range=None``: unlimited).
        dtype : numpy dtype, float64 or float32
            Storage precision. float32 halves memory; accumulation is always float64, and a
            float32 field agrees with the float64 one to about 1e-7 relative.
        normals : (M, 3) float64 or None
            Unit normals of the surfaces the landmarks lie on, pointing to the side they are
            seen from. Given, a landmark adds to a voxel only when it faces the voxel's center
            (``n . (c - p) > 0``): back-face culling, the part of occlusion a landmark's own
            surface causes, decided per voxel like the range. ``add_landmarks`` then needs
            normals too. None: every landmark counts from every side.
        perturbation : {"centred", "global"}
            ``centred`` (default): rotation about the camera centre, ``M = [-I3, [p - t]x]``; no
            metric depends on where the world origin is. ``global``: the paper's rotation about
            the world origin, ``M = [-I3, [p]x]`` (for reproducing it; ``trace`` and ``min_eig``
            then depend on the origin). Recorded in saved fields.
        occluder : callable or None
            Line of sight for occlusion in the build: ``occluder(centers, landmarks, pair_start,
            pair_idx) -> visible`` with ``centers`` (B, 3) voxel centres, ``landmarks`` (M', 3),
            and per centre ``b`` the landmarks ``landmarks[pair_idx[pair_start[b]:pair_start[b + 1]]]``
            that would add to it (in range, facing it with ``normals``); returns (P,) bool, whether
            each of those P pairs sees the other. A hidden landmark adds nothing to that voxel
            (decided at the voxel centre, like the range). Called on blocks of voxels holding at
            most ``field.limits.OCCLUSION_BLOCK_PAIRS`` pairs (more for a single voxel that alone
            has more). ``scenes.occlusion.Occlusion.occluder`` is the ray-cast one. The field
            then has ``occlusion=True`` and refuses ``add_landmarks`` / ``remove_landmarks``.
            None: every landmark counts (no occlusion).
        windows : field.windows.LandmarkWindows or None
            One per landmark: it adds to a voxel only when the voxel's centre lies in its window
            (decided at the centre like the range; with ``occluder`` too). The field then has
            ``matchable=True`` and refuses ``add_landmarks`` / ``remove_landmarks``; ``max_range``
            still bounds every landmark (``windows.reach``: the windows alone). None: no windows.
        """
        if occluder is not None and not callable(occluder):
            raise ValueError(f"occluder: expected a callable or None, got {type(occluder).__name__}")
        pts, nrm, lo, hi, vs, sig, rmin, rmax, dt, shape = check_build_args(
            landmarks, normals, lower, upper, voxel_size, visibility, kernel, sigma, min_range, max_range, dtype,
            perturbation,
        )  # fmt: skip
        n_voxels = int(np.prod(shape))
        n_basis = visibility.n_basis
        check_windows(windows, pts.shape[0])
        check_field_size(n_voxels, n_basis, kernel, dt.itemsize)  # bytes, before allocating
        data_shape = (n_voxels, n_basis) if kernel in SCALAR_KERNELS else (n_voxels, n_basis, 21)
        data = np.zeros(data_shape, dtype=np.float64)
        field = cls(lo, vs, tuple(shape), kernel, visibility, sig, rmin, rmax, data, np.empty((0, 3)),
                    None if nrm is None else np.empty((0, 3)), perturbation, occluder is not None,
                    windows is not None)  # fmt: skip
        field._accumulate(pts, +1.0, field.voxel_centers, nrm, occluder, windows)
        field._landmarks = pts.copy()
        field._normals = None if nrm is None else nrm.copy()
        if dt == np.float32:
            field._data = data.astype(np.float32)
        log.debug("built %s field %s with %d landmarks", kernel, field.shape, pts.shape[0])
        return field

    def _accumulate(self, points, sign, centers, normals=None, occluder=None, windows=None):
        lm, pp, buckets, nrm, order = _sorted_buckets(points, self.max_range, normals)
        cull = normals is not None
        data = self._data
        to32 = data.dtype == np.float32
        if to32:
            data = data.astype(np.float64)
        if occluder is None and windows is None:
            self._accumulate_block(data, centers, lm, pp, (*buckets, nrm, cull, *NO_MASK), sign)
        else:
            win = None if windows is None else windows.kernel_args(order)
            self._accumulate_occluded(data, centers, lm, pp, buckets, nrm, cull, sign, occluder, win)
        if to32:
            self._data[...] = data  # in place: queries made earlier see the update

    def _accumulate_occluded(self, data, centers, lm, pp, buckets, nrm, cull, sign, occluder, win=None):
        """:meth:`_accumulate` with the landmarks ``occluder`` hides from a voxel's centre, and
        those outside their matchable window ``win`` (``LandmarkWindows.kernel_args`` in the
        bucket order, or None), left out.

        Per block of voxels (at most ``OCCLUSION_BLOCK_PAIRS`` candidate pairs): the candidate
        pairs (landmarks in range, facing the voxel), their line of sight from ``occluder`` and
        their windows, the bucket ranges with the hidden landmarks cut out
        (:func:`field._k_build.mask_runs`), then the same accumulate kernel over those ranges.
        """
        rmin2 = self.min_range**2
        rmax2 = math.inf if self.max_range is None else self.max_range**2
        for b0, b1, c, masks in masked_blocks(centers, lm, rmin2, rmax2, buckets, nrm, cull, occluder, win):
            self._accumulate_block(data[b0:b1], c, lm, pp, (*buckets, nrm, cull, *masks, True), sign)

    def _accumulate_block(self, data, centers, lm, pp, buckets, sign):
        """The accumulate kernel of this field's kernel and basis on ``data`` ((V, ...) float64)
        at ``centers`` ((V, 3)); ``buckets`` the kernels' trailing bucket, culling and mask arguments."""
        inv_s2 = 1.0 / (self.sigma * self.sigma)
        rmin2 = self.min_range**2
        rmax2 = math.inf if self.max_range is None else self.max_range**2
        centred = self.perturbation == "centred"
        if self._scalar:
            if self.kernel == "position_trace":
                wkind = kernels.TRACE_POSITION
            else:
                wkind = kernels.TRACE_CENTRED if centred else kernels.TRACE_GLOBAL
            if self._kind == BASIS_QUADRATIC:
                kernels.accumulate_trace_quadratic(data, centers, lm, pp, sign, inv_s2, wkind, rmin2, rmax2, *buckets)
            else:
                kernels.accumulate_trace_generic(
                    data, centers, lm, pp, sign, inv_s2, wkind, rmin2, rmax2, self._kind, self._degree, *buckets
                )
        elif self._kind == BASIS_QUADRATIC:
            kernels.accumulate_info_quadratic(data, centers, lm, sign, inv_s2, centred, rmin2, rmax2, *buckets)
        else:
            kernels.accumulate_info(
                data, centers, lm, sign, inv_s2, centred, rmin2, rmax2, self._kind, self._degree, *buckets
            )

    def _refuse_if_occluded(self, what):
        if self.occlusion:
            raise ValueError(f"{what}: this field was built with occlusion (each voxel counts only the landmarks "
                             "visible from its centre); rebuild it with InformationField.build(..., occluder=...)")
        if self.matchable:
            raise ValueError(f"{what}: this field was built with matchable windows (each landmark counts only "
                             "inside its window); rebuild it with InformationField.build(..., windows=...)")

    def add_landmarks(self, points, normals=None):
        """Add landmarks: their terms are added to every voxel (within ``max_range``).

        Parameters
        ----------
        points : (K, 3) float64, world frame, m
        normals : (K, 3) float64 or None
            Required exactly when the field was built with normals (back-face culling).
        """
        self._refuse_if_occluded("add_landmarks")
        pts = as_points(points, "points")
        nrm = as_normals(normals, pts.shape[0])
        if (nrm is None) != (self._normals is None):
            raise ValueError("normals: " + ("this field culls back faces; give the new landmarks' normals"
                                            if nrm is None else "this field was built without normals"))  # fmt: skip
        self._accumulate(pts, +1.0, self.voxel_centers, nrm)
        self._landmarks = np.concatenate([self._landmarks, pts], axis=0)
        if nrm is not None:
            self._normals = np.concatenate([self._normals, nrm], axis=0)

    def remove_landmarks(self, points):
        """Remove landmarks previously added (matched within ``LANDMARK_MATCH_TOL`` m).

        Parameters
        ----------
        points : (K, 3) float64, world frame, m. Each must match a distinct stored landmark.
        """
        from scipy.spatial import cKDTree

        self._refuse_if_occluded("remove_landmarks")
        pts = as_points(points, "points")
        tree = cKDTree(self._landmarks)
        dist, idx = tree.query(pts, k=1, distance_upper_bound=LANDMARK_MATCH_TOL)
        missing = ~np.isfinite(dist)
        if missing.any():
            i = int(np.argmax(missing))
            raise ValueError(f"points[{i}]: {pts[i].tolist()} is not a landmark of this field")
        # Duplicates in the stored set: match each requested point to a distinct stored one.
        order = np.argsort(idx, kind="stable")
        chosen = idx.copy()
        if np.unique(idx).size != idx.size:
            groups = tree.query_ball_point(pts, r=LANDMARK_MATCH_TOL)
            used = set()
            for j in order:  # only on duplicate matches (rare)
                free = [g for g in sorted(groups[j]) if g not in used]
                if not free:
                    raise ValueError(f"points[{int(j)}]: {pts[j].tolist()} is removed more often than it was added")
                chosen[j] = free[0]
                used.add(free[0])
        self._accumulate(self._landmarks[chosen], -1.0, self.voxel_centers,
                         None if self._normals is None else self._normals[chosen])  # fmt: skip
        keep = np.ones(self._landmarks.shape[0], dtype=bool)
        keep[chosen] = False
        self._landmarks = self._landmarks[keep]
        if self._normals is not None:
            self._normals = self._normals[keep]

    # ------------------------------------------------------------------------------------------
    # geometry
    # ------------------------------------------------------------------------------------------

    @property
    def upper(self):
        """(3,) float64: the grid's upper corner, ``lower + shape * voxel_size`` (m)."""
        return self.lower + np.array(self.shape) * self.voxel_size

    @property
    def n_voxels(self):
        return int(np.prod(self.shape))

    @property
    def voxel_centers(self):
        """(V, 3) float64: voxel centers in the kernel's row order (x slowest, z fastest)."""
        axes = [self.lower[a] + (np.arange(self.shape[a]) + 0.5) * self.voxel_size for a in range(3)]
        X, Y, Z = np.meshgrid(*axes, indexing="ij")
        return np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)

    @property
    def landmarks(self):
        return self._landmarks.copy()

    @property
    def normals(self):
        """(M, 3) float64 landmark normals (back-face culling), or None."""
        return None if self._normals is None else self._normals.copy()

    @property
    def nbytes(self):
        """Bytes of kernel storage."""
        return int(self._data.nbytes)

    @property
    def numbers_per_voxel(self):
        return int(np.prod(self._data.shape[1:]))

    @property
    def dtype(self):
        return self._data.dtype

    @property
    def kernel_data(self):
        """Read-only view of the kernels: ``(V, K)`` (trace) or ``(V, K, 21)`` (info)."""
        view = self._data.view()
        view.flags.writeable = False
        return view

    # ------------------------------------------------------------------------------------------
    # queries
    # ------------------------------------------------------------------------------------------

    def _prepare(self, positions, rotations, interpolation, outside):
        if interpolation not in INTERPOLATIONS:
            raise ValueError(f"interpolation: must be one of {tuple(INTERPOLATIONS)}, got {interpolation!r}")
        check_outside_policy(outside)
        t, R, single, mask = as_poses(positions, rotations, box=(self.lower, self._upper))
        t, nan_mask = apply_outside_policy(t, single, mask, outside, self.lower, self._upper)
        return t, R, single, nan_mask

    def _order(self, t):
        """Voxel order for large batches of a large field (cache reuse), else none."""
        if t.shape[0] >= SORT_MIN_BATCH and self._data.nbytes >= SORT_MIN_FIELD_BYTES:
            return kernels.voxel_order(t, self.lower, self.voxel_size, self._shape_arr)
        return kernels.NO_ORDER

    def information(self, positions, rotations, interpolation="nearest", outside="raise"):
        """Approximated Fisher information at camera poses (info kernel only).

        Parameters
        ----------
        positions : (N, 3) or (3,) float64, world frame, m
        rotations : (N, 3, 3) or (3, 3) float64, ``R_world_cam``
        interpolation : {"nearest", "trilinear"}
        outside : {"raise", "nan", "clip"}
            Policy for positions outside ``[lower, upper]`` (see :data:`OUTSIDE_POLICIES`).

        Returns
        -------
        information : (N, 6, 6) or (6, 6) float64, order ``[translation, rotation]``
        """
        if self.kernel != "info":
            raise ValueError(f"kernel: information() needs an 'info' field; this field stores only {self.kernel!r}")
        t, R, single, nan_mask = self._prepare(positions, rotations, interpolation, outside)
        out = np.empty((t.shape[0], 6, 6))
        kernels.for_batch(kernels.query_info, t.shape[0])(
            self._data, self.lower, self.voxel_size, self._shape_arr, self._kind, self._degree,
            self._params, t, R, INTERPOLATIONS[interpolation], self._order(t), out,
        )  # fmt: skip
        if nan_mask is not None:
            out[nan_mask] = np.nan
        return out[0] if single else out

    def metric(self, positions, rotations, metric=None, interpolation="nearest", outside="raise"):
        """A metric of the approximated information at camera poses.

        Parameters
        ----------
        positions : (N, 3) or (3,) float64, world frame, m
        rotations : (N, 3, 3) or (3, 3) float64, ``R_world_cam``
        metric : str or None
            A name in :data:`field.metrics.METRICS`. A scalar field answers only its own metric
            (``trace`` or ``position_trace``); None: that metric (``trace`` for an info field).
        interpolation : {"nearest", "trilinear"}
        outside : {"raise", "nan", "clip"}

        Returns
        -------
        values : (N,) float64, or a float for a single pose
        """
        m = metric_for_kernel(metric, self.kernel)
        t, R, single, nan_mask = self._prepare(positions, rotations, interpolation, outside)
        out = np.empty(t.shape[0])
        trilinear = INTERPOLATIONS[interpolation]
        if self._scalar and self._kind == BASIS_QUADRATIC:
            kernels.for_batch(kernels.query_trace_quadratic, t.shape[0])(
                self._data, self.lower, self.voxel_size, self._shape_arr, self._params, t, R, trilinear, self._order(t), out
            )
        elif self._scalar:
            kernels.for_batch(kernels.query_trace, t.shape[0])(
                self._data, self.lower, self.voxel_size, self._shape_arr, self._kind, self._degree,
                self._params, t, R, trilinear, self._order(t), out,
            )  # fmt: skip
        else:
            kernels.for_batch(kernels.query_info_metric, t.shape[0])(
                self._data, self.lower, self.voxel_size, self._shape_arr, self._kind, self._degree,
                self._params, t, R, trilinear, m.code, self._order(t), out,
            )  # fmt: skip
        if nan_mask is not None:
            out[nan_mask] = np.nan
        return float(out[0]) if single else out

    def _check_query(self, metric, interpolation):
        m = metric_for_kernel(metric, self.kernel)
        if interpolation not in INTERPOLATIONS:
            raise ValueError(f"interpolation: must be one of {tuple(INTERPOLATIONS)}, got {interpolation!r}")
        return m, INTERPOLATIONS[interpolation]

    def point_query(self, metric=None, interpolation="trilinear"):
        """The field's metric query as plain arrays, for numba callers that fuse it into a loop:
        :func:`kernel_spec` of this field.

        :func:`field.kernel_api.points_metric` ``(query.data, query.spec, 0, P, Z, n, out)`` then
        evaluates the metric at the poses ``P[:n]`` (optical axes ``Z[:n]``) from inside a numba kernel
        (the planner's edge costs), with no Python call per pose. Same values as
        :meth:`unchecked_metric_function` (tested).

        Returns
        -------
        KernelSpec
        """
        return kernel_spec(self, metric, interpolation)

    def unchecked_metric_function(self, metric=None, interpolation="trilinear"):
        """A metric query without input validation, for trusted callers in hot loops.

        The planner's edge sampler produces its own poses (positions inside the planning box,
        rotations built from yaw or unit quaternions) and calls the field thousands of times a
        second; validating every call would cost more than the query itself. The returned
        function skips validation: the caller guarantees its inputs.

        Parameters
        ----------
        metric : str, interpolation : str
            Validated here, once.

        Returns
        -------
        fn : callable ``(positions (N, 3) float64 C-contiguous, R_world_cam (N, 3, 3) float64
            C-contiguous, orthonormal) -> (N,) float64``. Positions outside ``[lower, upper]``
            are clamped into the box (``outside="clip"`` semantics); nothing else is checked.
            Equal to :meth:`metric` with ``outside="clip"`` on valid input (tested).
        """
        m, tri = self._check_query(metric, interpolation)
        data, lower, vs, shape = self._data, self.lower, self.voxel_size, self._shape_arr
        params, kind, degree = self._params, self._kind, self._degree
        order = kernels.NO_ORDER
        if self._scalar and kind == BASIS_QUADRATIC:
            kern = kernels.query_trace_quadratic

            def call(k, t, R, out):
                k(data, lower, vs, shape, params, t, R, tri, order, out)
        elif self._scalar:
            kern = kernels.query_trace

            def call(k, t, R, out):
                k(data, lower, vs, shape, kind, degree, params, t, R, tri, order, out)
        else:
            kern = kernels.query_info_metric
            code = m.code

            def call(k, t, R, out):
                k(data, lower, vs, shape, kind, degree, params, t, R, tri, code, order, out)
        serial = kernels.for_batch(kern, 0)
        small = kernels.PARALLEL_MIN_BATCH

        def fn(positions, rotations):
            out = np.empty(positions.shape[0])
            call(serial if positions.shape[0] < small else kern, positions, rotations, out)
            return out

        return fn

    # ------------------------------------------------------------------------------------------
    # persistence
    # ------------------------------------------------------------------------------------------

    def save(self, path):
        """Write the field to ``path`` (``.npz``), atomically (temp file, then rename)."""
        path = os.fspath(path)
        meta = {
            "format": _FORMAT,
            "version": _FORMAT_VERSION,
            "lower": self.lower.tolist(),
            "voxel_size": self.voxel_size,
            "shape": list(self.shape),
            "kernel": self.kernel,
            "perturbation": self.perturbation,
            "visibility": self.visibility.to_dict(),
            "sigma": self.sigma,
            "min_range": self.min_range,
            "max_range": self.max_range,
            "occlusion": self.occlusion,
            "matchable": self.matchable,
        }
        arrays = {"data": self._data, "landmarks": self._landmarks}
        if self._normals is not None:
            arrays["normals"] = self._normals
        meta["checksum"] = {"algorithm": "sha256", "arrays": arrays_checksum(arrays)}
        with atomic_path(path, suffix=".npz") as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, meta=np.array(json.dumps(meta, allow_nan=False)), **arrays)

    @classmethod
    def load(cls, path):
        """Read a field written by :meth:`save`. Round-trips exactly.

        The file is untrusted: :func:`field.fileio.read_field_file` validates it completely
        (metadata, array shapes against the metadata, dtypes, checksum, finiteness) before
        any kernel sees it; anything wrong raises a ``ValueError`` naming the file. A v1 file
        (written before the camera-centred convention) holds the paper's global form: it loads
        as ``perturbation="global"`` with a warning.
        """
        parts = read_field_file(path, _FORMAT, (1, _FORMAT_VERSION))
        meta = parts["meta"]
        perturbation = meta["perturbation"]
        if perturbation is None:  # v1
            perturbation = "global"
            msg = (f"{os.fspath(path)}: a v1 field file (written before the camera-centred convention); its kernels "
                   "hold the paper's global perturbation and are loaded as perturbation='global' (trace and min_eig "
                   "then depend on the world origin); rebuild it for the centred form")
            warnings.warn(msg, UserWarning, stacklevel=2)
            log.warning("%s", msg)
        max_range = meta["max_range"]
        return cls(
            meta["lower"], meta["voxel_size"], meta["shape"], meta["kernel"], meta["visibility"], meta["sigma"],
            meta["min_range"], math.inf if max_range is None else max_range, parts["data"], parts["landmarks"],
            parts["normals"], perturbation, meta["occlusion"], meta["matchable"],
        )  # fmt: skip

    def __repr__(self):
        return (
            f"InformationField(kernel={self.kernel!r}, perturbation={self.perturbation!r}, occlusion={self.occlusion}, "
            f"matchable={self.matchable}, shape={self.shape}, "
            f"voxel_size={self.voxel_size}, "
            f"landmarks={self._landmarks.shape[0]}, visibility={self.visibility!r})"
        )


#: Buckets per landmark-bucket edge of ``max_range`` (cells of ``max_range / BUCKETS_PER_RANGE``).
BUCKETS_PER_RANGE = 2
#: Upper bound on the number of landmark buckets (coarser cells beyond it).
MAX_BUCKETS = 2_000_000


def kernel_spec(field, metric=None, interpolation="trilinear"):
    """The one builder of a :class:`KernelSpec`: ``field`` (an :class:`InformationField`, e.g. a
    :class:`field.TiledField`'s ``subfield()``) and its ``metric`` at ``interpolation``, for numba
    kernels of other modules (:mod:`field.kernel_api`).

    Parameters
    ----------
    field : InformationField
    metric : str or None
        A name in :data:`field.metrics.METRICS` that the field answers (None: the field's own).
    interpolation : {"nearest", "trilinear"}

    Returns
    -------
    KernelSpec
        Its ``spec`` filled slot by slot (``field.kernel_api.SPEC_*``).
    """
    if not isinstance(field, InformationField):
        raise ValueError(f"field: expected an InformationField (a TiledField's subfield()), got {type(field).__name__}")
    m, tri = field._check_query(metric, interpolation)
    data = field._data
    K = data.shape[1]
    if field._scalar:
        mode = kernels.POINT_TRACE_QUADRATIC if field._kind == BASIS_QUADRATIC else kernels.POINT_TRACE
        J = 1
    else:
        mode = kernels.POINT_INFO
        J = 21
        data = data.reshape(data.shape[0], K * 21)
    params = field._params
    scale = np.ones(K) if field._kind == BASIS_QUADRATIC else kernels.harmonic_scale(params, field._degree)
    header = np.zeros(kernels.SPEC_PARAMS)
    header[kernels.SPEC_MODE] = mode
    header[kernels.SPEC_KIND] = field._kind
    header[kernels.SPEC_L] = field._degree
    header[kernels.SPEC_K] = K
    header[kernels.SPEC_J] = J
    header[kernels.SPEC_LX : kernels.SPEC_LX + 3] = field.lower
    header[kernels.SPEC_UX : kernels.SPEC_UX + 3] = field.upper
    header[kernels.SPEC_VS] = field.voxel_size
    header[kernels.SPEC_NX : kernels.SPEC_NX + 3] = field.shape
    header[kernels.SPEC_TRI] = 1.0 if tri else 0.0
    header[kernels.SPEC_METRIC] = m.code
    header[kernels.SPEC_NPARAMS] = len(params)
    spec = np.concatenate([header, params, scale])
    spec.setflags(write=False)
    return KernelSpec(np.ascontiguousarray(data), spec, K, mode)


def landmark_buckets(points, max_range, normals=None):
    """Landmarks sorted into cubic buckets so a voxel visits only those that can be in range.

    Parameters
    ----------
    points : (M, 3) float64
    max_range : float or None, m. None: one bucket holding every landmark.
    normals : (M, 3) float64 or None
        Unit surface normals of the landmarks (sorted along), or None.

    Returns
    -------
    lm : (3, M) float64, sorted by bucket (SoA); pp : (M,) float64, ``|p|^2``;
    buckets : tuple ``(bstart (B+1,) int64, bdims (3,) int64, borigin (3,), bcell float, reach int)``
        for :func:`field.kernels.voxel_landmark_ranges`;
    nrm : (3, M) float64, the normals in the same order (zeros when ``normals`` is None).
    """
    return _sorted_buckets(points, max_range, normals)[:4]


def _sorted_buckets(points, max_range, normals=None):
    """:func:`landmark_buckets` and the sort ``order`` ((M,) int64: ``lm[:, j] = points[order[j]]``)."""
    pts = np.ascontiguousarray(points, dtype=np.float64)
    nrm_in = np.zeros_like(pts) if normals is None else np.ascontiguousarray(normals, dtype=np.float64)
    if max_range is None or not math.isfinite(max_range):
        lm = np.ascontiguousarray(pts.T)
        buckets = (np.array([0, pts.shape[0]], dtype=np.int64), np.ones(3, dtype=np.int64), np.zeros(3), math.inf, 0)
        order = np.arange(pts.shape[0], dtype=np.int64)
        return lm, np.einsum("ij,ij->j", lm, lm), buckets, np.ascontiguousarray(nrm_in.T), order
    reach = BUCKETS_PER_RANGE
    cell = float(max_range) / reach
    origin = pts.min(axis=0)
    extent = pts.max(axis=0) - origin
    dims = np.floor(extent / cell).astype(np.int64) + 1
    while int(np.prod(dims)) > MAX_BUCKETS:
        cell *= 2.0
        reach = max(1, int(math.ceil(max_range / cell)))
        dims = np.floor(extent / cell).astype(np.int64) + 1
    idx = np.minimum(np.floor((pts - origin) / cell).astype(np.int64), dims - 1)
    flat = (idx[:, 0] * dims[1] + idx[:, 1]) * dims[2] + idx[:, 2]
    order = np.argsort(flat, kind="stable")
    counts = np.bincount(flat, minlength=int(np.prod(dims)))
    bstart = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    lm = np.ascontiguousarray(pts[order].T)
    nrm = np.ascontiguousarray(nrm_in[order].T)
    return lm, np.einsum("ij,ij->j", lm, lm), (bstart, dims, origin, cell, int(reach)), nrm, order.astype(np.int64)


def check_build_args(landmarks, normals, lower, upper, voxel_size, visibility, kernel, sigma, min_range, max_range,
                     dtype, perturbation):
    """The validated arguments of a field build (dense or tiled), each ``ValueError`` naming its argument.

    Returns
    -------
    (points (M, 3), normals (M, 3) or None, lower (3,), upper (3,), voxel_size, sigma, min_range,
    max_range, dtype, shape (3,) int64): ``upper`` rounded up to whole voxels in ``shape``.
    """
    pts = as_points(landmarks, "landmarks")
    nrm = as_normals(normals, pts.shape[0])
    lo, hi = as_bounds(lower, upper)
    vs = check_voxel_size(voxel_size)
    if kernel not in KERNELS:
        raise ValueError(f"kernel: must be one of {KERNELS}, got {kernel!r}")
    check_perturbation(perturbation)
    _check_visibility(visibility)
    sig = check_sigma(sigma)
    rmin, rmax = optional_range(min_range, max_range)
    dt = np.dtype(dtype)
    if dt not in (np.dtype(np.float64), np.dtype(np.float32)):
        raise ValueError(f"dtype: must be float64 or float32, got {dt}")
    shape = np.maximum(np.ceil((hi - lo) / vs - 1e-9), 1).astype(np.int64)
    return pts, nrm, lo, hi, vs, sig, rmin, rmax, dt, shape


def _check_visibility(visibility):
    if not all(hasattr(visibility, a) for a in ("basis_kind", "query_params", "n_basis", "degree")):
        raise ValueError(
            f"visibility: must be a separable model (QuadraticVisibility or HarmonicVisibility), "
            f"got {type(visibility).__name__}; exact models (cone, pinhole) are for PointCloudInformation"
        )

