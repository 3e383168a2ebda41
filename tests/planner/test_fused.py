"""The fused hot paths against the general ones they replace.

- ``field.kernel_api.points_metric`` (one pose at a time, for numba callers) against the field's
  batched query;
- the planner's one-call edge costs (``planner.sampling._kernels.edge_cost_yaw`` / ``edge_cost_se3``)
  against :meth:`planner.sampling.objective.EdgeEvaluator.edge_cost`'s general path (numba poses, one
  metric call, numpy shaping and trapezoid);
- the collision pre-pass kernel ``scenes.kernels.points_vs_boxes`` against the numpy
  formulas (``box_local_abs``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from field import HarmonicVisibility, InformationField, QuadraticVisibility
from field.kernel_api import points_metric
from planner.sampling.objective import EdgeEvaluator, InformationObjective, InverseShaping, ThresholdShaping
from planner.sampling.spaces import make_space
from scenes.geometry import Box, box_arrays, box_local_abs, points_in_boxes, points_vs_boxes

ROUNDING_RTOL = 1e-12  # the same sums in another order (fast-math reassociation, recurrences)
DET_RTOL = 1e-10  # determinants: LU of a 6x6 multiplies the reordering's rounding by its pivots

LO = np.zeros(3)
HI = np.array([3.0, 2.0, 1.5])
VIS = QuadraticVisibility.from_fov(half_fov=math.pi / 4)
_T = math.radians(25.0)  # a camera pitched up 25 degrees: every component of its optical axis counts
TILTED_MOUNT = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(_T), -math.sin(_T)], [0.0, math.sin(_T), math.cos(_T)]])
TILTED_MOUNT = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]) @ TILTED_MOUNT

FIELDS = {  # name: (kernel, visibility, dtype)
    "trace-quadratic": ("trace", VIS, np.float64),
    "trace-harmonic": ("trace", HarmonicVisibility.fit_cone(0.8, 4), np.float64),
    "info-quadratic": ("info", VIS, np.float64),
    "info-harmonic": ("info", HarmonicVisibility.fit_cone(0.8, 3), np.float64),
    "trace-quadratic-f32": ("trace", VIS, np.float32),
}
_CACHE = {}


def _field(name):
    if name not in _CACHE:
        kernel, vis, dtype = FIELDS[name]
        rng = np.random.default_rng(5)
        lm = rng.uniform([-1.0, -1.0, 0.0], [4.0, 3.0, 2.0], (80, 3))
        _CACHE[name] = InformationField.build(lm, LO, HI, 0.25, vis, kernel=kernel, sigma=0.5, dtype=dtype)
    return _CACHE[name]


def _metrics(name):
    return ["trace"] if FIELDS[name][0] == "trace" else ["trace", "logdet", "min_eig", "det"]


def _rotations(rng, n):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], 1)  # fmt: skip


def _assert_close(got, ref):
    finite = np.isfinite(ref)
    np.testing.assert_array_equal(np.isfinite(got), finite)
    np.testing.assert_array_equal(got[~finite], ref[~finite])  # -inf log-determinants stay -inf
    scale = np.abs(ref[finite]).max() if finite.any() else 1.0
    np.testing.assert_allclose(got[finite], ref[finite], rtol=ROUNDING_RTOL, atol=ROUNDING_RTOL * scale)


# ----------------------------------------------------------------------------- points_metric


@pytest.mark.parametrize("name", sorted(FIELDS))
def test_points_metric_equals_the_batched_query(name):
    f = _field(name)
    rng = np.random.default_rng(1)
    n = 300
    P = rng.uniform(LO - 0.5, HI + 0.5, (n, 3))  # some outside: clamped like outside="clip"
    R = _rotations(rng, n)
    Z = np.ascontiguousarray(R[:, :, 2])
    for metric in _metrics(name):
        for interp in ("nearest", "trilinear"):
            q = f.point_query(metric, interp)
            out = np.full(n, np.nan)
            points_metric(q.data, q.spec, 0, P, Z, n, out)
            _assert_close(out, f.metric(P, R, metric, interp, outside="clip"))


def test_point_query_validates_and_follows_landmark_updates():
    f = InformationField.build(np.array([[1.0, 1.0, 1.0], [2.0, 0.5, 0.2]]), LO, HI, 0.5, VIS, dtype=np.float32)
    q = f.point_query("trace", "nearest")
    f.add_landmarks(np.array([[0.5, 1.5, 1.0]]))  # updates the storage in place, float32 too
    P = np.array([[0.3, 0.4, 0.5], [2.5, 1.5, 1.0]])
    R = np.broadcast_to(np.eye(3), (2, 3, 3))
    out = np.empty(2)
    points_metric(q.data, q.spec, 0, P, np.ascontiguousarray(R[:, :, 2]), 2, out)
    np.testing.assert_allclose(out, f.metric(P, R, "trace", "nearest"), rtol=1e-6)
    with pytest.raises(ValueError, match="full information"):
        f.point_query("logdet")
    with pytest.raises(ValueError, match="interpolation"):
        f.point_query("trace", "cubic")


# ----------------------------------------------------------------------------- fused edge costs


def _evaluators(space, name, metric, shaping, lw=0.7, iw=2.0):
    """(fused, general) evaluators of the same field metric."""
    f = _field(name)
    checked = f.unchecked_metric_function(metric, "trilinear")

    def fused_fn(p, R):
        return checked(np.ascontiguousarray(p), np.ascontiguousarray(R))

    fused_fn.point_query = f.point_query(metric, "trilinear")

    def general_fn(p, R):  # no point_query: the general path
        return checked(np.ascontiguousarray(p), np.ascontiguousarray(R))

    fused = EdgeEvaluator(space, fused_fn, shaping, lw, iw, 0.1, 0.15)
    general = EdgeEvaluator(space, general_fn, shaping, lw, iw, 0.1, 0.15)
    assert fused.fused_kernel() is not None and general.fused_kernel() is None
    return fused, general


def _shapings(metric):
    out = [ThresholdShaping(40.0 if metric != "logdet" else -5.0)]
    if metric in ("trace", "min_eig"):
        out.append(InverseShaping(0.1))
    return out


CASES = [(sp, name, metric) for sp in ("xyz_yaw", "se3") for name in sorted(FIELDS) for metric in _metrics(name)]


@pytest.mark.parametrize("space_name, name, metric", CASES)
def test_fused_edge_cost_equals_general_path(space_name, name, metric):
    rng = np.random.default_rng(3)
    sp = make_space(space_name, LO, HI, TILTED_MOUNT)
    ca, cb = sp.random_coords(rng, 40), sp.random_coords(rng, 40)
    cb[0] = ca[0]  # zero-length edge
    cb[1, :3] = ca[1, :3]  # rotation only: no translation, no information cost (as the general path)
    cb[2, 3:] = ca[2, 3:]  # translation only
    for shaping in _shapings(metric):
        fused, general = _evaluators(sp, name, metric, shaping)
        rtol = DET_RTOL if metric == "det" else ROUNDING_RTOL
        got = np.array([fused.edge_cost(tuple(a), tuple(b)) for a, b in zip(ca, cb)])
        ref = np.array([general.edge_cost(tuple(a), tuple(b)) for a, b in zip(ca, cb)])
        np.testing.assert_allclose(got, ref, rtol=rtol)
        np.testing.assert_allclose(got, general.edge_costs(ca, cb).cost, rtol=rtol)
        assert got[0] == 0.0 and got[1] == 0.0
        kernel, cfg, data = fused.fused_kernel(cost_scale=0.7)  # OMPL's scaled cost
        np.testing.assert_allclose(kernel(tuple(ca[5]), tuple(cb[5]), cfg, data), got[5] / 0.7, rtol=ROUNDING_RTOL)


_coord = st.floats(0.0, 1.0, allow_nan=False)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(a=st.lists(_coord, min_size=7, max_size=7), b=st.lists(_coord, min_size=7, max_size=7),
       se3=st.booleans(), info=st.booleans())  # fmt: skip
def test_fused_edge_cost_property(a, b, se3, info):
    """For any motion inside the bounds: fused == general, symmetric, and >= the length term."""
    sp = make_space("se3" if se3 else "xyz_yaw", LO, HI, TILTED_MOUNT)
    name, metric = ("info-quadratic", "logdet") if info else ("trace-quadratic", "trace")

    def coords(u):
        p = LO + np.array(u[:3]) * (HI - LO)
        if se3:
            q = np.array(u[3:]) - 0.5
            q = q / np.linalg.norm(q) if np.linalg.norm(q) > 1e-3 else np.array([0.0, 0.0, 0.0, 1.0])
            return tuple(np.concatenate([p, q]))
        return tuple(np.concatenate([p, [2 * math.pi * u[3] - math.pi]]))

    ka, kb = coords(a), coords(b)
    fused, general = _evaluators(sp, name, metric, _shapings(metric)[0])
    got = fused.edge_cost(ka, kb)
    assert got == pytest.approx(general.edge_cost(ka, kb), rel=ROUNDING_RTOL, abs=1e-300)
    assert got == pytest.approx(fused.edge_cost(kb, ka), rel=ROUNDING_RTOL, abs=1e-300)
    assert got >= 0.7 * math.dist(ka[:3], kb[:3]) * (1 - ROUNDING_RTOL)


def test_objective_takes_the_fused_path_without_a_cache():
    import ompl.base as ob

    sp = make_space("xyz_yaw", LO, HI)
    fused, general = _evaluators(sp, "trace-quadratic", "trace", ThresholdShaping(40.0))
    si = ob.SpaceInformation(sp.space)
    obj = InformationObjective(si, fused, sp.read)
    assert obj.fused and obj.cache_info().maxsize == 0
    a, b = sp.space.allocState(), sp.space.allocState()
    sp.set_state(a, [0.5, 0.5, 0.5], yaw=0.3)
    sp.set_state(b, [2.5, 1.5, 1.0], yaw=-2.0)
    c = obj.motionCost(a, b).value()
    assert c == pytest.approx(general.edge_cost(sp.read(a), sp.read(b)) / 0.7, rel=ROUNDING_RTOL)
    assert obj.motionCost(b, a).value() == c  # one order for both: exactly symmetric
    assert obj.cache_info().misses == obj.calls == 2
    cached = InformationObjective(si, fused, sp.read, cache_size=10)
    assert cached.motionCost(a, b).value() == c and cached.motionCost(b, a).value() == c
    assert cached.cache_info().hits == 1
    assert not InformationObjective(si, general, sp.read).fused


# ----------------------------------------------------------------------------- collision pre-pass


def _boxes(rng, n):
    out = []
    for _ in range(n):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        ang = rng.uniform(0, math.pi) if rng.random() < 0.6 else 0.0  # some axis-aligned
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        R = np.eye(3) + math.sin(ang) * K + (1 - math.cos(ang)) * K @ K
        out.append(Box(center=rng.uniform(0, 4, 3), half_extents=rng.uniform(0.1, 1.0, 3), rotation=R))
    return out


def test_points_vs_boxes_matches_numpy_formulas():
    rng = np.random.default_rng(8)
    arrays = box_arrays(_boxes(rng, 7))
    pts = rng.uniform(-1, 5, (2000, 3))
    inside, dist = points_vs_boxes(pts, arrays, 1e-6)
    local = box_local_abs(pts, arrays)  # (N, B, 3)
    ref_inside = np.any(np.all(local < arrays.half[None] - 1e-6, axis=2), axis=1)
    excess = np.maximum(local - arrays.half[None], 0.0)
    ref_dist = np.sqrt((excess**2).sum(axis=2).min(axis=1))
    np.testing.assert_array_equal(inside, ref_inside)
    np.testing.assert_allclose(dist, ref_dist, rtol=ROUNDING_RTOL, atol=1e-15)
    assert 0 < inside.sum() < len(pts) and np.all(dist[inside] == 0.0)
    np.testing.assert_array_equal(points_in_boxes(pts, arrays, 1e-6), inside)


def test_points_vs_boxes_golden():
    box = Box(center=np.array([1.0, 1.0, 1.0]), half_extents=np.array([0.5, 0.5, 0.5]))
    pts = np.array([[1.0, 1.0, 1.0], [2.0, 1.0, 1.0], [2.0, 2.0, 1.0], [1.5, 1.0, 1.0]])
    inside, dist = points_vs_boxes(pts, box_arrays([box]), 1e-6)
    assert inside.tolist() == [True, False, False, False]  # on the face is not strictly inside
    np.testing.assert_allclose(dist, [0.0, 0.5, math.sqrt(0.5), 0.0], atol=1e-15)
    inside, dist = points_vs_boxes(pts, box_arrays([]), 1e-6)
    assert not inside.any() and np.all(np.isinf(dist))
