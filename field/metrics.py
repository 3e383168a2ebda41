"""Metrics of 6x6 information matrices, and which field kernels answer them: a registry.

Each entry names a scalar summary of the information ``I`` (order ``[translation, rotation]``,
camera-centred unless a field or point cloud says ``perturbation="global"``). Higher is
better for every one. Units: translation rows are 1/m, rotation rows 1/rad (``sigma`` in rad).

- ``trace``: ``tr I``, mixes 1/m^2 (translation) and 1/rad^2 (rotation): every visible landmark
  adds ``2 / sigma^2`` of rotational information whatever its distance, so far landmarks count
  almost as much as near ones. Answered by a ``trace`` kernel (10 numbers per quadratic voxel).
- ``position_trace``: ``tr I_tt``, the translation block, 1/m^2 (``2 / (sigma^2 n^2)`` per
  landmark: near landmarks dominate). The same in both perturbations. Answered by a
  ``position_trace`` kernel (10 numbers per quadratic voxel).
- ``det``: ``det I`` (Gaussian elimination with partial pivoting; can be negative for the
  indefinite matrices a smooth visibility model with negative lobes produces), 1/(m^6 rad^6).
- ``logdet``: ``log det I`` if ``I`` is positive definite, else ``-inf`` (never NaN). A Cholesky
  pivot at or below ``SINGULAR_PIVOT_RTOL * max(diag I)`` counts as singular. The same in both
  perturbations (they differ by a congruence of determinant 1).
- ``min_eig``: the smallest eigenvalue (worst-constrained direction, mixed units), cyclic Jacobi.
- ``position_marginal``: ``tr S``, ``S = I_tt - I_tr I_rr^-1 I_rt`` the position information
  when the rotation is estimated too (the Schur complement), 1/m^2; 0 where ``I_rr`` is not
  positive definite.
- ``position_crb``: ``1 / tr(S^-1)``, the reciprocal of the Cramer-Rao bound on the mean squared
  position error (``tr S^-1 = tr (I^-1)_tt``, m^2), 1/m^2; 0 where ``S`` is singular.

The last two are invariant under a change of world frame in both perturbations (the position
marginal does not depend on how the rotation is parametrized).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kernels

__all__ = [
    "Metric",
    "METRICS",
    "KERNELS",
    "SCALAR_KERNELS",
    "PERTURBATIONS",
    "DEFAULT_PERTURBATION",
    "DEFAULT_METRIC",
    "get_metric",
    "metric_for_kernel",
    "kernel_for_metric",
    "check_perturbation",
    "metric_of_matrices",
    "global_to_centred",
]

#: Conventions of the per-landmark information: ``centred`` turns the camera about its own
#: centre (world-aligned axes; independent of where the world origin is), ``global`` about the
#: world origin (the paper's left perturbation ``Exp(xi) T_world_cam``; kept for reproducing it).
PERTURBATIONS = ("centred", "global")
DEFAULT_PERTURBATION = "centred"

#: The default objective metric of the planner, the scenarios and the examples: of every metric,
#: the one whose field values predict simulated localization best (``benchmarks/metric_validity.py``:
#: Spearman -0.90 to -0.96 with the median position error in every example scene); it has a
#: cheap 10-number kernel (``kernel="position_trace"``, also the scenarios' default kernel).
DEFAULT_METRIC = "position_trace"

#: Field kernels (what a voxel stores). A scalar kernel answers exactly one metric.
SCALAR_KERNELS = {"trace": "trace", "position_trace": "position_trace"}
KERNELS = (*SCALAR_KERNELS, "info")


@dataclass(frozen=True)
class Metric:
    """A registered metric.

    Attributes
    ----------
    name : str
    code : int
        Integer the numba kernels dispatch on.
    kernels : tuple of str
        The field kernels that answer it (``"info"`` answers every metric).
    unit : str
    nonnegative : bool
        Never negative for a non-negative visibility model (what the planner's ``inverse``
        shaping needs); ``logdet``, ``det`` and ``position_marginal`` can be.
    description : str
    """

    name: str
    code: int
    kernels: tuple
    unit: str
    nonnegative: bool
    description: str

    @property
    def needs_full_information(self):
        """True if no scalar kernel answers it (only an ``info`` field, or the point cloud)."""
        return not any(k in SCALAR_KERNELS for k in self.kernels)


#: Registry of metrics by name.
METRICS = {
    "trace": Metric("trace", kernels.METRIC_TRACE, ("trace", "info"), "1/m^2 + 1/rad^2", True,
                    "trace of the 6x6 information (sum of eigenvalues; rotation dominates)"),
    "position_trace": Metric("position_trace", kernels.METRIC_POSITION_TRACE, ("position_trace", "info"), "1/m^2",
                             True, "trace of the translation block"),
    "det": Metric("det", kernels.METRIC_DET, ("info",), "1/(m^6 rad^6)", False, "determinant of the information"),
    "logdet": Metric("logdet", kernels.METRIC_LOGDET, ("info",), "log(1/(m^6 rad^6))", False,
                     "log-determinant; -inf if not positive definite"),
    "min_eig": Metric("min_eig", kernels.METRIC_MIN_EIG, ("info",), "1/m^2 or 1/rad^2", True,
                      "smallest eigenvalue of the information"),
    "position_marginal": Metric("position_marginal", kernels.METRIC_POSITION_MARGINAL, ("info",), "1/m^2",
                                False, "trace of the position marginal (Schur complement) with the rotation unknown"),
    "position_crb": Metric("position_crb", kernels.METRIC_POSITION_CRB, ("info",), "1/m^2",
                           True, "reciprocal of the Cramer-Rao bound on the mean squared position error"),
}


def get_metric(name):
    """The registered :class:`Metric` called ``name``; ``ValueError`` naming ``metric`` if unknown."""
    try:
        return METRICS[name]
    except (KeyError, TypeError):
        raise ValueError(f"metric: unknown metric {name!r}; known: {sorted(METRICS)}") from None


def metric_for_kernel(name, kernel):
    """The :class:`Metric` ``name`` if a field with ``kernel`` answers it, else ``ValueError``.

    ``name=None`` is the kernel's own metric (``trace`` for an info field).
    """
    if name is None:
        name = SCALAR_KERNELS.get(kernel, "trace")
    m = get_metric(name)
    if kernel not in m.kernels:
        if m.needs_full_information:
            raise ValueError(f"metric: {name!r} needs the full information matrix; this field stores only the "
                             f"{kernel!r} kernel (build it with kernel='info')")
        raise ValueError(f"metric: {name!r} is not answered by this field's {kernel!r} kernel (it answers only "
                         f"{SCALAR_KERNELS[kernel]!r}); build it with kernel={m.kernels[0]!r} or 'info'")
    return m


def kernel_for_metric(name):
    """The cheapest field kernel that answers metric ``name``: its scalar kernel, else ``"info"``."""
    m = get_metric(name)
    return next((k for k in m.kernels if k in SCALAR_KERNELS), "info")


def check_perturbation(value, name="perturbation"):
    """``value`` if it is one of :data:`PERTURBATIONS`, else ``ValueError`` naming ``name``."""
    if not isinstance(value, str) or value not in PERTURBATIONS:
        raise ValueError(f"{name}: must be one of {PERTURBATIONS}, got {value!r}")
    return value


def global_to_centred(information, positions):
    """Centred information from the paper's global one: ``A^T I A``, ``A = [[I3, [t]x], [0, I3]]``.

    Parameters
    ----------
    information : (N, 6, 6) or (6, 6) float64, global perturbation, order ``[translation, rotation]``
    positions : (N, 3) or (3,) float64, camera positions ``t_world_cam``, m

    Returns
    -------
    information : (N, 6, 6) or (6, 6) float64, camera-centred
    """
    info = np.asarray(information, dtype=np.float64)
    t = np.asarray(positions, dtype=np.float64)
    single = info.ndim == 2
    info = info.reshape(-1, 6, 6)
    t = t.reshape(-1, 3)
    if t.shape[0] != info.shape[0]:
        raise ValueError(f"positions: expected {info.shape[0]} positions, got {t.shape[0]}")
    A = np.zeros((t.shape[0], 6, 6))
    A[:, :3, :3] = np.eye(3)
    A[:, 3:, 3:] = np.eye(3)
    A[:, 0, 4], A[:, 0, 5] = -t[:, 2], t[:, 1]
    A[:, 1, 3], A[:, 1, 5] = t[:, 2], -t[:, 0]
    A[:, 2, 3], A[:, 2, 4] = -t[:, 1], t[:, 0]
    out = np.einsum("nji,njk,nkl->nil", A, info, A)
    return out[0] if single else out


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
