"""The field's kernel interface: what a numba kernel in another package may use from ``field``.

A kernel outside ``field`` (the planner's edge costs, the trajectory optimizer's fused cost)
imports from this module only, never from ``field``'s private ``_k_*`` modules
(``tests/test_architecture.py`` refuses such imports). It gets:

**One description of a field**, :class:`KernelSpec` ``(data, spec, n_coefficients, mode)``,
built by one function, :func:`kernel_spec` (``InformationField.point_query`` calls it; for a
:class:`field.TiledField`, build it from a ``subfield()``). It validates the metric and the
interpolation; the kernels that read it check nothing. ``data`` is the field's kernel storage
``(V, C)`` (``KernelSpec.kernel`` the same as ``(V, K, J)``); ``spec`` one float64 array, read
through the layout constants below (a caller may append it to its own packed array and pass
the offset ``o``, as the planner's edge-cost config does):

========================================  =================================================
slot                                      content
========================================  =================================================
``spec[o + SPEC_MODE]``                   :func:`points_metric` mode (``POINT_*``)
``spec[o + SPEC_KIND]``                   basis kind: 0 quadratic, 1 spherical harmonics
``spec[o + SPEC_L]``                      the visibility's degree ``L``
``spec[o + SPEC_K]``                      ``K``, query coefficients per voxel
``spec[o + SPEC_J]``                      ``J``, numbers per coefficient (1 trace, 21 info)
``spec[o + SPEC_LX : o + SPEC_LX + 3]``   lower corner (m)
``spec[o + SPEC_UX : o + SPEC_UX + 3]``   upper corner (m)
``spec[o + SPEC_VS]``                     voxel size (m)
``spec[o + SPEC_NX : o + SPEC_NX + 3]``   shape ``nx, ny, nz``
``spec[o + SPEC_TRI]``                    1 trilinear, 0 nearest
``spec[o + SPEC_METRIC]``                 metric code (``field.metrics.METRICS[name].code``)
``spec[o + SPEC_NPARAMS]``                ``P``, the number of query parameters
``spec[o + SPEC_PARAMS :]``               ``P`` query parameters, then ``K`` coefficient scales
========================================  =================================================

:func:`spec_grid` and :func:`spec_basis` unpack it inside a kernel (inlined: no cost).

**The jitted helpers** a kernel may call (all ``cache=True``; calls between cached kernels of
different packages are safe under :mod:`field._numba_cache`'s policy, which ``import field``
sets up before any kernel is compiled):

- :func:`points_metric`: the field's metric at ``n`` poses (the batched queries' arithmetic);
  :func:`points_trace_quadratic`, :func:`points_trace`, :func:`points_info` the same for one
  mode each (a caller that knows the mode compiles only its path);
- :func:`gradient_pose` with :func:`gradient_scratch`: metric and analytic pose gradient at one
  pose (the arithmetic of :func:`field.field_gradient`); :func:`scalar_corner_sums` its scalar
  path's trilinear sums;
- :func:`trilinear_axis`, :func:`axis_weights`, :func:`corner_weight`: the grid's
  interpolation convention, one axis at a time (fraction, derivative, corner weights);
- :data:`FASTMATH`: the fast-math flags the field's kernels are compiled with.

The field's mathematics outside kernels lives in the public modules: the yaw table
(:func:`field.yaw_table.yaw_table`) and the metric-and-gradient evaluator of an optimizer
(:class:`field.gradients.field_metric_grad`).
"""

from __future__ import annotations

from ._k_common import FASTMATH
from ._k_gradient import axis_weights, corner_weight, gradient_pose, gradient_scratch, scalar_corner_sums
from ._k_query import (
    POINT_INFO,
    POINT_TRACE,
    POINT_TRACE_QUADRATIC,
    SPEC_J,
    SPEC_K,
    SPEC_KIND,
    SPEC_L,
    SPEC_LX,
    SPEC_METRIC,
    SPEC_MODE,
    SPEC_NPARAMS,
    SPEC_NX,
    SPEC_PARAMS,
    SPEC_TRI,
    SPEC_UX,
    SPEC_VS,
    points_info,
    points_metric,
    points_trace,
    points_trace_quadratic,
    spec_basis,
    spec_grid,
    trilinear_axis,
)
from .field import KernelSpec, kernel_spec

__all__ = [
    "KernelSpec", "kernel_spec",
    "SPEC_MODE", "SPEC_KIND", "SPEC_L", "SPEC_K", "SPEC_J", "SPEC_LX", "SPEC_UX", "SPEC_VS", "SPEC_NX", "SPEC_TRI",
    "SPEC_METRIC", "SPEC_NPARAMS", "SPEC_PARAMS", "spec_grid", "spec_basis",
    "POINT_TRACE_QUADRATIC", "POINT_TRACE", "POINT_INFO", "points_metric",
    "points_trace_quadratic", "points_trace", "points_info",
    "gradient_pose", "gradient_scratch", "scalar_corner_sums", "trilinear_axis", "axis_weights", "corner_weight",
    "FASTMATH",
]  # fmt: skip
