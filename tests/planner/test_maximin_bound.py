"""The upper bound on the best achievable minimum information (planner.trajectory.maximin.maximin_upper_bound)."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import planner.trajectory.maximin as maximin
from field.rotations import yaw_to_matrix
from planner.api import problem_from_scenario
from planner.trajectory.maximin import maximin_path, maximin_upper_bound, yaw_interval_bounds
from planner.worlds import load, world_and_field


@pytest.fixture(scope="module")
def two_walls():
    sc = load("two_walls")
    world, fld = world_and_field(sc, need_field=True)
    return sc, world, fld, maximin_upper_bound(sc, yaw_bins=256, subdivision=2)


def _trig(coef, y):
    """``a_0 + sum_m a_m cos(m y) + b_m sin(m y)``; coef (2 degree + 1,)."""
    n = (len(coef) - 1) // 2
    m = np.arange(1, n + 1)
    return coef[0] + np.cos(np.multiply.outer(y, m)) @ coef[1 : n + 1] + np.sin(np.multiply.outer(y, m)) @ coef[n + 1 :]


@settings(max_examples=60, deadline=None)
@given(degree=st.integers(0, 6), bins=st.sampled_from([64, 100, 256]), seed=st.integers(0, 2**31 - 1))
@pytest.mark.slow
def test_yaw_interval_bounds_cover_the_interior(degree, bins, seed):
    """Random trigonometric polynomials: the bound is above the maximum over each interval
    (sampled 200 times inside it), and it exceeds the larger endpoint by exactly the slack."""
    coef = np.random.default_rng(seed).normal(size=(2 * degree + 1, 3))
    y = 2 * math.pi * np.arange(bins) / bins
    V = np.stack([_trig(c, y) for c in coef.T], axis=1)  # (bins, 3)
    bounds, slack = yaw_interval_bounds(V, degree)
    f = np.linspace(0.0, 1.0, 200)
    inside = np.stack([_trig(c, (y[:, None] + f[None, :] * 2 * math.pi / bins).ravel()).reshape(bins, -1).max(axis=1)
                       for c in coef.T], axis=1)  # fmt: skip
    assert np.all(inside <= bounds)
    np.testing.assert_allclose(bounds - np.maximum(V, np.roll(V, -1, axis=0)), np.broadcast_to(slack, V.shape))
    if degree == 0:
        np.testing.assert_array_equal(slack, 0.0)


def test_yaw_interval_bounds_refuses_coarse_bins():
    with pytest.raises(ValueError, match="yaw_bins: 16 intervals are too coarse for degree 6"):
        yaw_interval_bounds(np.zeros((16, 1)), 6)
    yaw_interval_bounds(np.zeros((16, 1)), 2)  # q = 4 (pi/8)^2 / 8 = 0.077


@pytest.mark.slow
def test_field_metric_is_a_trig_polynomial_of_the_visibility_degree(two_walls):
    """The bound's premise at voxel centres of the harmonic (degree 6) two-walls field: a fine
    yaw sampling of the metric stays below the interval bounds of a 64-yaw sampling."""
    sc, _, fld, _ = two_walls
    assert fld.visibility.degree == 6
    R_bc = np.asarray(sc.camera.mount())
    rng = np.random.default_rng(0)
    idx = rng.integers(0, np.asarray(fld.shape), size=(20, 3))
    C = np.asarray(fld.lower) + (idx + 0.5) * fld.voxel_size
    K, fine = 64, 32

    def values(yaws):
        R = yaw_to_matrix(np.repeat(yaws, len(C)), R_bc)
        return np.asarray(fld.metric(np.tile(C, (len(yaws), 1)), R, metric=sc.objective.metric,
                                     interpolation="trilinear", outside="clip")).reshape(len(yaws), len(C))  # fmt: skip

    V = values(2 * math.pi * np.arange(K) / K)
    bounds, _ = yaw_interval_bounds(V, 6)
    W = values(2 * math.pi * np.arange(K * fine) / (K * fine)).reshape(K, fine, len(C))
    assert np.all(W.max(axis=1) <= bounds)
    # the slack is needed: without it some interval maxima lie above both endpoints
    assert np.any(W.max(axis=1) > yaw_interval_bounds(V, 0)[0])


def test_chain_joins_boxes_that_touch_at_a_corner():
    """3 x 3 x 1 cells, 1 yaw interval: high only on the diagonal, which touches at corners."""
    U = np.ones(9)
    U[[0, 4, 8]] = 10.0
    dims = np.array([3, 3, 1], np.int64)
    assert maximin._cell_bound_bottleneck(U, np.argsort(-U, kind="stable"), dims, 0, 8) == 10.0
    U[4] = 2.0
    assert maximin._cell_bound_bottleneck(U, np.argsort(-U, kind="stable"), dims, 0, 8) == 2.0


def test_chain_wraps_the_yaw():
    """One cell, 4 yaw intervals: from interval 0 to interval 2 through 3 (wrapping) when 1 is low."""
    U = np.array([5.0, 1.0, 6.0, 4.0])
    dims = np.array([1, 1, 1], np.int64)
    assert maximin._cell_bound_bottleneck(U, np.argsort(-U, kind="stable"), dims, 0, 2) == 4.0


@pytest.mark.slow
def test_bound_brackets_the_lattice(two_walls):
    sc, _, fld, bound = two_walls
    assert bound.message == "" and bound.metric == sc.objective.metric
    assert bound.yaw_bins == 256 and bound.yaw_degree == 6 and bound.subdivision == 2
    assert bound.nodes == bound.cells * 256
    lattice = maximin_path(sc, yaw_bins=64)
    assert lattice.value <= bound.value
    R_bc = np.asarray(sc.camera.mount())
    own = [float(fld.metric(np.asarray(p.position), np.asarray(p.rotation()) @ R_bc, metric=sc.objective.metric,
                            interpolation="trilinear", outside="clip")) for p in (sc.start, sc.goal)]  # fmt: skip
    assert bound.value <= min(own)
    # a measured bracket (two_walls: lattice 5.76e5, bound 6.39e5): not vacuous
    assert bound.value < 0.5 * min(own)
    # the grid is the voxel centres and the midpoints between them: 2 x (voxels - 1) cells per axis at most
    assert bound.cells <= np.prod([2 * (n - 1) for n in fld.shape])


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), waypoints=st.integers(0, 3), turns=st.integers(-2, 2))
@pytest.mark.slow
def test_no_sampled_path_beats_the_bound(two_walls, seed, waypoints, turns):
    """Random paths start -> waypoints -> goal in the bounds, yaw through random values (and
    ``turns`` extra turns), sampled so finely that consecutive samples lie in touching
    cell x interval boxes: then even the sampled minimum cannot exceed the bound."""
    sc, _, fld, bound = two_walls
    problem = problem_from_scenario(sc)
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(problem.lower), np.asarray(problem.upper)
    pts = np.vstack([sc.start.position, lo + rng.random((waypoints, 3)) * (hi - lo), sc.goal.position])
    yaw_of = [math.atan2(p.rotation()[1, 0], p.rotation()[0, 0]) for p in (sc.start, sc.goal)]
    yaws = np.r_[yaw_of[0], rng.uniform(-math.pi, math.pi, waypoints), yaw_of[1] + 2 * math.pi * turns]
    step_p, step_y = 0.25 * fld.voxel_size, 0.25 * 2 * math.pi / bound.yaw_bins
    P, Y = [], []
    for a in range(len(pts) - 1):
        n = int(max(np.linalg.norm(pts[a + 1] - pts[a]) / step_p, abs(yaws[a + 1] - yaws[a]) / step_y)) + 2
        f = np.linspace(0.0, 1.0, n)[:-1]
        P.append(pts[a] + f[:, None] * (pts[a + 1] - pts[a]))
        Y.append(yaws[a] + f * (yaws[a + 1] - yaws[a]))
    P, Y = np.vstack(P + [pts[-1:]]), np.concatenate(Y + [yaws[-1:]])
    m = fld.metric(P, yaw_to_matrix(Y, np.asarray(sc.camera.mount())), metric=sc.objective.metric,
                   interpolation="trilinear", outside="clip")  # fmt: skip
    assert m.min() <= bound.value


@pytest.mark.slow
def test_the_lattice_path_resampled_does_not_beat_the_bound(two_walls):
    """The lattice's best path (the best path we know), densified: its minimum is below the bound.
    (Its in-place turns between yaw bins dip slightly below the lattice value: 1.087e6 vs 1.100e6,
    1.2 %, with the non-negative default visibility; 0.6 % with the signed one.)"""
    sc, _, fld, bound = two_walls
    res = maximin_path(sc, yaw_bins=64)
    f = np.linspace(0.0, 1.0, 9)[:-1]
    P = (res.positions[:-1, None, :] + f[None, :, None] * np.diff(res.positions, axis=0)[:, None, :]).reshape(-1, 3)
    Y = (res.yaws[:-1, None] + f[None, :] * np.diff(res.yaws)[:, None]).ravel()
    m = fld.metric(P, yaw_to_matrix(Y, np.asarray(sc.camera.mount())), metric=sc.objective.metric,
                   interpolation="trilinear", outside="clip")  # fmt: skip
    assert 0.98 * res.value <= m.min() <= bound.value


@pytest.mark.slow
def test_non_scalar_metric_has_no_bound():
    sc = load("two_walls")
    sc = dataclasses.replace(sc, objective=dataclasses.replace(sc.objective, metric="min_eig"))
    res = maximin_upper_bound(sc)
    assert math.isnan(res.value) and "scalar kernel" in res.message


@pytest.mark.parametrize("kwargs, name", [({"yaw_bins": 15}, "yaw_bins"), ({"yaw_bins": 16.0}, "yaw_bins"),
                                          ({"yaw_bins": True}, "yaw_bins"), ({"yaw_bins": "256"}, "yaw_bins"),
                                          ({"subdivision": 0}, "subdivision"), ({"subdivision": 2.0}, "subdivision")])
def test_bad_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name):
        maximin_upper_bound("two_walls", **kwargs)


@pytest.fixture(scope="module")
def two_walls_cells(two_walls):
    sc, _, fld, bound = two_walls
    problem = problem_from_scenario(sc)
    cells = maximin.cell_bounds(fld, sc.objective.metric, np.asarray(sc.camera.mount()), problem.lower,
                                problem.upper, bound.yaw_bins, bound.subdivision)  # fmt: skip
    return sc, fld, problem, cells


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
@pytest.mark.slow
def test_every_pose_is_below_its_box_bound(two_walls_cells, seed):
    """Random poses in the planning bounds (some beyond the outer voxel centres, where the field
    is clipped): the metric is at most its cell x interval box's bound; and at voxel centres, at
    the interval ends, the box bound is within the yaw slack of the metric's largest corner."""
    sc, fld, problem, cells = two_walls_cells
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(problem.lower), np.asarray(problem.upper)
    P = lo + rng.random((2000, 3)) * (hi - lo)
    Y = rng.uniform(-3 * math.pi, 3 * math.pi, 2000)
    m = fld.metric(P, yaw_to_matrix(Y, np.asarray(sc.camera.mount())), metric=sc.objective.metric,
                   interpolation="trilinear", outside="clip")  # fmt: skip
    U = cells.bounds.reshape(-1)[cells.nodes(P, Y)]
    assert np.all(m <= U)
    assert cells.bounds.shape == (cells.bounds.shape[0], *cells.dims)


