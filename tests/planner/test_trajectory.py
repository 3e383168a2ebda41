"""Trajectory optimization (planner.trajectory.optimize, scenes.distance, `python -m planner optimize`)."""

import csv
import dataclasses
import hashlib
import io
import json

import numpy as np
import pytest
import yaml

from field.rotations import quat_wxyz_to_matrix, yaw_to_matrix
from planner.api import example_scenarios, load
from planner.api import world_and_field as _world_and_field
from planner.cli import main
from planner.trajectory.optimize import (
    BSpline,
    TrajectoryCost,
    dense_collision_check,
    field_metric_grad,
    optimize_trajectory,
    pointcloud_metric_grad,
)
from scenes import ScenarioError
from scenes.distance import distance_field


@pytest.fixture(scope="module")
def room():
    sc = load("room")
    world, fld = _world_and_field(sc, need_field=True)
    return sc, world, fld, distance_field(world, pitch=0.1)


def _cost(room, y=3.6, z=1.2, spec_changes=None, n=12):
    sc, world, fld, sdf = room
    spec = dataclasses.replace(sc.trajectory, **(spec_changes or {}))
    start = np.array([1.0, y, z, 0.3])
    goal = np.array([9.0, y, z, 1.2])
    cost = TrajectoryCost(start, goal, n, 12.0, 80, field_metric_grad(fld, sc.objective.metric), sdf,
                          world.collision.bounding_radius + spec.clearance, world.bounds[0], world.bounds[1], spec,
                          threshold=6e6, R_body_cam=sc.camera.mount(), length_ref=8.0)
    rng = np.random.default_rng(3)
    f = np.linspace(0, 1, n)[3:-3, None]
    x = (start + f * (goal - start) + rng.normal(0, [0.3, 0.3, 0.1, 0.3], (n - 6, 4))).ravel()
    return cost, x


def _check_gradient(cost, x, term, eps=1e-6, rtol=2e-4):
    vals, g = cost.terms(x, [term])
    assert vals[term] != 0, term  # the term is active at the test point
    rng = np.random.default_rng(7)
    for _ in range(3):
        v = rng.normal(size=x.shape)
        fp = cost.terms(x + eps * v, [term])[0][term]
        fm = cost.terms(x - eps * v, [term])[0][term]
        fd = (fp - fm) / (2 * eps)
        assert g @ v == pytest.approx(fd, rel=rtol, abs=1e-9 * max(1.0, abs(vals[term]))), term


@pytest.mark.parametrize("term", ["smoothness", "yaw_smoothness", "information", "min_information",
                                  "information_gain"])
@pytest.mark.slow
def test_gradients_match_central_differences(room, term):
    cost, x = _cost(room, spec_changes={"information_gain_weight": 50.0})
    if term == "information_gain":
        vals, _ = cost.terms(x, [term])
        assert vals[term] < 0  # a reward: -mean log(1 + m / |threshold|) with m > 0 somewhere
    _check_gradient(cost, x, term)


def test_information_gain_term_closed_form(room):
    cost, x = _cost(room, spec_changes={"information_gain_weight": 7.0})
    sc, world, fld, sdf = room
    P, _, Rc = cost.poses(cost.control_points(x))
    m = fld.metric(P, Rc, metric=sc.objective.metric, interpolation="trilinear", outside="clip")
    expected = -7.0 * np.mean(np.log1p(np.maximum(m, 0.0) / 6e6))
    assert cost.terms(x, ["information_gain"])[0]["information_gain"] == pytest.approx(expected, rel=1e-12)


def test_collision_gradient(room):
    # through the furniture box [3, 2.6, 0] - [4, 3.4, 1]
    cost, x = _cost(room, y=3.0, z=0.9)
    _check_gradient(cost, x, "collision")


def test_limits_gradient(room):
    cost, x = _cost(room, spec_changes={"max_speed": 0.3, "max_acceleration": 0.05})
    _check_gradient(cost, x, "limits")


