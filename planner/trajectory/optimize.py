"""Trajectory optimization on the field's gradients (the journal version's second planner).

``optimize_trajectory(scenario_or_yaml_path, init="rrtstar", **overrides) -> TrajectoryResult``, a thin
layer over the scenario-free ``optimize_problem(problem, options, plan_options, collision=...)``
(a :class:`planner.sampling.core.Problem`, :class:`planner.trajectory.options.TrajectoryOptions`,
the RRT* objective's :class:`planner.sampling.options.PlanOptions`), as ``planner.plan`` is over
``plan_problem``. Initial guesses: the registry :data:`planner.trajectory.inits.INITS`; the cost's
information backends: :data:`GRADIENT_BACKENDS`.

Representation
    A uniform cubic B-spline over ``n`` control points in ``(x, y, z, yaw)`` (m, rad), the body
    attitude ``R_world_body = Rz(yaw)`` (the ``xyz_yaw`` space) and the camera
    ``R_world_cam = R_world_body @ R_body_cam`` (the scenario's mounting). The first three and
    the last three control points equal the start and the goal pose: the trajectory starts and
    ends there at rest (zero velocity and acceleration). The interior ``n - 6`` control points
    are the variables. Time: ``t = u * h`` for the spline parameter ``u in [0, n - 3]``, with a
    fixed total duration ``T = (n - 3) h`` chosen from the initial guess's length and the speed
    and acceleration limits (a trapezoidal profile at 80 % of them); after the optimization the
    time is scaled up (the geometry kept) until the limits hold on a dense sampling.

Costs (all with closed-form gradients through the banded B-spline basis; tested against
central finite differences)
    - smoothness: ``smoothness_weight * T^5 / (720 L^2) * integral |jerk|^2 dt`` with ``L`` the
      start-goal distance (1 for the minimum-jerk straight line), plus the yaw's
      ``yaw_smoothness_weight * T^5 / 720 * integral yaw'''^2 dt``;
    - information: at ``S`` samples (every ``sample_spacing`` of the initial guess), the
      planner's threshold potential ``c(m) = min(max(thr - m, 0) / |thr|, 10)^2``
      (:class:`planner.sampling.objective.ThresholdShaping`, the same threshold as the RRT* objective)
      of the metric ``m``: ``information_weight * mean_i c(m_i)`` plus the soft maximum of the
      deficits ``min_information_weight * tau * log sum_i exp(delta_i / tau)``
      (``delta_i = min(max(thr - m_i, 0) / |thr|, 10)``, ``tau = 0.05``), a soft max-min term,
      plus the gain ``-information_gain_weight * mean_i log(1 + max(m_i, 0) / |thr|)``, which
      keeps rewarding information where the threshold potential is already 0 (without it the
      smoothness pulls the trajectory back to the threshold, and localization along it was
      worse than along the RRT* polyline in two examples).
      The field backend uses :func:`field.gradient_evaluator` (one batched call per evaluation;
      the yaw derivative is ``d_rotation[:, 2]``); the point-cloud backend the exact cone
      (no occlusion) with central finite differences (one batched call of ``9 S`` poses);
    - collision: ``collision_weight * sum_i max(0, r - d(p_i))^2`` with ``d`` the scene's
      signed distance field (:mod:`scenes.distance`) and ``r`` the robot's bounding radius
      (radius + margin) plus ``clearance``; plus the same penalty on leaving the bounds;
    - limits: ``limit_weight * sum_i max(0, |v_i|^2 / v_max^2 - 1)^2`` and the same for the
      acceleration.

Solved with scipy's L-BFGS-B (its compiled routine, driven by :func:`planner.trajectory.lbfgsb.minimize_lbfgsb`
without ``scipy.optimize.minimize``'s per-evaluation wrapper; the same iterates). The result is checked every ``check_spacing`` (0.05 m) with the
scene's collision checker: a colliding trajectory is reported as not solved, with the reason.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time

import numpy as np
import scipy.sparse as sp

from field.kernel_api import SPEC_PARAMS
from field.rotations import yaw_to_matrix
from field.threads import blas_single_threaded

from ..limits import (
    MAX_TRAJECTORY_SAMPLES,
    TRAJECTORY_FILES,  # the files of a trajectory result folder (re-exported)
)
from ..sampling.objective import THRESHOLD_CAP
from . import _cost_kernels as ck
from ._cost_kernels import (
    collision_terms,
    fused_cost,
    information_terms,
    limit_term,
    third_differences,
    third_differences_adjoint,
)
from ._spline_kernels import spline_adjoint, spline_apply
from .budget import (  # noqa: F401 - trajectory_budget re-exported
    CHECK_BYTES,
    SAMPLE_BYTES,
    _check_count,
    _spacing_count,
    check_trajectory_budget,
    trajectory_budget,
)
from .inits import INITS, GuessContext
from .inits import arclength as _arclength
from .inits import resample as _resample
from .inits import yaw_of as _yaw_of
from .lbfgsb import minimize_lbfgsb
from .metrics import (  # noqa: F401 - re-exported
    PC_STEP_POSITION,
    PC_STEP_YAW,
    field_metric_grad,
    metric_grad_of,
    pointcloud_metric_grad,
)
from .result import TrajectoryResult

__all__ = ["TrajectoryResult", "optimize_trajectory", "optimize_problem", "BSpline", "TrajectoryCost",
           "TRAJECTORY_FILES", "GRADIENT_BACKENDS", "dense_collision_check", "trajectory_budget",
           "check_trajectory_budget", "OptimizeProgress"]

log = logging.getLogger("planner")

_IDENTITY = np.eye(3)
_EMPTY1, _EMPTY3 = np.empty(0), np.empty((0, 3))  # the distance arguments of collision_terms without a distance field
#: The field arguments of the one-call cost without a field (the point cloud; not read): a
#: kernel and a kernel spec of the same types as a field's.
_NO_FIELD = (np.zeros((1, 1, 1)), np.zeros(SPEC_PARAMS))
_NO_GIVEN = np.empty((0, 5))  # fused_cost's ``given`` when the field (or nothing) supplies the metric
#: Temperature of the soft maximum of the shaped deficits (dimensionless).
SOFTMIN_TAU = 0.05
#: Slack of the limit check after time scaling (relative).
LIMIT_TOL = 1e-6
#: Factor on min_information_weight per extra L-BFGS-B round (``trajectory.max_rounds``).
ROUND_WEIGHT_FACTOR = 4.0


@dataclasses.dataclass(frozen=True)
class OptimizeProgress:
    """One progress sample of the optimizer (``on_progress`` of :func:`optimize_problem`).

    ``elapsed`` s since the optimization started (after the setup and the initial guess);
    ``round`` the L-BFGS-B round (1 ..  ``trajectory.max_rounds``); ``iterations`` L-BFGS-B
    iterations so far, all rounds; ``cost`` the current total cost; ``information_min`` the
    minimum of the metric at the samples (every ``trajectory.sample_spacing``) of the current
    iterate; ``final`` True for the sample at the end of a round.
    """

    elapsed: float
    round: int
    iterations: int
    cost: float
    information_min: float
    final: bool = False


# ----------------------------------------------------------------------------------------------
# uniform cubic B-spline
# ----------------------------------------------------------------------------------------------
def _basis(t, order):
    """(S, 4) uniform cubic B-spline basis (derivative ``order`` in u) at local parameters t (S,)."""
    if order == 0:
        return np.stack([(1 - t) ** 3, 3 * t**3 - 6 * t**2 + 4, -3 * t**3 + 3 * t**2 + 3 * t + 1, t**3], 1) / 6
    if order == 1:
        return np.stack([-((1 - t) ** 2), 3 * t**2 - 4 * t, -3 * t**2 + 2 * t + 1, t**2], 1) / 2
    if order == 2:
        return np.stack([1 - t, 3 * t - 2, 1 - 3 * t, t], 1)
    raise ValueError(f"order: 0, 1 or 2, got {order}")


class BSpline:
    """Basis of a uniform cubic B-spline with ``n`` control points at parameters ``u (S,)``.

    ``basis(order)`` is a sparse ``(S, n)`` matrix: ``basis(k) @ C`` is the k-th derivative in
    ``u`` at the samples (divide by ``h^k`` for time derivatives). ``apply(order, C)`` computes
    the same product and ``adjoint(order, G_samples, G)`` accumulates its transpose, both with
    the banded numba kernels of :mod:`planner.trajectory._spline_kernels` (the optimizer's hot path; a
    test pins them to the sparse matrices).
    """

    def __init__(self, n, u):
        if n < 4:
            raise ValueError(f"n: a cubic B-spline needs at least 4 control points, got {n}")
        self.n = int(n)
        u = np.clip(np.asarray(u, dtype=np.float64), 0.0, n - 3)
        self.u = u
        seg = np.minimum(np.floor(u).astype(np.int64), n - 4)
        self._t = u - seg
        self._first = np.ascontiguousarray(seg)
        self._cols = seg[:, None] + np.arange(4)[None]
        self._cache = {}
        self._weights = {}

    def weights(self, order=0):
        """(S, 4) float64: the non-zeros of each row of ``basis(order)``."""
        if order not in self._weights:
            self._weights[order] = np.ascontiguousarray(_basis(self._t, order))
        return self._weights[order]

    def basis(self, order=0):
        if order not in self._cache:
            vals = self.weights(order)
            S = len(self.u)
            rows = np.repeat(np.arange(S), 4)
            self._cache[order] = sp.csr_matrix((vals.ravel(), (rows, self._cols.ravel())), shape=(S, self.n))
        return self._cache[order]

    def apply(self, order, C):
        """``basis(order) @ C`` for C (n, D) float64: (S, D)."""
        C = np.ascontiguousarray(C, dtype=np.float64)
        out = np.empty((len(self.u), C.shape[1]))
        spline_apply(self.weights(order), self._first, C, out)
        return out

    def adjoint(self, order, G_samples, G):
        """``G += basis(order).T @ G_samples`` in place: G_samples (S, D), G (n, D) float64."""
        spline_adjoint(self.weights(order), self._first, np.ascontiguousarray(G_samples, dtype=np.float64), G)


# ----------------------------------------------------------------------------------------------
# the cost
# ----------------------------------------------------------------------------------------------
class TrajectoryCost:
    """The optimizer's cost over the interior control points, with its analytic gradient.

    Parameters
    ----------
    start, goal : (4,) float64, ``(x, y, z, yaw)`` m, rad (yaw unwrapped to the initial guess)
    n : int >= 7, control points
    duration : float, s
    n_samples : int, cost samples (uniform in u)
    metric_grad : callable ``(positions (S, 3), R_world_cam (S, 3, 3)) -> (m, d_position, d_yaw)`` or None
    sdf : :class:`scenes.distance.DistanceField` or None
    radius : float, m (clearance below which the collision cost acts)
    lower, upper : (3,) m, bounds
    spec : the scenario's ``trajectory`` section (weights, limits)
    threshold : float, the threshold potential's threshold
    R_body_cam : (3, 3)
    length_ref : float, m (smoothness normalization)
    fused : bool
        Evaluate ``cost(x)`` in one numba call (:func:`planner.trajectory._cost_kernels.fused_cost`)
        instead of term by term (:meth:`terms`): with ``metric_grad`` from
        :func:`field_metric_grad` the field is queried inside that call; any other backend (the
        point cloud) is called first and its metric handed in, so both backends share the same
        non-information machinery. A test pins the two paths to each other.
    yaw_table : bool
        In the one-call cost, read a scalar field (``J = 1``) through its yaw table
        (:meth:`field_metric_grad.yaw_table`: per voxel the metric as a trigonometric polynomial
        of the body yaw, 2 D + 1 numbers instead of the K visibility coefficients; 5 instead of
        10 for the quadratic basis, 13 instead of 49 at harmonic degree 6). Equal to the field's
        own query to rounding (a test); False queries the field's kernel.
    """

    TERMS = ck.FUSED_TERMS  # the term names, in the one-call cost's order

    def __init__(self, start, goal, n, duration, n_samples, metric_grad, sdf, radius, lower, upper, spec, threshold,
                 R_body_cam, length_ref, fused=True, yaw_table=True):
        if n < 7:
            raise ValueError(f"n: the trajectory needs at least 7 control points, got {n}")
        self.start = np.asarray(start, dtype=np.float64)
        self.goal = np.asarray(goal, dtype=np.float64)
        self.n = int(n)
        self.duration = float(duration)
        self.h = self.duration / (self.n - 3)
        self.spline = BSpline(self.n, np.linspace(0.0, self.n - 3, int(n_samples)))
        self.metric_grad = metric_grad
        self.sdf = sdf
        self.radius = float(radius)
        self.lower = np.asarray(lower, dtype=np.float64)
        self.upper = np.asarray(upper, dtype=np.float64)
        self.spec = spec
        self.threshold = float(threshold)
        self.scale = abs(self.threshold) if self.threshold != 0.0 else 1.0
        self.R_body_cam = np.asarray(R_body_cam, dtype=np.float64)
        self.length_ref = max(float(length_ref), 1e-3)
        self.evaluations = 0
        self.metric_time = 0.0
        self.cost_time = 0.0  # s in __call__ (the optimizer's calls of the cost function)
        # the whole cost in one numba call (planner.trajectory._cost_kernels.fused_cost); a backend without
        # field arrays (the point cloud) computes its metric first and hands it in
        self._use_yaw_table = bool(yaw_table)
        self._fused = self._fused_arguments() if fused else None

    #: Attributes the fused call's packed arguments are made from: setting one refreshes them
    #: (the optimizer raises ``spec.min_information_weight`` between rounds; tests shorten the
    #: duration). Set them, do not mutate their arrays in place.
    _FUSED_INPUTS = frozenset(("start", "goal", "n", "duration", "h", "spline", "metric_grad", "sdf", "radius", "lower",
                               "upper", "spec", "threshold", "scale", "R_body_cam", "length_ref"))  # fmt: skip

    def __setattr__(self, name, value):
        object.__setattr__(self, name, value)
        if name in self._FUSED_INPUTS and self.__dict__.get("_fused") is not None:
            object.__setattr__(self, "_fused", self._fused_arguments())

    @property
    def fused(self):
        """True when :meth:`__call__` runs the one-call numba cost; :meth:`terms` is always
        the term-by-term path."""
        return self._fused is not None

    def _fused_arguments(self):
        """The packed arguments of :func:`planner.trajectory._cost_kernels.fused_cost` (see its layout), less
        ``x`` and ``given``; the field's kernel and spec from ``metric_grad.kernel_spec``
        (:class:`field.kernel_api.KernelSpec`; None for the point cloud, whose metric is handed in)."""
        ks = getattr(self.metric_grad, "kernel_spec", None)
        sp_, h, T = self.spec, self.h, self.duration
        spl = self.spline
        W = np.ascontiguousarray(np.stack([spl.weights(k) for k in range(3)]))
        weights = [sp_.information_weight, sp_.min_information_weight, sp_.information_gain_weight]
        info = ck.INFO_NONE
        if self.metric_grad is not None and any(w != 0 for w in weights):
            info = ck.INFO_FIELD if ks is not None else ck.INFO_GIVEN
        use_sdf = self.sdf is not None
        box = np.zeros((2, 3))
        scal = np.zeros(ck.N_SCALARS)
        flags = np.zeros(ck.N_FLAGS, dtype=np.int64)
        if ks is not None:
            # a writable copy of the (read-only) spec: numba dispatches writable arrays on its fast path
            field_args = (ks.kernel, np.array(ks.spec))
            table = self.metric_grad.yaw_table(self.R_body_cam[:, 2]) if self._use_yaw_table else None
            if info == ck.INFO_FIELD and table is not None:
                info = ck.INFO_YAW
                field_args = (table[0], field_args[1])
        else:
            field_args = _NO_FIELD
        box[ck.BOX_LO], box[ck.BOX_HI] = self.lower, self.upper
        cam_z = np.ascontiguousarray(self.R_body_cam[:, 2])
        sdf_lower = np.zeros(3)
        if use_sdf:
            sdf_lower[:] = self.sdf.lower
            scal[ck.S_SDF_PITCH] = self.sdf.pitch
        flags[ck.I_USE_SDF], flags[ck.I_INFO] = use_sdf, info
        scal[ck.S_H] = h
        scal[ck.S_K_POS] = sp_.smoothness_weight * T**5 / (720.0 * self.length_ref**2) / h**5
        scal[ck.S_K_YAW] = sp_.yaw_smoothness_weight * T**5 / 720.0 / h**5
        scal[ck.S_THRESHOLD], scal[ck.S_SCALE], scal[ck.S_CAP] = self.threshold, self.scale, THRESHOLD_CAP
        scal[ck.S_W_INFO], scal[ck.S_W_MIN], scal[ck.S_W_GAIN] = weights
        scal[ck.S_TAU] = SOFTMIN_TAU
        scal[ck.S_RADIUS], scal[ck.S_W_COLLISION] = self.radius, sp_.collision_weight
        scal[ck.S_W_LIMIT], scal[ck.S_VMAX], scal[ck.S_AMAX] = sp_.limit_weight, sp_.max_speed, sp_.max_acceleration
        sdf_values = self.sdf._values_c if use_sdf else np.zeros((2, 2, 2))
        ends = np.stack([self.start, self.goal])
        return (ends, W, spl._first, box, scal, flags) + field_args + (cam_z, sdf_lower, sdf_values)

    # -- control points <-> variables -----------------------------------------------------
    def control_points(self, x):
        C = np.empty((self.n, 4))
        C[:3] = self.start
        C[-3:] = self.goal
        C[3:-3] = np.asarray(x, dtype=np.float64).reshape(-1, 4)
        return C

    def variables(self, C):
        return np.ascontiguousarray(C[3:-3], dtype=np.float64).ravel()

    def poses(self, C, spline=None):
        """``(positions (S, 3) m, R_world_body (S, 3, 3), R_world_cam (S, 3, 3))`` at the samples of
        ``spline`` (a :class:`BSpline` over the same control points; default the cost samples)."""
        Y = (self.spline if spline is None else spline).apply(0, C)
        Rb = yaw_to_matrix(Y[:, 3], _IDENTITY)
        return Y[:, :3], Rb, Rb @ self.R_body_cam

    # -- terms ------------------------------------------------------------------------------
    def terms(self, x, which=None):
        """``({term: value}, gradient (len(x),))``; ``which`` restricts to some terms."""
        C = self.control_points(x)
        G = np.zeros_like(C)
        out = {}
        want = set(self.TERMS if which is None else which)
        sp_ = self.spec
        h = self.h
        T = self.duration
        spl = self.spline
        if "smoothness" in want or "yaw_smoothness" in want:
            J = np.empty((self.n - 3, 4))
            third_differences(C, J)  # the jerk in u per segment (constant)
            k_pos = sp_.smoothness_weight * T**5 / (720.0 * self.length_ref**2) / h**5
            k_yaw = sp_.yaw_smoothness_weight * T**5 / 720.0 / h**5
            if "smoothness" in want:
                out["smoothness"] = float(k_pos * np.sum(J[:, :3] ** 2))
                third_differences_adjoint(J, 2.0 * k_pos, G, 0, 3)
            if "yaw_smoothness" in want:
                out["yaw_smoothness"] = float(k_yaw * np.sum(J[:, 3] ** 2))
                third_differences_adjoint(J, 2.0 * k_yaw, G, 3, 1)
        info_terms = ("information", "min_information", "information_gain")
        want_info = [k for k in info_terms if k in want]
        if want_info or "collision" in want:
            Y = spl.apply(0, C)
            P = np.ascontiguousarray(Y[:, :3])
            Rc = yaw_to_matrix(Y[:, 3], self.R_body_cam)
            gY = np.zeros_like(Y)  # d cost / d (x, y, z, yaw) per sample
        if want_info:
            weights = [getattr(sp_, k + "_weight") if k in want else 0.0 for k in info_terms]
            if self.metric_grad is not None and any(w != 0 for w in weights):
                t0 = time.perf_counter()
                m, dp, dyaw = self.metric_grad(P, Rc)
                self.metric_time += time.perf_counter() - t0
                vals = information_terms(np.ascontiguousarray(m, dtype=np.float64),
                                         np.ascontiguousarray(dp, dtype=np.float64),
                                         np.ascontiguousarray(dyaw, dtype=np.float64), self.threshold, self.scale,
                                         THRESHOLD_CAP, *weights, SOFTMIN_TAU, gY)  # fmt: skip
                out.update({k: float(v) for k, v in zip(info_terms, vals) if k in want})
            else:
                out.update({k: 0.0 for k in want_info})
        if "collision" in want:
            w = sp_.collision_weight
            val = 0.0
            if w > 0:
                use_sdf = self.sdf is not None
                d, gd = self.sdf.query(P) if use_sdf else (_EMPTY1, _EMPTY3)
                val = collision_terms(d, gd, P, self.radius, self.lower, self.upper, w, use_sdf, gY)
            out["collision"] = float(val)
        if want_info or "collision" in want:
            spl.adjoint(0, gY, G)
        if "limits" in want:
            val = 0.0
            wl = sp_.limit_weight
            C3 = np.ascontiguousarray(C[:, :3])
            G3 = np.zeros((self.n, 3))
            Gs = np.empty((len(spl.u), 3))
            for order, lim in ((1, sp_.max_speed), (2, sp_.max_acceleration)):
                val += limit_term(spl.apply(order, C3), 1.0 / h**order, lim, wl, Gs)
                spl.adjoint(order, Gs, G3)
            G[:, :3] += G3
            out["limits"] = float(val)
        self.evaluations += 1
        return out, self.variables(G)

    def __call__(self, x):
        t_call = time.perf_counter()
        f, g = self._evaluate(x)
        self.cost_time += time.perf_counter() - t_call
        return f, g

    def cost_terms(self, x):
        """``{term: value}`` of the cost the optimizer minimizes (the one-call cost where it is
        used; :meth:`terms` is the term-by-term path the tests pin it to)."""
        if self._fused is None:
            return self.terms(x)[0]
        terms, _ = self._fused_call(x)
        return dict(zip(self.TERMS, terms.tolist()))

    def _evaluate(self, x):
        if self._fused is not None:
            terms, g = self._fused_call(x)
            return float(sum(terms.tolist())), g
        parts, g = self.terms(x)
        return sum(parts.values()), g

    def _fused_call(self, x):
        """``(terms (7,) in TERMS order, gradient)`` from :func:`planner.trajectory._cost_kernels.fused_cost`."""
        x = np.ascontiguousarray(x, dtype=np.float64)
        given = _NO_GIVEN
        info = self._fused[5][ck.I_INFO]
        if info == ck.INFO_FIELD:
            given = ck.field_given(x, *self._fused[:9])
        elif info == ck.INFO_GIVEN:
            P, _, Rc = self.poses(self.control_points(x))
            t0 = time.perf_counter()
            m, dp, dyaw = self.metric_grad(P, Rc)
            self.metric_time += time.perf_counter() - t0
            given = np.column_stack([m, dp, dyaw])
        terms, g = fused_cost(x, *self._fused, given)
        self.evaluations += 1
        return terms, g

# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------
def _nominal_duration(length, vmax, amax):
    """Trapezoidal rest-to-rest profile at 80 % of the limits (s)."""
    v, a = 0.8 * vmax, 0.8 * amax
    if length >= v * v / a:
        return length / v + v / a
    return 2.0 * math.sqrt(max(length, 1e-9) / a)


def _fine_u(n, per_segment=40):
    return np.linspace(0.0, n - 3, (n - 3) * per_segment + 1)


def _u_at_spacing(spline_n, C, spacing, key="trajectory.sample_spacing"):
    """Parameters u at arclength steps <= ``spacing`` (ends included).

    The count ``length / spacing + 1`` is checked against :data:`planner.limits.MAX_TRAJECTORY_SAMPLES`
    and its bytes against ``MAX_TRAJECTORY_BYTES`` before anything of that size is allocated
    (the optimized trajectory may be longer than the initial guess the first check used);
    the error names ``key``.
    """
    u = _fine_u(spline_n)
    P = BSpline(spline_n, u).basis(0) @ C[:, :3]
    s = _arclength(P)
    _check_count(key, spacing, float(s[-1]), "optimized trajectory", _spacing_count(float(s[-1]), spacing),
                 "samples", MAX_TRAJECTORY_SAMPLES, SAMPLE_BYTES if key.endswith("sample_spacing") else CHECK_BYTES)
    k = max(1, int(math.ceil(s[-1] / spacing)))
    out = np.interp(np.linspace(0.0, s[-1], k + 1), s + 1e-12 * np.arange(len(s)), u)
    out[0], out[-1] = 0.0, spline_n - 3
    return out


def dense_collision_check(collision, positions, body_rotations):
    """``(ok, message)``: every pose valid for the scene's collision checker (bounds included)."""
    valid = np.asarray(collision.is_valid_many(positions, body_rotations), dtype=bool)
    if valid.all():
        return True, ""
    bad = np.flatnonzero(~valid)
    p = np.round(positions[bad[0]], 3).tolist()
    return False, (f"the optimized trajectory is invalid (collision or out of bounds) at {len(bad)} of {len(valid)} "
                   f"densely checked poses, first at {p}")


