"""Memory and work budget of a trajectory optimization (:func:`planner.trajectory.optimize.optimize_trajectory`):
the control points, cost samples, reported samples and densely checked poses that the
``trajectory.control_spacing``, ``sample_spacing`` and ``check_spacing`` imply along a length,
their estimated bytes, and the refusal naming the key before anything of that size is allocated
(the limits are in :mod:`planner.limits`)."""

from __future__ import annotations

import math

from ..limits import (
    MAX_TRAJECTORY_BYTES,
    MAX_TRAJECTORY_CONTROL_POINTS,
    MAX_TRAJECTORY_COST_SAMPLES,
    MAX_TRAJECTORY_SAMPLES,
)

__all__ = ["trajectory_budget", "check_trajectory_budget"]

#: Bytes per control point squared: the initial fit's dense ``(4 n, n)`` float64 basis (32 n^2),
#: the copy LAPACK's least squares makes of it (32 n^2) and its workspace (up to another 32 n^2).
FIT_BYTES_PER_N2 = 3 * 32
#: Fine parametrization points per control point (``_fine_u``: 40 per spline segment).
FINE_PER_CONTROL_POINT = 40
#: Bytes per fine point: the spline's parameters and segment indices (u, floor, int64 segment,
#: local t, first column: 5 x 8), its (., 4) int64 columns (32), the (., 4) float64 weights of
#: three derivative orders with their ``_basis`` temporaries (3 x 80) and their sparse CSR
#: matrices with the COO triplets they are built from (3 x ~200: 4 float64 values, 4 int64 rows
#: and columns, int32 indices, sorting scratch), the (., 3) positions and arclengths (40).
FINE_BYTES = 5 * 8 + 32 + 3 * 80 + 3 * 200 + 40
#: Bytes per cost sample (``trajectory.sample_spacing`` of the initial guess): the cost spline
#: (parameters, indices, columns: 72), the float64 weights of the derivative orders the fused
#: cost packs (3 x 32 plus temporaries: 160), the poses of a cost call ((., 4) spline values,
#: two (., 3, 3) rotations: 176), the metric, its gradient and the terms' per-sample values (~192).
COST_SAMPLE_BYTES = 72 + 160 + 176 + 192
#: Bytes per reported sample (``trajectory.sample_spacing`` of the optimized trajectory): the
#: spline at those parameters (72 plus weights and temporaries: 112), positions and the body and
#: camera rotations (24 + 72 + 72), the field query's validated copies of the poses (96) and the
#: metric, times, arclength temporaries (5 x 8), the result's arrays (184).
SAMPLE_BYTES = 72 + 112 + 168 + 96 + 40 + 184
#: Bytes per densely checked pose (``trajectory.check_spacing``): the spline (72 plus 112), the
#: (., 4) spline values (32), the body and camera rotations (144), the collision checker's
#: per-pose arrays (~150).
CHECK_BYTES = 72 + 112 + 32 + 144 + 152


def _spacing_count(length, spacing):
    """``ceil(length / spacing) + 1`` (an int, however large; no allocation)."""
    return int(math.ceil(max(float(length), 0.0) / float(spacing))) + 1


def _check_count(key, spacing, length, what, count, unit, limit, per_item):
    """Refuse ``count`` items of ``per_item`` bytes implied by ``key = spacing`` (m) along
    ``length`` m of ``what`` when over ``limit`` items or ``MAX_TRAJECTORY_BYTES``."""
    from field.limits import format_bytes

    nbytes = count * per_item
    if count > limit or nbytes > MAX_TRAJECTORY_BYTES:
        raise ValueError(f"{key}: {spacing:g} m along the {length:.4g} m {what} gives {count} {unit} "
                         f"(about {format_bytes(nbytes)}), more than the limits {limit} {unit} and "
                         f"{format_bytes(MAX_TRAJECTORY_BYTES)}; choose a larger {key}")  # fmt: skip


def trajectory_budget(length, spec):
    """Counts and estimated working bytes that a trajectory ``spec`` implies along ``length`` m.

    Parameters
    ----------
    length : float, m: the initial guess's arclength (the optimized trajectory's for the reported
        samples and the dense check)
    spec : planner.trajectory.options.TrajectoryOptions

    Returns
    -------
    dict: ``control_points`` n, ``cost_samples``, ``samples`` (reported), ``checked_poses`` (ints)
    and the bytes ``fit_bytes``, ``cost_bytes``, ``sample_bytes``, ``check_bytes``, ``bytes`` (their
    sum: an upper bound of the optimization's peak, tested against tracemalloc's measure).
    Computed from the counts alone (no allocation, any spacing).
    """
    n = max(7, int(math.ceil(max(float(length), 0.0) / float(spec.control_spacing))) + 3)
    n_samples = max(2 * (n - 3), int(math.ceil(max(float(length), 0.0) / float(spec.sample_spacing)))) + 1
    samples = _spacing_count(length, spec.sample_spacing)
    checks = _spacing_count(length, spec.check_spacing)
    fine = FINE_PER_CONTROL_POINT * (n - 3) + 1
    out = {"control_points": n, "cost_samples": n_samples, "samples": samples, "checked_poses": checks,
           "fit_bytes": FIT_BYTES_PER_N2 * n * n + FINE_BYTES * fine, "cost_bytes": COST_SAMPLE_BYTES * n_samples,
           "sample_bytes": SAMPLE_BYTES * samples, "check_bytes": CHECK_BYTES * checks}  # fmt: skip
    out["bytes"] = out["fit_bytes"] + out["cost_bytes"] + out["sample_bytes"] + out["check_bytes"]
    return out


def check_trajectory_budget(length, spec, what="initial guess"):
    """Refuse (``ValueError`` naming the ``trajectory.*`` key, the count and the estimated bytes
    against the limits of :mod:`planner.limits`) a spec whose spacings ask for too many control
    points, cost samples, reported samples or checked poses along ``length`` m of ``what``, or
    more than ``MAX_TRAJECTORY_BYTES`` for one of them. Returns :func:`trajectory_budget`'s dict
    (the count limits keep its total under ``MAX_TRAJECTORY_BYTES``: a test)."""
    b = trajectory_budget(length, spec)
    for key, count, unit, limit, nbytes in (
        ("control_spacing", b["control_points"], "control points", MAX_TRAJECTORY_CONTROL_POINTS, b["fit_bytes"]),
        ("sample_spacing", b["cost_samples"], "cost samples", MAX_TRAJECTORY_COST_SAMPLES, b["cost_bytes"]),
        ("sample_spacing", b["samples"], "samples", MAX_TRAJECTORY_SAMPLES, b["sample_bytes"]),
        ("check_spacing", b["checked_poses"], "checked poses", MAX_TRAJECTORY_SAMPLES, b["check_bytes"]),
    ):  # fmt: skip
        _check_count(f"trajectory.{key}", getattr(spec, key), length, what, count, unit, limit, nbytes // max(count, 1))
    return b