def test_total_gradient(room):
    cost, x = _cost(room, y=3.0, z=0.9, spec_changes={"max_speed": 0.3})
    f, g = cost(x)
    v = np.random.default_rng(1).normal(size=x.shape)
    eps = 1e-6
    fd = (cost(x + eps * v)[0] - cost(x - eps * v)[0]) / (2 * eps)
    assert g @ v == pytest.approx(fd, rel=2e-4)


def test_bspline_clamped_ends_and_derivatives():
    n = 9
    u = np.linspace(0, n - 3, 301)
    s = BSpline(n, u)
    C = np.random.default_rng(0).normal(size=(n, 2))
    C[:3] = C[0]
    C[-3:] = C[-1]
    P, V, A = (s.basis(k) @ C for k in (0, 1, 2))
    assert np.allclose(P[0], C[0]) and np.allclose(P[-1], C[-1])
    assert np.allclose(V[[0, -1]], 0) and np.allclose(A[[0, -1]], 0)
    du = u[1] - u[0]
    assert np.allclose(np.gradient(P, du, axis=0)[5:-5], V[5:-5], atol=1e-3)
    assert np.allclose(np.gradient(V, du, axis=0)[5:-5], A[5:-5], atol=0.1)  # jerk jumps at knots


def test_bspline_banded_kernels_equal_the_sparse_basis():
    rng = np.random.default_rng(4)
    n = 11
    u = np.r_[0.0, rng.uniform(0, n - 3, 200), n - 3, 1.0, 2.0]  # ends and knots included
    s = BSpline(n, u)
    C = rng.normal(size=(n, 4))
    Gs = rng.normal(size=(len(u), 4))
    for k in (0, 1, 2):
        B = s.basis(k).toarray()
        assert np.allclose(s.apply(k, C), B @ C, rtol=0, atol=1e-13)
        G = np.ones((n, 4))
        s.adjoint(k, Gs, G)
        assert np.allclose(G, 1.0 + B.T @ Gs, rtol=0, atol=1e-12)


def test_distance_query_kernel_equals_numpy_reference(room):
    sc, world, fld, sdf = room
    rng = np.random.default_rng(5)
    lo = sdf.lower
    hi = sdf.lower + sdf.pitch * (np.array(sdf.shape) - 1)
    p = lo - 1.0 + rng.random((500, 3)) * (hi - lo + 2.0)  # outside the grid on some axes too
    nodes = lo + sdf.pitch * rng.integers(0, np.array(sdf.shape), (50, 3))  # exactly on nodes / faces
    p = np.concatenate([p, nodes, [hi, lo]])
    d, g = sdf.query(p)
    d_ref, g_ref = sdf.query_reference(p)
    assert np.allclose(d, d_ref, rtol=0, atol=1e-12)
    assert np.allclose(g, g_ref, rtol=0, atol=1e-10)
    assert (g[(p < lo) | (p > hi)] == 0).all()


def test_distance_field_value_and_gradient(room):
    sc, world, fld, sdf = room
    rng = np.random.default_rng(0)
    lo, hi = world.bounds
    p = lo + rng.random((200, 3)) * (hi - lo)
    d, g = sdf.query(p)
    exact = world.collision.clearance(p)
    assert np.abs(d - exact).max() < 0.1  # trilinear between exact node values
    eps = 1e-6
    for a in range(3):
        e = np.zeros(3)
        e[a] = eps
        fd = (sdf.query(p + e)[0] - sdf.query(p - e)[0]) / (2 * eps)
        assert np.allclose(g[:, a], fd, atol=1e-5)