# ----------------------------------------------------------------------------------------------
# the information backends of the cost: the metric with its gradient, and its values
# ----------------------------------------------------------------------------------------------
def _field_gradient(problem, plan_options, metric):
    """The field's metric and gradient (:func:`metric_grad_of`) and its clipped values."""
    fld = problem.field_fn()

    def metric_values(P, R):  # the field's query, as the planner's (values only)
        return fld.metric(P, R, metric=metric, interpolation="trilinear", outside="clip")

    return metric_grad_of(fld, metric), metric_values


def _pointcloud_gradient(problem, plan_options, metric):
    """The exact point-cloud metric (no occlusion) and its central finite differences."""
    metric_values = problem.metric_backends["pointcloud"](metric, plan_options.replace(occlusion=False))
    return pointcloud_metric_grad(metric_values, np.asarray(problem.R_body_cam, dtype=np.float64)), metric_values


#: Information backends of the optimizer's cost by name (``backend``; the objective's backends,
#: :data:`planner.sampling.backends.BACKENDS`): ``builder(problem, plan_options, metric) ->
#: (metric_grad, metric_values)``.
GRADIENT_BACKENDS = {"field": _field_gradient, "pointcloud": _pointcloud_gradient}


# ----------------------------------------------------------------------------------------------
# public
# ----------------------------------------------------------------------------------------------
def optimize_problem(problem, options, plan_options, *, collision, init=None, backend="field", start_yaw=None,
                     goal_yaw=None, distance_fn=None, plan_fn=None, lattice_fn=None, scenario=None, on_progress=None,
                     progress_interval=0.5):
    """Optimize a smooth 4-DoF trajectory (B-spline in x, y, z, yaw) for a planning problem.

    Parameters
    ----------
    problem : planner.sampling.core.Problem
        Bounds, start and goal, the metric backends, the field (``field_fn``), the mounting.
    options : planner.trajectory.options.TrajectoryOptions
    plan_options : planner.sampling.options.PlanOptions
        The RRT* objective: its metric is the optimizer's, its threshold (or default) the
        threshold potential's, its seed the RRT* guess's.
    collision : scenes.CollisionChecker
        ``is_valid_many`` (the straight guess's ends and the dense check) and ``bounding_radius``.
    init : name of :data:`planner.trajectory.inits.INITS` or None (``options.init``)
    backend : name of :data:`GRADIENT_BACKENDS` (the cost's information)
    start_yaw, goal_yaw : float, rad, or None (from the problem's quaternions)
    distance_fn : callable ``pitch -> scenes.distance.DistanceField`` or None (no collision
        distance field: only leaving the bounds is penalized)
    plan_fn : callable ``() -> PlanResult`` or None (``plan_problem(problem, plan_options)``)
        The RRT* initial guess.
    lattice_fn : callable ``() -> MaximinResult`` or None: the ``maximin`` guess's lattice path.
    scenario : dict or None, recorded in the result (``scenario.yaml``).
    on_progress : callable ``OptimizeProgress -> None`` or None
        Called at most every ``progress_interval`` s during the L-BFGS-B rounds and once at the
        end of each round (each call evaluates the metric at the samples of the iterate: a few
        ms, counted in ``optimization_time``).

    Returns
    -------
    TrajectoryResult

    Raises
    ------
    ValueError : an unknown ``init`` or ``backend``, a spacing budget exceeded (naming the key).
    """
    from ..sampling.core import plan_problem, versions
    from .options import TrajectoryOptions

    if not isinstance(options, TrajectoryOptions):
        raise ValueError(f"options: expected TrajectoryOptions, got {type(options).__name__}")
    spec = options
    init = spec.init if init is None else init
    if init not in INITS:
        raise ValueError(f"trajectory.init: expected one of {list(INITS)}, got {init!r}")
    if backend not in GRADIENT_BACKENDS:
        raise ValueError(f"backend: expected one of {list(GRADIENT_BACKENDS)}, got {backend!r}")
    seed, metric = int(plan_options.seed), plan_options.metric
    start_p = np.asarray(problem.start_position, dtype=np.float64)
    goal_p = np.asarray(problem.goal_position, dtype=np.float64)
    # every path from start to goal is at least their distance long: absurd spacings are refused
    # before the field or the initial guess is built (and again on the guess's length)
    check_trajectory_budget(float(np.linalg.norm(goal_p - start_p)), spec, "start-goal line")
    t_setup0 = time.perf_counter()
    from field.rotations import quat_wxyz_to_matrix

    yaw_s = float(_yaw_of(quat_wxyz_to_matrix(np.asarray(problem.start_quaternion_wxyz)))) if start_yaw is None \
        else float(start_yaw)
    yaw_g = float(_yaw_of(quat_wxyz_to_matrix(np.asarray(problem.goal_quaternion_wxyz)))) if goal_yaw is None \
        else float(goal_yaw)
    R_body_cam = np.asarray(problem.R_body_cam, dtype=np.float64)
    common = dict(init=init, backend=backend, metric=metric, name=problem.name, versions=versions(),
                  plot_context=problem.plot, scenario=scenario, seed=seed)
    ctx = GuessContext(problem, plan_options, collision, yaw_s, yaw_g,
                       plan_fn if plan_fn is not None else (lambda: plan_problem(problem, plan_options)), lattice_fn)
    guess = INITS[init](ctx)
    if guess.status:
        return _unsolved(guess.status, guess.message, common)
    P0, yaw0, threshold, init_min = guess.positions, guess.yaws, guess.threshold, guess.initial_min
    stats = dict(guess.stats)
    # the spline's end yaws follow the initial guess's unwrapping (the same rotations)
    yaw_s_u = yaw0[0] + ((yaw_s - yaw0[0] + math.pi) % (2 * math.pi) - math.pi)
    yaw_g_u = yaw0[-1] + ((yaw_g - yaw0[-1] + math.pi) % (2 * math.pi) - math.pi)
    length0 = float(_arclength(P0)[-1])
    check_trajectory_budget(length0, spec, "initial guess")
    n = max(7, int(math.ceil(length0 / spec.control_spacing)) + 3)
    n_samples = max(2 * (n - 3), int(math.ceil(length0 / spec.sample_spacing))) + 1
    duration0 = _nominal_duration(length0, spec.max_speed, spec.max_acceleration)
    start = np.r_[start_p, yaw_s_u]
    goal = np.r_[goal_p, yaw_g_u]

    metric_grad, metric_values = GRADIENT_BACKENDS[backend](problem, plan_options, metric)
    sdf = distance_fn(float(spec.distance_pitch)) if distance_fn is not None else None
    radius = float(collision.bounding_radius) + float(spec.clearance)
    cost = TrajectoryCost(start, goal, n, duration0, n_samples, metric_grad, sdf, radius, problem.lower,
                          problem.upper, spec, threshold, R_body_cam, float(np.linalg.norm(goal_p - start_p)))

    with blas_single_threaded():  # OpenBLAS's spinning threads would take numba's cores (field.threads)
        # initial control points: least squares fit of the initial guess (ends fixed)
        fit = BSpline(n, np.linspace(0.0, n - 3, 4 * n))
        Pf, yf = _resample(P0, yaw0, 4 * n)
        Y = np.c_[Pf, yf]
        B = fit.basis(0).toarray()
        fixed = np.zeros((n, 4))
        fixed[:3], fixed[-3:] = start, goal
        rhs = Y - B @ fixed
        X0 = np.linalg.lstsq(B[:, 3:-3], rhs, rcond=None)[0]
        x0 = X0.ravel()
        # the optimizer's own cost (this first call also compiles it on a cold numba cache, 10 s in
        # the room, outside optimization_time)
        terms0 = cost.cost_terms(x0)
        cost.metric_time, cost.cost_time, cost.evaluations = 0.0, 0.0, 0  # the optimizer's calls only

        def sampled_min(x):  # the minimum information at the reported samples (every sample_spacing)
            Cx = cost.control_points(x)
            Pq, _, Rq = cost.poses(Cx, BSpline(n, _u_at_spacing(n, Cx, spec.sample_spacing)))
            return np.nanmin(np.asarray(metric_values(Pq, Rq), dtype=np.float64))

        sampled_min(x0)  # compiled before the timer too
        stats["setup_time"] = time.perf_counter() - t_setup0

        t0 = time.perf_counter()
        x, iterations, rounds = x0, 0, 0
        last = {"t": -math.inf}

        def report(nit, f, xk, final=False):
            now = time.perf_counter() - t0
            if not final and now - last["t"] < progress_interval:
                return
            last["t"] = now
            on_progress(OptimizeProgress(now, rounds + 1, iterations + int(nit), float(f), float(sampled_min(xk)),
                                         final))  # fmt: skip

        while True:
            sol = minimize_lbfgsb(cost, x, maxiter=int(spec.max_iterations), maxcor=20,
                                  callback=None if on_progress is None else report)  # fmt: skip
            if on_progress is not None:
                report(sol.nit, sol.fun, sol.x, final=True)
            x, iterations, rounds = sol.x, iterations + int(sol.nit), rounds + 1
            info_weights = cost.spec.information_weight + cost.spec.min_information_weight + cost.spec.information_gain_weight
            if rounds >= spec.max_rounds or not info_weights:
                break
            # continuation: the minimum information must not fall below the initial guess's
            if not sampled_min(x) < init_min:
                break
            cost.spec = dataclasses.replace(cost.spec, min_information_weight=ROUND_WEIGHT_FACTOR * max(cost.spec.min_information_weight, 1.0))
    t_post0 = time.perf_counter()
    opt_time = t_post0 - t0
    evaluations, metric_time, cost_time = int(cost.evaluations), cost.metric_time, cost.cost_time
    stats["rounds"] = rounds
    stats["final_min_information_weight"] = float(cost.spec.min_information_weight)
    C = cost.control_points(x)
    terms = cost.cost_terms(x)
    terms["total"] = float(sum(terms.values()))
    stats.update(optimizer_message=sol.message, optimizer_driver=sol.driver, cost_evaluations=evaluations,
                 metric_time=None if backend == "field" else metric_time, cost_time=cost_time,
                 initial_cost={k: float(v) for k, v in terms0.items()},
                 control_points=n, cost_samples=n_samples, nominal_duration=duration0, threshold=threshold)

    # time scaling: the limits on a dense sampling
    uf = _fine_u(n)
    spl = BSpline(n, uf)
    h0 = cost.h
    vmax0 = float(np.linalg.norm(spl.basis(1) @ C[:, :3], axis=1).max()) / h0
    amax0 = float(np.linalg.norm(spl.basis(2) @ C[:, :3], axis=1).max()) / h0**2
    scale = max(1.0, vmax0 / spec.max_speed, math.sqrt(amax0 / spec.max_acceleration)) * (1.0 + LIMIT_TOL)
    duration = duration0 * scale
    h = duration / (n - 3)
    stats["time_scale"] = scale

    # reported samples (every sample_spacing of arclength) and the dense check (check_spacing)
    u_out = _u_at_spacing(n, C, spec.sample_spacing)
    P, Rb, Rc = cost.poses(C, BSpline(n, u_out))
    info = np.asarray(metric_values(P, Rc), dtype=np.float64)
    u_chk = _u_at_spacing(n, C, spec.check_spacing, "trajectory.check_spacing")
    Pc, Rbc, _ = cost.poses(C, BSpline(n, u_chk))
    ok, why = dense_collision_check(collision, Pc, Rbc)
    ends_err = max(float(np.abs(P[0] - start_p).max()), float(np.abs(P[-1] - goal_p).max()))
    stats["end_position_error"] = ends_err
    stats["checked_poses"] = int(len(Pc))
    t_end = time.perf_counter()
    stats["postprocess_time"] = t_end - t_post0
    stats["total_time"] = t_end - t_setup0
    finite = info[np.isfinite(info)]
    out = TrajectoryResult(
        solved=bool(ok), status="solved" if ok else "in_collision", message=why,
        times=u_out * h, positions=P, rotations=Rc, body_rotations=Rb, information=info,
        information_min=float(finite.min()) if finite.size else math.nan,
        information_mean=float(finite.mean()) if finite.size else math.nan,
        initial_information_min=init_min, path_length=float(_arclength(P)[-1]), duration=duration,
        max_speed=vmax0 / scale, max_acceleration=amax0 / scale**2, cost=terms, iterations=iterations,
        optimization_time=opt_time, threshold=threshold, control_points=C, initial_positions=P0,
        initial_path_length=length0, stats=stats, **common,
    )  # fmt: skip
    log.info(out.summary())
    return out


