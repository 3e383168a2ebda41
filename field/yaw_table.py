"""The yaw table of a scalar field: per voxel the metric as a trigonometric polynomial of the body yaw.

A camera on a level body at yaw ``psi`` looks along ``z(psi) = Rz(psi) axis_body``
(``axis_body = R_body_cam[:, 2]``). The query coefficients ``c_k(z(psi))`` of the quadratic
basis are trigonometric polynomials of degree ``D = 2`` in ``psi``, those of the harmonic basis
of degree ``D = L`` (each harmonic is a polynomial of degree <= L in z, and x, y are of degree 1
in cos, sin psi). So per voxel a scalar kernel's metric is exactly
``sum_j table[v, j] phi_j(psi)``, ``phi = (1, cos psi, sin psi, ..., cos D psi, sin D psi)``:
``2 D + 1`` numbers instead of the ``K`` coefficients (5 instead of 10 for the quadratic basis,
13 instead of 49 at harmonic degree 6). The trajectory optimizer's fused cost reads it.
"""

from __future__ import annotations

import math

import numpy as np

from ._k_gradient import coeffs_grad
from ._k_query import SPEC_KIND, SPEC_L, SPEC_NPARAMS, SPEC_PARAMS
from .visibility import BASIS_QUADRATIC

__all__ = ["yaw_table"]


def yaw_table(kernel_spec, axis_body):
    """``(table (V, 2 D + 1, 1) float64, D)`` of a scalar kernel, None for an info kernel.

    Parameters
    ----------
    kernel_spec : :class:`field.kernel_api.KernelSpec` of the field (its kernel, basis and
        visibility parameters are read)
    axis_body : (3,) float, the camera's optical axis in the body frame (``R_body_cam[:, 2]``)

    The coefficients are evaluated at ``2 D + 1`` equally spaced yaws and solved against
    ``phi`` there (exact: the coefficients are trigonometric polynomials of degree ``D``).
    A few ms; callers cache it per axis.
    """
    kernel = kernel_spec.kernel
    if kernel.shape[2] != 1:
        return None
    spec = kernel_spec.spec
    kind = int(spec[SPEC_KIND])
    L = int(spec[SPEC_L])
    K = kernel.shape[1]
    p1 = SPEC_PARAMS + int(spec[SPEC_NPARAMS])
    params = np.array(spec[SPEC_PARAMS:p1])
    scale = np.array(spec[p1 : p1 + K])
    b = np.asarray(axis_body, dtype=np.float64)
    D = 2 if kind == BASIS_QUADRATIC else L
    M = 2 * D + 1
    psi = 2.0 * math.pi * np.arange(M) / M
    A = np.empty((M, K))
    c, dc = np.empty(K), np.empty((3, K))
    for j, t in enumerate(psi):  # 2 D + 1 coefficient evaluations
        coeffs_grad(kind, L, params, scale, math.cos(t) * b[0] - math.sin(t) * b[1],
                    math.sin(t) * b[0] + math.cos(t) * b[1], b[2], c, dc)  # fmt: skip
        A[j] = c
    Phi = np.ones((M, M))
    for d in range(1, D + 1):
        Phi[:, 2 * d - 1], Phi[:, 2 * d] = np.cos(d * psi), np.sin(d * psi)
    T = np.linalg.solve(Phi, A)  # (M, K): phi-coefficients of each c_k
    table = np.ascontiguousarray((kernel[:, :, 0] @ T.T)[:, :, None], dtype=np.float64)
    return table, D
