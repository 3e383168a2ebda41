"""Metrics of 6x6 information matrices: a registry.

Each entry names a scalar summary of the information ``I`` (order ``[translation, rotation]``):

- ``trace``: ``tr I``; the only metric a trace kernel answers.
- ``det``: ``det I`` (Gaussian elimination with partial pivoting; can be negative for the
  indefinite matrices a smooth visibility model with negative lobes produces).
- ``logdet``: ``log det I`` if ``I`` is positive definite, else ``-inf`` (never NaN). A Cholesky
  pivot at or below ``SINGULAR_PIVOT_RTOL * max(diag I)`` counts as singular.
- ``min_eig``: the smallest eigenvalue (worst-constrained direction), cyclic Jacobi.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kernels

__all__ = ["Metric", "METRICS", "get_metric", "metric_of_matrices"]


@dataclass(frozen=True)
class Metric:
    """A registered metric.

    Attributes
    ----------
    name : str
    code : int
        Integer the numba kernels dispatch on.
    needs_full_information : bool
        True if a trace kernel cannot answer it.
    description : str
    """

    name: str
    code: int
    needs_full_information: bool
    description: str


#: Registry of metrics by name.
METRICS = {
    "trace": Metric("trace", kernels.METRIC_TRACE, False, "trace of the information (sum of eigenvalues)"),
    "det": Metric("det", kernels.METRIC_DET, True, "determinant of the information"),
    "logdet": Metric("logdet", kernels.METRIC_LOGDET, True, "log-determinant; -inf if not positive definite"),
    "min_eig": Metric("min_eig", kernels.METRIC_MIN_EIG, True, "smallest eigenvalue of the information"),
}


def get_metric(name):
    """The registered :class:`Metric` called ``name``; ``ValueError`` naming ``metric`` if unknown."""
    try:
        return METRICS[name]
    except (KeyError, TypeError):
        raise ValueError(f"metric: unknown metric {name!r}; known: {sorted(METRICS)}") from None


def metric_of_matrices(matrices, metric="trace"):
    """A metric of symmetric information matrices.

    Parameters
    ----------
    matrices : (N, 6, 6) or (6, 6) float64
    metric : str
        A name in :data:`METRICS`.

    Returns
    -------
    values : (N,) float64, or a float for a single matrix
    """
    m = get_metric(metric)
    A = np.asarray(matrices, dtype=np.float64)
    single = A.ndim == 2
    A = np.ascontiguousarray(A.reshape(-1, 6, 6))
    if A.shape[1:] != (6, 6):
        raise ValueError(f"matrices: expected shape (N, 6, 6), got {np.shape(matrices)}")
    out = np.empty(A.shape[0])
    kernels.for_batch(kernels.matrices_metric, A.shape[0])(A, m.code, out)
    return float(out[0]) if single else out