def test_pointcloud_finite_difference_gradient():
    def metric_fn(P, R):
        z = R[:, :, 2]
        return P[:, 0] ** 2 + 3 * P[:, 1] * P[:, 2] + np.arctan2(z[:, 1], z[:, 0]) * 5.0

    from field.rotations import yaw_to_matrix

    mount = load("room").camera.mount()
    P = np.random.default_rng(0).normal(size=(5, 3))
    yaw = np.linspace(-1, 1, 5)
    R = yaw_to_matrix(yaw, mount)
    m, dp, dyaw = pointcloud_metric_grad(metric_fn, mount)(P, R)
    assert np.allclose(m, metric_fn(P, R))
    assert np.allclose(dp, np.stack([2 * P[:, 0], 3 * P[:, 2], 3 * P[:, 1]], 1), atol=1e-6)
    # the optical axis of the forward mounting turns with the yaw: d(azimuth)/d(yaw) = 1
    assert np.allclose(dyaw, 5.0, atol=1e-6)


def test_dense_check_rejects_a_colliding_path(room):
    sc, world, fld, sdf = room
    P = np.stack([np.linspace(2, 5, 61), np.full(61, 3.0), np.full(61, 0.8)], 1)
    ok, why = dense_collision_check(world.collision, P, np.broadcast_to(np.eye(3), (61, 3, 3)))
    assert not ok and "densely checked poses" in why


def _corridor_no_collision_cost(tmp_path):
    raw = yaml.safe_load(open(example_scenarios()["corridor_l"]).read())
    raw["trajectory"] = {"init": "straight", "collision_weight": 0.0, "max_iterations": 5}
    p = tmp_path / "corridor_l.yaml"
    p.write_text(yaml.safe_dump(raw))
    return p


@pytest.mark.slow
def test_colliding_result_is_not_solved(tmp_path):
    p = _corridor_no_collision_cost(tmp_path)
    r = optimize_trajectory(p)
    assert not r.solved and r.status == "in_collision" and "collision" in r.message
    assert main(["optimize", str(p), "--out", str(tmp_path / "out"), "--no-plot"]) == 2
    assert json.loads((tmp_path / "out" / "result.json").read_text())["solved"] is False


@pytest.mark.slow
def test_straight_init_is_reproducible():
    a = optimize_trajectory("room", init="straight", max_iterations=10)
    b = optimize_trajectory("room", init="straight", max_iterations=10)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.rotations, b.rotations)
    assert a.cost == b.cost


@pytest.mark.slow
def test_optimize_problem_is_the_scenario_free_seam():
    """optimize_trajectory is a thin layer: optimize_problem on the scenario's problem, options
    and RRT* objective gives the same trajectory; the options validate as the YAML does."""
    from planner.api import options_from_scenario, problem_from_scenario
    from planner.trajectory.optimize import optimize_problem
    from planner.trajectory.options import TrajectoryOptions

    sc = load("room")
    a = optimize_trajectory(sc, init="straight", max_iterations=10)
    world, _ = _world_and_field(sc, need_field=False)
    options = TrajectoryOptions.from_dict({"init": "straight", "max_iterations": 10})
    assert options == sc.trajectory.replace(init="straight", max_iterations=10)
    b = optimize_problem(problem_from_scenario(sc), options, options_from_scenario(sc), collision=world.collision,
                         distance_fn=lambda pitch: distance_field(world, pitch=pitch))
    assert b.solved == a.solved and b.init == "straight" and b.name == sc.name and b.scenario is None
    assert np.allclose(b.positions, a.positions, rtol=0, atol=1e-6)  # yaws from quaternions: rounding only
    with pytest.raises(ScenarioError, match=r"^trajectory\.max_speed: must be > 0"):
        options.replace(max_speed=0.0)
    with pytest.raises(ScenarioError, match=r"^trajectory\.init: expected one of \['rrtstar', 'straight', 'maximin'\]"):
        TrajectoryOptions.from_dict({"init": "rrt"})
    with pytest.raises(ValueError, match=r"^trajectory\.init: 'maximin' needs the lattice max-min path"):
        optimize_problem(problem_from_scenario(sc), options, options_from_scenario(sc), collision=world.collision,
                         init="maximin")