def test_box_bound_is_the_largest_corner(two_walls_cells):
    """Box (0, 0, 0) at yaw interval 0: the largest of its 8 grid corners' interval bounds (the
    aggregation the trilinear argument needs, and no more)."""
    sc, fld, _, cells = two_walls_cells
    K = cells.bounds.shape[0]
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)]) + cells.c0
    C = cells.first + cells.step * corners
    R = yaw_to_matrix(np.repeat([0.0, 2 * math.pi / K], 8), np.asarray(sc.camera.mount()))
    v = np.asarray(fld.metric(np.tile(C, (2, 1)), R, metric=sc.objective.metric, interpolation="trilinear",
                              outside="clip")).reshape(2, 8)  # fmt: skip
    top = v.max(axis=0)  # per corner: the larger interval end
    assert top.max() <= cells.bounds[0, 0, 0, 0] <= top.max() + cells.slack.max()


@pytest.mark.slow
def test_default_resolution_fits_the_node_budget(two_walls):
    """Both None: the first of BOUND_RESOLUTIONS within MAX_BOUND_NODES (two walls: the finest);
    one None: its fallback."""
    sc = two_walls[0]
    res = maximin_upper_bound(sc)
    assert (res.yaw_bins, res.subdivision) == maximin.BOUND_RESOLUTIONS[0]
    assert res.nodes <= maximin.MAX_BOUND_NODES
    one = maximin_upper_bound(sc, yaw_bins=64)
    assert (one.yaw_bins, one.subdivision) == (64, 1)


def test_too_many_nodes(two_walls, monkeypatch):
    monkeypatch.setattr(maximin, "MAX_BOUND_NODES", 1000)
    with pytest.raises(ValueError, match=r"yaw_bins: \d+ cells x 256 intervals = \d+ nodes, more than 1000"):
        maximin_upper_bound(two_walls[0], yaw_bins=256, subdivision=1)
    # the default picks the coarsest, which does not fit either: the same error, not a hang
    with pytest.raises(ValueError, match="more than 1000"):
        maximin_upper_bound(two_walls[0])
