"""numba kernels of :mod:`field.gradients` and :mod:`field.bestview`: one import path.

The kernels live in :mod:`field._k_gradient` (weights, coefficient Jacobians, metric weights,
the gradient query) and :mod:`field._k_bestview` (best view and best yaw); this module
re-exports them and picks serial twins for small batches (:func:`for_batch`).
"""

from __future__ import annotations

from ._k_bestview import (  # noqa: F401  (re-exported)
    best_view_ascent,
    best_view_quadratic_trace,
    best_yaw_quadratic_trace,
    best_yaw_search,
    interpolate_kernel,
    objective,
    objective_grad,
    quadratic_form,
    sphere_ascent,
    sphere_quadratic_max,
    trace_moments,
)
from ._k_common import (  # noqa: F401  (re-exported)
    GRADIENT_PARALLEL_MIN_BATCH,
    PACK_COL,
    PACK_DIAG,
    PACK_ROW,
    SerialTwins,
)
from ._k_gradient import (  # noqa: F401  (re-exported)
    CHUNK,
    YAW_LEADING_COEFF_RTOL,
    YAW_NEWTON_MAX_STEP,
    axis_weights,
    coeffs_grad,
    corner_weight,
    gradient_query,
)
from ._k_metrics import (  # noqa: F401  (re-exported)
    METRIC_DET,
    METRIC_LOGDET,
    METRIC_MIN_EIG,
    METRIC_POSITION_CRB,
    METRIC_POSITION_MARGINAL,
    METRIC_POSITION_TRACE,
    METRIC_TRACE,
    PACK_MULT,
    jacobi_eigh,
    logdet_cholesky,
    metric_value,
    metric_value_weights,
    unpack,
)

#: Batches smaller than this run the serial twins (see :data:`field._k_common.GRADIENT_PARALLEL_MIN_BATCH`).
PARALLEL_MIN_BATCH = GRADIENT_PARALLEL_MIN_BATCH

_TWINS = SerialTwins(
    (gradient_query, best_view_ascent, best_view_quadratic_trace, best_yaw_quadratic_trace, best_yaw_search),
    PARALLEL_MIN_BATCH,
)
_SERIAL = _TWINS.serial


def for_batch(kernel, n):
    """``kernel`` for large batches, its serial twin below :data:`PARALLEL_MIN_BATCH`."""
    return _TWINS.for_batch(kernel, n)
