"""Analytic gradients of the field's metrics with respect to the camera pose (issue 7, part 3).

A query is ``F(I(t, z))`` with ``I(t, z) = sum_k c_k(z) kernel_k(t)``: the metric ``F``
(:data:`field.metrics.METRICS`) of the information interpolated at position ``t`` and
contracted with the visibility coefficients ``c(z)`` of the optical axis
``z = R_world_cam[:, 2]``. Everything is differentiated in closed form, in batched numba
kernels (:mod:`field._gradient_kernels`):

Position (world frame, per m)
    Trilinear interpolation is piecewise linear in each coordinate, so ``d/dt`` is the
    gradient of the trilinear interpolant of the cell that the query uses:

    - *Cell faces* (a coordinate exactly on a plane of voxel centers): the cell above is
      used (the query's ``floor`` convention), i.e. the one-sided derivative from the
      ``+`` side. The interpolant is continuous there but its gradient jumps.
    - *Border half-voxels* (between the box boundary and the outermost voxel centers, where
      the query clamps): the field is constant along that axis and its derivative is 0
      (also at the exact plane of the outermost centers).
    - ``interpolation="nearest"``: piecewise constant, ``d_position = 0`` (the jumps at voxel
      faces have no derivative).

Rotation (world frame, per rad)
    ``R' = Exp(phi) R`` with the position held: the camera turns about its own centre with
    world-aligned axes, the camera-centred convention of the information, so
    ``(d_position, d_rotation)`` is the gradient in ``xi = [dt, dphi]``; then
    ``dz = phi x z`` and ``dF = (dF/dz) . (phi x z) = phi . (z x dF/dz)``, so
    ``d_rotation = z x dF/dz`` (always orthogonal to ``z``: roll about the optical axis
    changes nothing). ``dF/dz`` uses ``dc/dz`` in closed form: by hand for the quadratic
    basis, by differentiating the spherical-harmonic recurrence (Legendre recurrence in
    ``z`` and ``(x + i y)^m``) for the harmonic basis.

Metrics (``dI`` the symmetric derivative of the information)
    ``trace``: ``tr dI``. ``logdet``: ``tr(I^-1 dI)``. ``det``: ``tr(adj(I) dI)`` (the
    adjugate from the eigendecomposition, ``adj I = sum_i prod_{m != i} lam_m v_i v_i^T``;
    valid for singular and indefinite ``I``). ``min_eig``: ``v^T dI v`` with ``v`` the unit
    eigenvector of the smallest eigenvalue: exact where that eigenvalue is simple; where it
    is repeated, ``min_eig`` is not differentiable and the result is the directional
    derivative for one (arbitrary) eigenvector of the repeated eigenvalue.
    ``position_trace``: ``tr dI_tt``; ``position_marginal`` and ``position_crb`` through the Schur
    complement (see :mod:`field._gradient_kernels`).
    Where ``logdet`` is ``-inf`` (not positive definite), or a position metric is 0 because
    its block is singular, the gradients are NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _gradient_kernels as gk
from ._k_bases import harmonic_scale
from .field import INTERPOLATIONS, kernel_spec
from .metrics import METRICS, metric_for_kernel
from .validation import apply_outside_policy, as_poses, check_outside_policy
from .visibility import BASIS_QUADRATIC
from .yaw_table import yaw_table

__all__ = ["Gradient", "field_gradient", "gradient_evaluator", "field_metric_grad", "GRADIENT_METRICS"]

#: Metrics with an analytic gradient (all of them), name -> kernel code, from the one registry
#: (in code order).
_METRIC_CODES = {m.name: m.code for m in sorted(METRICS.values(), key=lambda m: m.code)}
GRADIENT_METRICS = tuple(_METRIC_CODES)


@dataclass(frozen=True)
class Gradient:
    """A metric and its pose gradient, per pose.

    Attributes
    ----------
    value : (N,) float64 (a float for a single pose)
        The metric, as :meth:`InformationField.metric` returns it (to rounding).
    d_position : (N, 3) float64, world frame, metric units per m
        ``dF/dt`` (see the module docstring for cell faces, borders and ``nearest``).
    d_rotation : (N, 3) float64, world frame, metric units per rad
        ``dF/dphi`` at ``phi = 0`` for ``R' = Exp(phi) R_world_cam``; orthogonal to the
        optical axis.
    """

    value: np.ndarray
    d_position: np.ndarray
    d_rotation: np.ndarray


# ----------------------------------------------------------------------------------------------
# shared with field.bestview
# ----------------------------------------------------------------------------------------------


def field_arrays(field):
    """The field's kernel as (V, K, J) plus the grid and basis arguments of the kernels."""
    data = field.kernel_data
    kernel = data.reshape(data.shape[0], data.shape[1], 1) if data.ndim == 2 else data
    vis = field.visibility
    params = np.ascontiguousarray(vis.query_params(), dtype=np.float64)
    kind = int(vis.basis_kind)
    L = int(vis.degree)
    scale = np.ones(kernel.shape[1]) if kind == BASIS_QUADRATIC else harmonic_scale(params, L)
    lower = np.ascontiguousarray(field.lower, dtype=np.float64)
    shape = np.array(field.shape, dtype=np.int64)
    return kernel, lower, float(field.voxel_size), shape, kind, L, params, scale


def metric_code(field, metric):
    m = metric_for_kernel(metric, field.kernel)  # ValueError naming `metric` if unknown or unanswered
    if m.name not in _METRIC_CODES:
        raise ValueError(f"metric: {metric!r} has no analytic gradient; supported: {GRADIENT_METRICS}")
    return _METRIC_CODES[m.name]