@pytest.mark.slow
def test_maximin_init_starts_from_the_lattice_path():
    from planner.trajectory.maximin import maximin_path

    sc = load("room")
    mm = maximin_path(sc)
    r = optimize_trajectory(sc, init="maximin")
    assert r.solved, r.message
    assert r.init == "maximin" and r.stats["maximin_value"] == mm.value
    # the initial guess is the lattice path resampled every <= 5 cm: same ends; the staircase's
    # corners are cut by the resampling, so slightly shorter (in-place turns add no length)
    assert np.allclose(r.initial_positions[0], mm.positions[0]) and np.allclose(r.initial_positions[-1], mm.positions[-1])
    assert 0.99 * mm.path_length <= r.initial_path_length <= mm.path_length + 1e-9
    assert np.allclose(r.positions[0], sc.start.position) and np.allclose(r.positions[-1], sc.goal.position)
    # the continuation holds for every initial guess: the minimum does not fall below the guess's
    assert r.information_min >= r.initial_information_min or r.stats["rounds"] == sc.trajectory.max_rounds


@pytest.mark.slow
def test_room_end_to_end_and_save(tmp_path):
    sc = load("room")
    r = optimize_trajectory(sc, seed=1)
    assert r.solved, r.message
    assert np.allclose(r.positions[0], sc.start.position) and np.allclose(r.positions[-1], sc.goal.position)
    assert np.allclose(r.body_rotations[0], sc.start.rotation(), atol=1e-9)
    assert np.allclose(r.body_rotations[-1], sc.goal.rotation(), atol=1e-9)
    assert r.max_speed <= sc.trajectory.max_speed * (1 + 1e-5)
    assert r.max_acceleration <= sc.trajectory.max_acceleration * (1 + 1e-5)
    assert r.information_min >= r.initial_information_min
    assert np.all(np.diff(r.times) > 0) and r.times[-1] == pytest.approx(r.duration)
    # save over an earlier `run` result: one run per folder
    from planner.results.result import write_run_folder

    out = tmp_path / "res"
    write_run_folder(out, {"path.csv": b"stale", "plan.png": b"stale"}, {"seed": 0})  # an earlier `run`
    r.save(out, force=True)  # replacing an earlier run needs force
    names = sorted(p.name for p in out.iterdir())
    assert names == ["result.json", "scenario.yaml", "trajectory.csv", "trajectory.png"]
    meta = json.loads((out / "result.json").read_text())
    for name, digest in meta["files"].items():
        assert hashlib.sha256((out / name).read_bytes()).hexdigest() == digest
    assert meta["solved"] and meta["run_id"] and set(meta["cost"]) >= {"smoothness", "information", "collision"}
    rows = list(csv.reader(io.StringIO((out / "trajectory.csv").read_text())))
    assert rows[0] == ["t", "x", "y", "z", "cam_qw", "cam_qx", "cam_qy", "cam_qz", "body_qw", "body_qx", "body_qy",
                       "body_qz", "information"] and len(rows) == len(r.times) + 1  # fmt: skip
    a = np.array(rows[1:], dtype=float)
    assert np.allclose(np.linalg.norm(a[:, 4:8], axis=1), 1.0, atol=1e-7)
    np.testing.assert_allclose(quat_wxyz_to_matrix(a[:, 8:12]), r.body_rotations, atol=1e-7)  # the body attitude
    np.testing.assert_allclose(a[:, 12], r.information, rtol=1e-8)