#: Keys :func:`optimize_trajectory` accepts besides the ``trajectory:`` keys.
_EXTRA_OVERRIDES = ("seed", "backend")


def optimize_trajectory(scenario, init=None, initial_plan=None, on_progress=None, on_plan_progress=None, **overrides):
    """Optimize a smooth 4-DoF trajectory for a scenario: :func:`optimize_problem` on the
    scenario's problem, ``trajectory:`` options and RRT* objective.

    Parameters
    ----------
    scenario : planner.worlds.PlanScenario, YAML path or example name
    init : "rrtstar" | "straight" | "maximin" | None
        Initial guess (None: the scenario's ``trajectory.init``, default ``rrtstar``; the registry
        :data:`planner.trajectory.inits.INITS`): the RRT* solution of :func:`planner.plan` (the
        scenario's planner settings and objective, the given ``seed``), the straight line
        start -> goal with the yaw interpolated, or the lattice max-min path of
        :func:`planner.trajectory.maximin.maximin_path` (its defaults).
    initial_plan : planner.PlanResult or None
        With ``init="rrtstar"``: this solved plan of the same scenario as the initial guess
        instead of planning one (the benchmark pairs the polyline and its optimization so).
    on_progress : callable ``OptimizeProgress -> None`` or None: the optimizer's progress
        (:func:`optimize_problem`).
    on_plan_progress : callable ``planner.sampling.planners.Progress -> None`` or None: the
        progress of the RRT* initial guess (as :func:`planner.plan`'s ``on_progress``).
    **overrides
        ``seed`` (the RRT* planner's; default the scenario's), ``backend`` (``field`` |
        ``pointcloud``: the optimizer's information cost; the RRT* guess always uses the
        scenario's objective), and any key of the ``trajectory:`` section.

    Returns
    -------
    TrajectoryResult (``solved=False`` with the reason when the dense check fails, or there is
    no initial guess).

    Raises
    ------
    scenes.ScenarioError, ValueError : bad scenario or overrides (naming the key).
    """
    from scenes import scenario_to_dict
    from scenes.distance import distance_field

    from ..api import options_from_scenario, plan, problem_from_scenario
    from ..worlds import _WORLD_CACHE, _world_key, load
    from ..worlds import world_and_field as _world_and_field

    sc = load(scenario)
    known = {f.name for f in dataclasses.fields(sc.trajectory)}
    bad = sorted(set(overrides) - known - set(_EXTRA_OVERRIDES))
    if bad:
        raise ValueError(f"optimize_trajectory: unknown override(s) {bad}; known: {sorted(known | set(_EXTRA_OVERRIDES))}")
    options = sc.trajectory.replace(**{k: v for k, v in overrides.items() if k in known})
    plan_options = options_from_scenario(sc, **({"seed": overrides["seed"]} if "seed" in overrides else {}))
    world, _ = _world_and_field(sc, need_field=False)
    problem = problem_from_scenario(sc)
    cache = _WORLD_CACHE.get(_world_key(sc), {})

    def distance_fn(pitch):  # the scene's distance field, cached with the world
        key = ("sdf", pitch)
        if cache.get(key) is None:
            cache[key] = distance_field(world, pitch=pitch)
        return cache[key]

    if initial_plan is None:
        def plan_fn():
            return plan(sc, on_progress=on_plan_progress, seed=plan_options.seed)
    else:
        def plan_fn():
            return initial_plan

    def lattice_fn():
        from .maximin import maximin_path

        return maximin_path(sc)

    return optimize_problem(problem, options, plan_options, collision=world.collision, init=init,
                            backend=overrides.get("backend", "field"), start_yaw=float(_yaw_of(sc.start.rotation())),
                            goal_yaw=float(_yaw_of(sc.goal.rotation())), distance_fn=distance_fn, plan_fn=plan_fn,
                            lattice_fn=lattice_fn, scenario=scenario_to_dict(sc), on_progress=on_progress)


def _unsolved(status, message, common):
    z3 = np.zeros((0, 3))
    return TrajectoryResult(
        solved=False, status=status, message=message, times=np.zeros(0), positions=z3,
        rotations=np.zeros((0, 3, 3)), body_rotations=np.zeros((0, 3, 3)), information=np.zeros(0),
        information_min=math.nan, information_mean=math.nan, initial_information_min=math.nan,
        path_length=math.nan, duration=math.nan, max_speed=math.nan, max_acceleration=math.nan, cost={},
        iterations=0, optimization_time=0.0, **common,
    )  # fmt: skip