def check_interpolation(interpolation):
    if interpolation not in INTERPOLATIONS:
        raise ValueError(f"interpolation: must be one of {tuple(INTERPOLATIONS)}, got {interpolation!r}")
    return INTERPOLATIONS[interpolation]


def check_field(field):
    if not all(hasattr(field, a) for a in ("kernel_data", "visibility", "lower", "voxel_size", "shape", "kernel")):
        raise ValueError(f"field: expected an InformationField, got {type(field).__name__}")


def apply_outside(field, t, single, mask, outside):
    """Outside policy on validated positions: returns (positions, nan_mask or None)."""
    lo = np.asarray(field.lower, dtype=np.float64)
    hi = np.asarray(field.upper, dtype=np.float64)
    return apply_outside_policy(t, single, mask, outside, lo, hi)


# ----------------------------------------------------------------------------------------------
# public
# ----------------------------------------------------------------------------------------------


def field_gradient(field, positions, rotations, metric=None, interpolation="trilinear", outside="raise"):
    """A metric of the field and its analytic gradient with respect to the camera pose.

    Parameters
    ----------
    field : InformationField
    positions : (N, 3) or (3,) float64, world frame, m
    rotations : (N, 3, 3) or (3, 3) float64, ``R_world_cam``
    metric : str or None
        A name in :data:`field.metrics.METRICS` that the field answers (None: the field's own).
        A trace field answers only ``trace``.
    interpolation : {"trilinear", "nearest"}
        Must match the interpolation of the queries being differentiated. ``nearest`` gives
        ``d_position = 0``.
    outside : {"raise", "nan", "clip"}
        As :meth:`InformationField.metric`. ``clip``: the position is clipped into the box,
        where the field is constant along the clipped axes (their derivative is 0).

    Returns
    -------
    Gradient
        ``value (N,)``, ``d_position (N, 3)``, ``d_rotation (N, 3)`` (unbatched for a single
        pose). See the module docstring for the conventions.
    """
    return gradient_evaluator(field, metric, interpolation, outside)(positions, rotations)


def gradient_evaluator(field, metric=None, interpolation="trilinear", outside="raise"):
    """:func:`field_gradient` with the field's arrays and the arguments prepared once.

    Returns ``fn(positions, rotations) -> Gradient`` (validated per call as
    :func:`field_gradient`). For many small batches of one field, e.g. an optimizer's cost
    (:func:`planner.optimize_trajectory`). The evaluator keeps the kernel arrays of the
    moment it was made: make a new one after ``add_landmarks`` / ``remove_landmarks``.
    """
    check_field(field)
    code = metric_code(field, metric)
    trilinear = check_interpolation(interpolation)
    check_outside_policy(outside)
    box = (np.asarray(field.lower, dtype=np.float64), np.asarray(field.upper, dtype=np.float64))
    arrays = field_arrays(field)

    def evaluate(positions, rotations):
        t, R, single, mask = as_poses(positions, rotations, box=box)
        t, nan_mask = apply_outside_policy(t, single, mask, outside, box[0], box[1])
        n = t.shape[0]
        value = np.empty(n)
        d_position = np.empty((n, 3))
        d_rotation = np.empty((n, 3))
        gk.for_batch(gk.gradient_query, n)(*arrays, t, R, trilinear, code, value, d_position, d_rotation)
        if nan_mask is not None:
            value[nan_mask] = np.nan
            d_position[nan_mask] = np.nan
            d_rotation[nan_mask] = np.nan
        if single:
            return Gradient(float(value[0]), d_position[0], d_rotation[0])
        return Gradient(value, d_position, d_rotation)

    return evaluate


class field_metric_grad:
    """``(positions (S, 3), R_world_cam (S, 3, 3)) -> (m (S,), d_position (S, 3), d_yaw (S,))``:
    the metric and its gradient for an optimizer over positions and the body yaw, from
    :func:`gradient_evaluator` (a yaw about world z: ``d_yaw = d_rotation[:, 2]``; positions
    outside the field clipped).

    ``kernel_spec``: the field's :class:`field.kernel_api.KernelSpec` (the same metric,
    trilinear) for the one-call cost of a numba caller (the trajectory optimizer's
    ``fused_cost``), which queries the field with the same clipping.
    """

    def __init__(self, fld, metric):
        self._evaluate = gradient_evaluator(fld, metric, outside="clip")
        self.kernel_spec = kernel_spec(fld, metric, "trilinear")
        self._yaw_tables = {}

    def __call__(self, P, Rc):
        g = self._evaluate(P, Rc)
        return g.value, g.d_position, g.d_rotation[:, 2]

    def yaw_table(self, axis_body):
        """:func:`field.yaw_table.yaw_table` of the field for the optical axis ``axis_body``
        (body frame), cached per axis: ``(table (V, 2 D + 1, 1), D)``, None for an info kernel."""
        key = tuple(np.asarray(axis_body, dtype=np.float64).tolist())
        if key not in self._yaw_tables:
            self._yaw_tables[key] = yaw_table(self.kernel_spec, axis_body)
        return self._yaw_tables[key]


def axis_gradient(d_rotation, rotations):
    """Tangential gradient with respect to the optical axis from a rotation gradient.

    ``dF/dz`` projected onto the tangent plane at ``z`` equals ``d_rotation x z``.

    Parameters
    ----------
    d_rotation : (N, 3) float64
    rotations : (N, 3, 3) float64, ``R_world_cam``

    Returns
    -------
    (N, 3) float64, orthogonal to ``z``.
    """
    R = np.asarray(rotations, dtype=np.float64)
    return np.cross(np.asarray(d_rotation, dtype=np.float64), R[..., :, 2])