def test_cli_exit_codes(tmp_path, capsys):
    assert main(["optimize", "room", "--out", str(tmp_path / "a"), "--init", "straight", "--max-iterations", "5",
                 "--no-plot"]) == 0
    assert (tmp_path / "a" / "trajectory.csv").exists()
    assert main(["optimize", "no_such_scenario.yaml", "--out", str(tmp_path / "b")]) == 1
    assert main(["optimize", "room", "--out", str(tmp_path / "c"), "--seed", "-1"]) == 1
    assert main(["optimize", "room", "--out", str(tmp_path / "c"), "--max-iterations", "0"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: trajectory.max_iterations")
    (tmp_path / "file").write_text("x")
    assert main(["optimize", "room", "--out", str(tmp_path / "file")]) == 1


def test_bad_input_names_the_key():
    with pytest.raises(ScenarioError, match=r"^trajectory\.max_speed: must be > 0"):
        optimize_trajectory("room", max_speed=-1.0)
    with pytest.raises(ValueError, match="unknown override"):
        optimize_trajectory("room", speed=1.0)
    with pytest.raises(ValueError, match="trajectory.init"):
        optimize_trajectory("room", init="rrt")
    with pytest.raises(ValueError, match="backend"):
        optimize_trajectory("room", backend="mesh")
    raw = yaml.safe_load(open(example_scenarios()["room"]).read())
    raw["trajectory"] = {"max_acceleration": "fast"}
    from planner.worlds import scenario_from_dict

    with pytest.raises(ScenarioError, match=r"^trajectory\.max_acceleration: expected a number"):
        scenario_from_dict(raw)


def test_benchmark_summary_and_table():
    from benchmarks.trajectory import VARIANTS, markdown, summarize

    rows = []
    for seed in (0, 1):
        for v, mn, length in zip(VARIANTS, (2.0, 3.0, 1.0, 2.5, 2.8), (10.0, 10.5, 9.0, 9.5, 12.0), strict=True):
            rows.append({"scenario": "room", "seed": seed, "variant": v, "solved": True, "information_min": mn,
                         "path_length": length, "loc_median": 0.01, "loc_failure_rate": 0.0,
                         "optimization_time": 1.0, "limits_ok": True})
    s = summarize(rows, {"room": {"ratio_per_iteration": 30.0, "ratio_per_evaluation": 28.0}}, {"room": {"value": 2.5}})
    p = s["room"]["pairs"]
    assert p == {"n": 2, "min_ge_rrtstar": 2, "min_2x_smooth": 2, "length_le_1.5x_smooth": 2,
                 "median_min_ratio_vs_smooth": 3.0, "limits_ok": 2, "loc_median_le_rrtstar": 2,
                 "loc_failure_le_rrtstar": 2}
    assert s["room"]["maximin"]["pairs_2x_above_maximin"] == 0  # 2 x 1.0 <= 2.5
    md = markdown(s)
    assert "| room | opt_rrtstar | 2/2 | 3 |" in md and "30.0x (28.0x)" in md and "| room | opt_maximin | 2/2 | 2.8 |" in md


def _reference_terms(cost, x):
    """The cost terms and gradient in plain numpy (sparse third differences, array expressions):
    the pre-numba implementation, kept as the independent computation of the fused kernels."""
    import math

    import scipy.sparse as sps

    from planner.sampling.objective import THRESHOLD_CAP
    from planner.trajectory.optimize import SOFTMIN_TAU

    C = cost.control_points(x)
    G = np.zeros_like(C)
    out = {}
    sp_, h, T, spl, n = cost.spec, cost.h, cost.duration, cost.spline, cost.n
    D3 = sps.csr_matrix(np.array([[(-1.0, 3.0, -3.0, 1.0)[j - i] if 0 <= j - i < 4 else 0.0 for j in range(n)]
                                  for i in range(n - 3)]))  # fmt: skip
    J = D3 @ C
    k_pos = sp_.smoothness_weight * T**5 / (720.0 * cost.length_ref**2) / h**5
    k_yaw = sp_.yaw_smoothness_weight * T**5 / 720.0 / h**5
    out["smoothness"] = k_pos * np.sum(J[:, :3] ** 2)
    G[:, :3] += 2.0 * k_pos * (D3.T @ J[:, :3])
    out["yaw_smoothness"] = k_yaw * np.sum(J[:, 3] ** 2)
    G[:, 3] += 2.0 * k_yaw * (D3.T @ J[:, 3])
    B0 = spl.basis(0)
    Y = B0 @ C
    P = Y[:, :3]
    _, _, Rc = cost.poses(C)
    gY = np.zeros_like(Y)
    m, dp, dyaw = cost.metric_grad(P, Rc)
    raw = (cost.threshold - m) / cost.scale
    bad = ~np.isfinite(raw)
    delta = np.where(bad, THRESHOLD_CAP, np.clip(np.nan_to_num(raw, nan=THRESHOLD_CAP), 0.0, THRESHOLD_CAP))
    ddm = np.where((~bad) & (raw > 0) & (raw < THRESHOLD_CAP), -1.0 / cost.scale, 0.0)
    S = len(m)
    out["information"] = sp_.information_weight * np.mean(delta**2)
    dJ = sp_.information_weight / S * 2.0 * delta * ddm
    z = delta / SOFTMIN_TAU
    w = np.exp(z - z.max())
    out["min_information"] = sp_.min_information_weight * SOFTMIN_TAU * (z.max() + math.log(w.sum()))
    dJ += sp_.min_information_weight * (w / w.sum()) * ddm
    ok = np.isfinite(m) & (m > 0)
    r = np.where(ok, m, 0.0) / cost.scale
    out["information_gain"] = -sp_.information_gain_weight * np.mean(np.log1p(r))
    dJ += np.where(ok, -sp_.information_gain_weight / S / (1.0 + r) / cost.scale, 0.0)
    gY[:, :3] += dJ[:, None] * np.where(np.isfinite(dp), dp, 0.0)
    gY[:, 3] += dJ * np.where(np.isfinite(dyaw), dyaw, 0.0)
    wc = sp_.collision_weight
    d, gd = cost.sdf.query_reference(P)
    e = np.maximum(cost.radius - d, 0.0)
    lo, hi = np.maximum(cost.lower - P, 0.0), np.maximum(P - cost.upper, 0.0)
    out["collision"] = wc * (np.sum(e**2) + np.sum(lo**2) + np.sum(hi**2))
    gY[:, :3] += -(2.0 * wc * e)[:, None] * gd + 2.0 * wc * (hi - lo)
    G += B0.T @ gY
    wl, val = sp_.limit_weight, 0.0
    for order, lim in ((1, sp_.max_speed), (2, sp_.max_acceleration)):
        V = (spl.basis(order) @ C[:, :3]) / h**order
        e = np.maximum(np.sum(V**2, axis=1) / lim**2 - 1.0, 0.0)
        val += wl * np.sum(e**2)
        G[:, :3] += spl.basis(order).T @ ((wl * 4.0 / lim**2 / h**order) * e[:, None] * V)
    out["limits"] = val
    return out, G[3:-3].ravel()


@pytest.mark.parametrize("case", ["free", "walls_and_bounds", "fast"])
def test_fused_terms_match_numpy_reference(room, case):
    """Every term's value and the total gradient against :func:`_reference_terms`, at points where
    each term is active: the collision and bound excursions (a trajectory through the walls and
    out of the box), the speed and acceleration limits (a short duration)."""
    changes = {"information_gain_weight": 50.0}
    cost, x = _cost(room, spec_changes=changes)
    if case == "walls_and_bounds":
        X = x.reshape(-1, 4)
        X[:, 1] += np.linspace(-6.0, 6.0, len(X))  # y from outside the box to the far wall
        X[:, 2] -= 2.0
        x = X.ravel()
    if case == "fast":
        cost.duration, cost.h = 1.0, 1.0 / (cost.n - 3)
    vals, g = cost.terms(x, [t for t in TrajectoryCost.TERMS])
    ref, g_ref = _reference_terms(cost, x)
    for term, v in ref.items():
        assert vals[term] == pytest.approx(v, rel=1e-11, abs=1e-12), term
    active = {t for t, v in ref.items() if v != 0}
    assert {"smoothness", "information_gain"} <= active
    if case == "walls_and_bounds":
        assert "collision" in active
    if case == "fast":
        assert "limits" in active
    np.testing.assert_allclose(g, g_ref, rtol=1e-9, atol=1e-9 * np.abs(g_ref).max())
    # the one-call cost (the optimizer's): the same total and gradient
    assert cost.fused
    f_fused, g_fused = cost(x)
    assert f_fused == pytest.approx(sum(ref.values()), rel=1e-11)
    np.testing.assert_allclose(g_fused, g_ref, rtol=1e-9, atol=1e-9 * np.abs(g_ref).max())
    fused_terms = cost.cost_terms(x)  # what the optimizer reports, term by term
    assert list(fused_terms) == list(TrajectoryCost.TERMS)
    for term, v in ref.items():
        assert fused_terms[term] == pytest.approx(v, rel=1e-11, abs=1e-12), term


def test_fused_cost_with_a_given_metric_equals_terms(room):
    """The point-cloud backend hands its metric to the one-call cost: the same total and gradient
    as term by term (the same metric calls), at a point where every term is active."""
    from field import PointCloudInformation
    from scenes import camera_visibility, field_normals

    sc, world, fld, sdf = room
    pc = PointCloudInformation(world.landmarks, world.camera_sigma, normals=field_normals(sc, world),
                               perturbation=sc.field.perturbation)
    vis = camera_visibility(sc)
    cost, x = _cost(room, y=3.0, z=0.9, spec_changes={"information_gain_weight": 50.0, "max_speed": 0.3})
    cost.metric_grad = pointcloud_metric_grad(lambda P, R: pc.metric(P, R, vis, metric=sc.objective.metric),
                                              sc.camera.mount())  # fmt: skip
    parts, g_terms = cost.terms(x)
    assert all(parts[t] != 0 for t in TrajectoryCost.TERMS), parts
    f, g = cost(x)
    assert f == pytest.approx(sum(parts.values()), rel=1e-11)
    np.testing.assert_allclose(g, g_terms, rtol=1e-9, atol=1e-9 * np.abs(g_terms).max())
    assert cost.metric_time > 0


def test_fused_cost_follows_attribute_changes_and_rejects_non_finite(room):
    """Setting a weight, the duration or the threshold after construction changes the one-call
    cost as it changes the terms (its packed arguments are rebuilt); a non-finite variable gives
    NaN, not a lookup outside the grids."""
    cost, x = _cost(room, y=3.0, z=0.9)
    f0 = cost(x)[0]
    for name, value in (("spec", dataclasses.replace(cost.spec, min_information_weight=123.0)), ("duration", 3.0),
                        ("h", 3.0 / (cost.n - 3)), ("threshold", 9e6), ("scale", 9e6)):  # fmt: skip
        setattr(cost, name, value)
        parts, g_terms = cost.terms(x)
        f, g = cost(x)
        assert f == pytest.approx(sum(parts.values()), rel=1e-11), name
        np.testing.assert_allclose(g, g_terms, rtol=1e-9, atol=1e-9 * np.abs(g_terms).max())
    assert f != pytest.approx(f0)
    bad = x.copy()
    bad[5] = np.nan
    f, g = cost(bad)
    assert np.isnan(f) and np.isnan(g).all()
    unfused = TrajectoryCost(cost.start, cost.goal, cost.n, cost.duration, len(cost.spline.u), cost.metric_grad,
                             cost.sdf, cost.radius, cost.lower, cost.upper, cost.spec, cost.threshold, cost.R_body_cam,
                             cost.length_ref, fused=False)  # fmt: skip
    assert not unfused.fused and unfused(x)[0] == pytest.approx(sum(unfused.terms(x)[0].values()), rel=0)


@pytest.mark.parametrize("example", ["room", "two_walls"])
def test_yaw_table_equals_the_field_query(room, example):
    """The yaw table (quadratic basis in the room, harmonic degree 6 in two_walls) gives the
    field's metric and its analytic position and yaw gradients at random poses, to rounding;
    and the one-call cost through it equals the one through the field's kernel."""
    from planner.trajectory import _cost_kernels as ck

    if example == "room":
        sc, world, fld, sdf = room
    else:
        sc = load(example)
        world, fld = _world_and_field(sc, need_field=True)
    mg = field_metric_grad(fld, sc.objective.metric)
    mount = sc.camera.mount()
    table, D = mg.yaw_table(mount[:, 2])
    assert D == (2 if example == "room" else 6) and table.shape == (fld.kernel_data.shape[0], 2 * D + 1, 1)
    rng = np.random.default_rng(11)
    S = 200
    lo, hi = np.asarray(fld.lower), np.asarray(fld.upper)
    Y = np.c_[lo - 0.3 + rng.random((S, 3)) * (hi - lo + 0.6), rng.uniform(-7.0, 7.0, S)]  # some outside the box
    m_ref, dp_ref, dyaw_ref = mg(np.ascontiguousarray(Y[:, :3]), yaw_to_matrix(Y[:, 3], mount))
    m, dp, dyaw = np.empty(S), np.empty((S, 3)), np.empty(S)
    ck._yaw_samples(Y, table, np.array(mg.kernel_spec.spec), m, dp, dyaw)
    scale = np.abs(m_ref).max()
    np.testing.assert_allclose(m, m_ref, rtol=1e-9, atol=1e-11 * scale)
    np.testing.assert_allclose(dp, dp_ref, rtol=1e-8, atol=1e-10 * np.abs(dp_ref).max())
    np.testing.assert_allclose(dyaw, dyaw_ref, rtol=1e-8, atol=1e-10 * np.abs(dyaw_ref).max())
    assert np.abs(dyaw_ref).max() > 0 and np.abs(dp_ref).max() > 0
    if example == "room":
        cost, x = _cost(room, y=3.0, z=0.9)
        assert cost._fused[5][ck.I_INFO] == ck.INFO_YAW
        plain = TrajectoryCost(cost.start, cost.goal, cost.n, cost.duration, len(cost.spline.u), cost.metric_grad,
                               cost.sdf, cost.radius, cost.lower, cost.upper, cost.spec, cost.threshold, cost.R_body_cam,
                               cost.length_ref, yaw_table=False)  # fmt: skip
        assert plain._fused[5][ck.I_INFO] == ck.INFO_FIELD
        f1, g1 = cost(x)
        f2, g2 = plain(x)
        assert f1 == pytest.approx(f2, rel=1e-10)
        np.testing.assert_allclose(g1, g2, rtol=1e-8, atol=1e-9 * np.abs(g2).max())


def test_the_one_call_cost_reads_the_fields_kernel_spec(room):
    """The fused cost gets the field as the field's own kernel spec (field.kernel_api): the spec
    array of ``kernel_spec`` and the yaw table on its grid, no field slots of the planner's."""
    from field.kernel_api import kernel_spec
    from planner.trajectory import _cost_kernels as ck

    sc, world, fld, sdf = room
    cost, x = _cost(room)
    ref = kernel_spec(fld, sc.objective.metric, "trilinear")
    table, _D = cost.metric_grad.yaw_table(cost.R_body_cam[:, 2])
    kernel, spec = cost._fused[6], cost._fused[7]
    assert cost._fused[5].shape == (ck.N_FLAGS,) == (2,) and cost._fused[5][ck.I_INFO] == ck.INFO_YAW
    assert kernel is table and spec.tolist() == ref.spec.tolist()


def test_optimizer_runs_with_one_blas_thread(room, monkeypatch):
    """OpenBLAS's spinning workers took numba's cores (field.threads): the L-BFGS-B rounds run
    with BLAS limited to one thread, and the caller's setting is restored afterwards."""
    from threadpoolctl import threadpool_info, threadpool_limits

    import planner.trajectory.optimize

    def blas_threads():
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    seen = []
    real = planner.trajectory.optimize.minimize_lbfgsb

    def spy(*args, **kwargs):
        seen.append(blas_threads())
        return real(*args, **kwargs)

    monkeypatch.setattr(planner.trajectory.optimize, "minimize_lbfgsb", spy)
    with threadpool_limits(limits=2, user_api="blas"):
        before = blas_threads()
        tr = optimize_trajectory(room[0], init="straight", max_iterations=3, max_rounds=1)
        after = blas_threads()
    assert tr.iterations <= 3 and seen
    assert all(t == [1] * len(t) for t in seen) and all(seen)
    assert after == before == [2] * len(before)
