"""Metric backends with gradients for trajectory optimization (:mod:`planner.trajectory.optimize`):
``(positions (S, 3), R_world_cam (S, 3, 3)) -> (metric (S,), d_position (S, 3), d_yaw (S,))``
from the field's analytic gradients (:class:`field.gradients.field_metric_grad`, with the
field's kernel spec and yaw table for the one-call cost; :class:`BlockMetricGrad` for a tiled
store read block by block) or, for the exact point cloud, by central differences."""

from __future__ import annotations

import numpy as np

from field.gradients import field_metric_grad
from field.rotations import yaw_to_matrix

__all__ = ["field_metric_grad", "BlockMetricGrad", "metric_grad_of", "pointcloud_metric_grad", "PC_STEP_POSITION", "PC_STEP_YAW"]

_IDENTITY = np.eye(3)
#: Central-difference steps of :func:`pointcloud_metric_grad`: position (m), yaw (rad).
PC_STEP_POSITION, PC_STEP_YAW = 1e-4, 1e-4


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


class BlockMetricGrad:
    """``(positions (S, 3), R_world_cam (S, 3, 3)) -> (m (S,), d_position (S, 3), d_yaw (S,))`` of a
    field read block by block (:class:`scenes.tiled_box.TiledBox`, ``field.access: blocks``): its
    :meth:`gradient` (trilinear, positions clipped), as :func:`field_metric_grad` of the dense field.

    No ``kernel_spec``: the one-call cost is handed the metric and gradient (as the point cloud's),
    one batched block query per evaluation.
    """

    kernel_spec = None

    def __init__(self, fld, metric):
        self.fld = fld
        self.metric = metric

    def __call__(self, P, Rc):
        g = self.fld.gradient(P, Rc, metric=self.metric, interpolation="trilinear", outside="clip")
        return g.value, g.d_position, g.d_rotation[:, 2]


def metric_grad_of(fld, metric):
    """The optimizer's metric-and-gradient callable of a field: :class:`field_metric_grad` (a dense
    field), :class:`BlockMetricGrad` (a tiled store read block by block, ``fld.blocks``)."""
    return BlockMetricGrad(fld, metric) if getattr(fld, "blocks", False) else field_metric_grad(fld, metric)
