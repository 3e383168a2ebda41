"""Max-min reorientation of a planned path's headings (planner.sampling.reorient)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from field.rotations import quat_wxyz_to_matrix, xyzw_to_wxyz, yaw_to_matrix
from planner import PlanOptions, plan_problem
from planner.sampling.objective import EdgeEvaluator, ThresholdShaping
from planner.sampling.reorient import REORIENT_BINS, best_offsets, reorient_path
from planner.sampling.spaces import SE3Space, XYZYawSpace
from planner.sampling.validity import Validity
from tests.planner.problems import toy_problem, tradeoff_problem


def _brute_force(M, cost, turn_bins, penalty):
    """(bottleneck, best secondary cost) over every offset sequence with ends at 0."""
    K, B = M.shape
    best = (-math.inf, math.inf)
    for mid in itertools.product(range(B), repeat=K - 2):
        seq = (0, *mid, 0)
        steps = [min((b - a) % B, (a - b) % B) for a, b in zip(seq[:-1], seq[1:])]
        if max(steps) > turn_bins:
            continue
        bott = min(M[k, j] for k, j in enumerate(seq))
        sec = sum(cost[k, j] for k, j in enumerate(seq)) + penalty * sum(steps)
        if bott > best[0] or (bott == best[0] and sec < best[1]):
            best = (bott, sec)
    return best


def _score(M, cost, seq, penalty):
    B = M.shape[1]
    steps = [min((b - a) % B, (a - b) % B) for a, b in zip(seq[:-1], seq[1:])]
    return min(M[k, j] for k, j in enumerate(seq)), sum(cost[k, j] for k, j in enumerate(seq)) + penalty * sum(steps), max(steps)


@settings(max_examples=60, deadline=None)
@given(K=st.integers(3, 5), B=st.integers(3, 6), turn=st.integers(0, 2), seed=st.integers(0, 2**31 - 1),
       ties=st.booleans())
def test_best_offsets_equals_brute_force(K, B, turn, seed, ties):
    rng = np.random.default_rng(seed)
    M = rng.integers(0, 4, size=(K, B)).astype(float) if ties else rng.normal(size=(K, B))
    cost = rng.uniform(0.0, 1.0, size=(K, B))
    penalty = 0.01
    seq, bott = best_offsets(M, cost, turn, penalty)
    want = _brute_force(M, cost, turn, penalty)
    got = _score(M, cost, seq.tolist(), penalty)
    assert seq[0] == 0 and seq[-1] == 0
    assert got[2] <= turn
    assert bott == want[0] == got[0]
    assert got[1] == pytest.approx(want[1], abs=1e-12)


def test_best_offsets_never_below_zero_offsets():
    """The all-zero sequence is a candidate, so the bottleneck is at least its minimum."""
    rng = np.random.default_rng(1)
    for _ in range(50):
        M = rng.normal(size=(40, 12))
        M[rng.random(M.shape) < 0.2] = -np.inf
        M[:, 0] = rng.normal(size=40)
        seq, bott = best_offsets(M, np.zeros_like(M), 1, 0.0)
        assert bott >= M[:, 0].min()
        assert bott == M[np.arange(40), seq].min()


def test_yaw_offset_golden_and_matrices():
    # xyz_yaw: wraps to [-pi, pi)
    c = XYZYawSpace.yaw_offset(np.array([[1.0, 2.0, 3.0, math.pi - 0.1]]), np.array([0.2]))
    np.testing.assert_allclose(c, [[1.0, 2.0, 3.0, -math.pi + 0.1]], atol=1e-12)
    # se3: q <- q_z(delta) q, i.e. R <- Rz(delta) R (golden: identity turned by 90 deg)
    c = SE3Space.yaw_offset(np.array([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]]), np.array([math.pi / 2]))
    np.testing.assert_allclose(c[0, 3:], [0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)], atol=1e-12)
    rng = np.random.default_rng(0)
    q = rng.normal(size=(20, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    coords = np.column_stack([rng.normal(size=(20, 3)), q])
    delta = rng.uniform(-4, 4, size=20)
    out = SE3Space.yaw_offset(coords, delta)
    Rz = yaw_to_matrix(delta, np.eye(3))
    R0 = quat_wxyz_to_matrix(xyzw_to_wxyz(coords[:, 3:]))
    np.testing.assert_allclose(quat_wxyz_to_matrix(xyzw_to_wxyz(out[:, 3:])), Rz @ R0, atol=1e-12)
    np.testing.assert_array_equal(out[:, :3], coords[:, :3])


def _opts(**kw):
    base = dict(planner="rrtstar", time_limit=30.0, max_iterations=200, seed=3, information_weight=1.0)
    base.update(kw)
    return PlanOptions(**base)


@pytest.mark.parametrize("space", ["xyz_yaw", "se3"])
@pytest.mark.slow
def test_reorientation_keeps_positions_and_raises_the_minimum(space):
    problem = tradeoff_problem(n_landmarks=1200, voxel_size=0.5)
    off = plan_problem(problem, _opts(space=space, reorient=False))
    on = plan_problem(problem, _opts(space=space, reorient=True))
    assert off.solved and on.solved
    assert on.stats["reorient_applied"], on.stats["reorient_reason"]
    assert "reorient_applied" not in off.stats
    # same planner run (reorientation is post-processing): same length, same ends
    assert on.iterations == off.iterations
    assert on.path_length == pytest.approx(off.path_length, rel=1e-9)
    np.testing.assert_allclose(on.positions[[0, -1]], off.positions[[0, -1]], atol=1e-12)
    np.testing.assert_allclose(on.rotations[[0, -1]], off.rotations[[0, -1]], atol=1e-9)
    # every new sample lies on the planned polyline (positions unchanged, only headings)
    seg_a, seg_b = off.positions[:-1], off.positions[1:]
    d = seg_b - seg_a
    t = np.clip(np.einsum("kij,ij->ki", on.positions[:, None] - seg_a[None], d)
                / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)[None], 0.0, 1.0)
    dist = np.linalg.norm(on.positions[:, None] - (seg_a[None] + t[..., None] * d[None]), axis=2).min(axis=1)
    assert dist.max() < 1e-9
    assert on.information_min >= off.information_min
    if space == "xyz_yaw":  # the toy's planned headings are improvable (se3: pitch and roll limit it)
        assert on.information_min > 1.2 * off.information_min
    assert on.stats["reorient_min_after"] == pytest.approx(on.information_min)


@pytest.mark.slow
def test_reorientation_off_when_length_only_or_table_space():
    problem = tradeoff_problem(n_landmarks=600, voxel_size=0.5)
    r = plan_problem(problem, _opts(information_weight=0.0))
    assert r.stats["reorient_applied"] is False and "information_weight is 0" in r.stats["reorient_reason"]
    r = plan_problem(problem, _opts(space="xyz_best_yaw", max_iterations=100))
    assert r.stats["reorient_applied"] is False and "sets the orientation" in r.stats["reorient_reason"]


def test_reorientation_respects_attitude_dependent_validity():
    """A robot that may never face within 25 deg of north: such candidates are rejected."""
    problem = toy_problem(n_landmarks=600, pillar=False, voxel_size=0.5)
    space = XYZYawSpace(problem.lower, problem.upper, problem.R_body_cam)
    metric_fn = problem.metric_backends["field"]("trace")

    def valid_fn(positions, R_world_body):
        return R_world_body[:, 1, 0] < 0.9  # sin(yaw) < 0.9

    step_m = 0.05 * np.linalg.norm(problem.upper - problem.lower)
    ev = EdgeEvaluator(space, metric_fn, ThresholdShaping(1e12), 1.0, 1.0, step_m, 0.05 * 2 * math.pi)
    val = Validity(space, valid_fn, ev.step_m, ev.step_rad)
    free = Validity(space, lambda p, R: np.ones(len(p), bool), ev.step_m, ev.step_rad)
    # ends face east, the middle waypoint faces south (away from the north-wall landmarks)
    wp = np.array([[1.0, 4.0, 1.5, 0.0], [4.0, 4.0, 1.5, -math.pi / 2], [7.0, 4.0, 1.5, 0.0]])
    assert np.all(val.motions_valid(wp[:-1], wp[1:]))
    res = reorient_path(wp, space, val, ev)
    res_free = reorient_path(wp, space, free, ev)
    assert res.applied and res.min_after > res.min_before
    assert np.all(val.valid_coords(res.waypoints))
    assert np.all(val.motions_valid(res.waypoints[:-1], res.waypoints[1:]))
    # without the restriction the best headings face north somewhere: the restriction mattered
    assert res_free.applied and not np.all(val.valid_coords(res_free.waypoints))
    assert res_free.min_after >= res.min_after
    assert res.samples > 10 and res.bins == REORIENT_BINS


def test_reorientation_bad_input():
    with pytest.raises(ValueError, match="planner.reorient"):
        PlanOptions(reorient="yes")
    problem = toy_problem(n_landmarks=100, pillar=False, voxel_size=1.0)
    space = XYZYawSpace(problem.lower, problem.upper, problem.R_body_cam)
    ev = EdgeEvaluator(space, problem.metric_backends["field"]("trace"), ThresholdShaping(1.0), 1.0, 1.0, 0.5, 0.3)
    val = Validity(space, None, ev.step_m, ev.step_rad)
    for bad in (np.zeros((1, 4)), np.zeros((3, 7)), np.array([[1.0, 1, 1, 0], [2.0, 2, np.nan, 0]])):
        with pytest.raises(ValueError, match="waypoints"):
            reorient_path(bad, space, val, ev)


def test_reorientation_bounds_the_grid_of_a_long_path(monkeypatch):
    """A path that would need more than REORIENT_MAX_SAMPLES samples is resampled coarser."""
    import planner.sampling.reorient as ro

    monkeypatch.setattr(ro, "REORIENT_MAX_SAMPLES", 50)
    problem = toy_problem(n_landmarks=300, pillar=False, voxel_size=0.5)
    space = XYZYawSpace(problem.lower, problem.upper, problem.R_body_cam)
    ev = EdgeEvaluator(space, problem.metric_backends["field"]("trace"), ThresholdShaping(1e12), 1.0, 1.0, 0.5,
                       0.05 * 2 * math.pi)  # fmt: skip
    val = Validity(space, None, ev.step_m, ev.step_rad)
    wp = np.array([[1.0, 4.0, 1.5, 0.0], [4.0, 4.0, 1.5, -math.pi / 2], [7.0, 4.0, 1.5, 0.0]])  # 6 m
    res = reorient_path(wp, space, val, ev)
    assert 50 <= res.samples <= 53  # 6 m / 50 = 0.12 m spacing (plus the joints), not 60 at 0.1 m
