"""Metric backends with gradients for trajectory optimization (:mod:`planner.trajectory.optimize`):
``(positions (S, 3), R_world_cam (S, 3, 3)) -> (metric (S,), d_position (S, 3), d_yaw (S,))``
from the field's analytic gradients or, for the exact point cloud, by central differences."""

from __future__ import annotations

import math

import numpy as np

from field.rotations import yaw_to_matrix
from field.visibility import BASIS_QUADRATIC

__all__ = ["field_metric_grad", "pointcloud_metric_grad", "PC_STEP_POSITION", "PC_STEP_YAW"]

_IDENTITY = np.eye(3)
#: Central-difference steps of :func:`pointcloud_metric_grad`: position (m), yaw (rad).
PC_STEP_POSITION, PC_STEP_YAW = 1e-4, 1e-4


# ----------------------------------------------------------------------------------------------
# metric backends with gradients
# ----------------------------------------------------------------------------------------------
class field_metric_grad:
    """``(positions, R_world_cam) -> (m, d_position, d_yaw)`` from :func:`field.gradient_evaluator`
    (a yaw about world z: ``d_yaw = d_rotation[:, 2]``; positions outside the field clipped).

    ``fused_arrays``: the field's arrays for :func:`planner.trajectory._cost_kernels.fused_cost`, the one-call
    cost that :class:`TrajectoryCost` uses with this backend (same metric, same clipping).
    """

    def __init__(self, fld, metric):
        from field import gradient_evaluator
        from field.gradients import field_arrays, metric_code

        self._evaluate = gradient_evaluator(fld, metric, outside="clip")
        kernel, lower, vs, shape, kind, L, params, scale = field_arrays(fld)
        self.fused_arrays = dict(
            kernel=np.ascontiguousarray(kernel), lower=lower,
            upper=np.asarray(fld.upper, dtype=np.float64), voxel_size=vs, shape=shape, kind=kind, degree=L,
            params=params, scale=np.ascontiguousarray(scale, dtype=np.float64), trilinear=1,
            metric=metric_code(fld, metric),
        )  # fmt: skip
        self._yaw_tables = {}

    def __call__(self, P, Rc):
        g = self._evaluate(P, Rc)
        return g.value, g.d_position, g.d_rotation[:, 2]

    def yaw_table(self, axis_body):
        """``(table (V, 2 D + 1, 1) float64, D)`` for a scalar kernel, None otherwise.

        With the optical axis ``z(yaw) = Rz(yaw) axis_body`` (``axis_body = R_body_cam[:, 2]``),
        the query coefficients ``c_k(z(yaw))`` are trigonometric polynomials of degree
        ``D <= 2`` (quadratic basis) or ``D <= L`` (harmonic degree L: each harmonic is a
        polynomial of degree <= L in z, and x, y are of degree 1 in cos, sin yaw). So per voxel
        the metric is ``sum_j table[v, j] phi_j(yaw)``, ``phi = (1, cos yaw, sin yaw, ...,
        cos D yaw, sin D yaw)``, exactly: the coefficients at ``2 D + 1`` equally spaced yaws,
        solved against ``phi`` there. Built once per axis (a few ms) and cached.
        """
        from field._k_gradient import coeffs_grad

        a = self.fused_arrays
        kernel = a["kernel"]
        if kernel.shape[2] != 1:
            return None
        b = np.asarray(axis_body, dtype=np.float64)
        key = tuple(b.tolist())
        if key not in self._yaw_tables:
            D = 2 if a["kind"] == BASIS_QUADRATIC else int(a["degree"])
            M = 2 * D + 1
            K = kernel.shape[1]
            psi = 2.0 * math.pi * np.arange(M) / M
            A = np.empty((M, K))
            c, dc = np.empty(K), np.empty((3, K))
            for j, t in enumerate(psi):  # 2 D + 1 coefficient evaluations
                coeffs_grad(a["kind"], a["degree"], a["params"], a["scale"], math.cos(t) * b[0] - math.sin(t) * b[1],
                            math.sin(t) * b[0] + math.cos(t) * b[1], b[2], c, dc)  # fmt: skip
                A[j] = c
            Phi = np.ones((M, M))
            for d in range(1, D + 1):
                Phi[:, 2 * d - 1], Phi[:, 2 * d] = np.cos(d * psi), np.sin(d * psi)
            T = np.linalg.solve(Phi, A)  # (M, K): phi-coefficients of each c_k
            table = np.ascontiguousarray((kernel[:, :, 0] @ T.T)[:, :, None], dtype=np.float64)
            self._yaw_tables[key] = (table, D)
        return self._yaw_tables[key]


def pointcloud_metric_grad(metric_fn, R_body_cam):
    """The same from an exact metric ``metric_fn(positions, R_world_cam)`` by central finite
    differences (one batched call of 9 S poses: the samples, +-x, +-y, +-z, +-yaw)."""
    hp, hy = PC_STEP_POSITION, PC_STEP_YAW

    def fn(P, Rc):
        S = len(P)
        Ps = [P]
        Rs = [Rc]
        for a in range(3):
            for s in (1.0, -1.0):
                Q = P.copy()
                Q[:, a] += s * hp
                Ps.append(Q)
                Rs.append(Rc)
        for s in (1.0, -1.0):
            Ps.append(P)
            Rs.append(yaw_to_matrix(np.full(S, s * hy), _IDENTITY) @ Rc)  # Exp(s h e_z) R
        m = np.asarray(metric_fn(np.concatenate(Ps), np.concatenate(Rs)), dtype=np.float64).reshape(9, S)
        dp = np.stack([(m[1 + 2 * a] - m[2 + 2 * a]) / (2 * hp) for a in range(3)], axis=1)
        dyaw = (m[7] - m[8]) / (2 * hy)
        return m[0], dp, dyaw

    return fn
