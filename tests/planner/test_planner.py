"""Tests of the planner package on self-contained stand-in problems (no scenes needed)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap

import numpy as np
import ompl.base as ob
import ompl.geometric as og
import pytest

from field.rotations import CAMERA_FORWARD_MOUNT, quat_wxyz_to_matrix, yaw_to_matrix
from planner import METRICS, PLANNERS, SHAPINGS, PlanOptions, Problem, plan_problem
from planner.sampling.core import dense_path, seed_ompl, yaw_quaternion_wxyz
from planner.sampling.objective import (
    EdgeEvaluator,
    InformationObjective,
    InverseShaping,
    ThresholdShaping,
    make_shaping,
)
from planner.sampling.simplify import path_min_metric, shortcut_path
from planner.sampling.spaces import SE3Space, XYZYawSpace, make_space
from planner.sampling.validity import Validity
from tests.planner.problems import toy_problem, tradeoff_problem

LO = np.zeros(3)
HI = np.array([8.0, 8.0, 3.0])


@pytest.fixture(scope="module")
def toy():
    return toy_problem(n_landmarks=1200, voxel_size=0.5)


def _unit_quats(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


# ----------------------------------------------------------------------------- spaces


def test_se3_quaternion_order_golden():
    """w,x,y,z in, OMPL's x,y,z,w stored, same rotation back out."""
    sp = SE3Space(LO, HI)
    q_wxyz = np.array([0.9, 0.1, -0.3, 0.2])
    q_wxyz = q_wxyz / np.linalg.norm(q_wxyz)
    st = sp.space.allocState()
    sp.set_state(st, [1.0, 2.0, 0.5], quaternion_wxyz=q_wxyz)
    r = st.rotation()
    assert (r.x, r.y, r.z, r.w) == pytest.approx((q_wxyz[1], q_wxyz[2], q_wxyz[3], q_wxyz[0]), abs=1e-15)
    coords = np.array(sp.read(st))
    assert coords == pytest.approx([1.0, 2.0, 0.5, q_wxyz[1], q_wxyz[2], q_wxyz[3], q_wxyz[0]], abs=1e-15)
    np.testing.assert_allclose(sp.body_rotations(coords)[0], quat_wxyz_to_matrix(q_wxyz), atol=1e-14)
    # 90 deg about +z: OMPL quaternion (0, 0, sin 45, cos 45); forward camera looks along world +y
    sp.set_state(st, [1.0, 1.0, 1.0], quaternion_wxyz=yaw_quaternion_wxyz(math.pi / 2))
    r = st.rotation()
    assert (r.x, r.y, r.z, r.w) == pytest.approx((0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)), abs=1e-15)
    _, Rc = sp.poses(np.array(sp.read(st)))
    np.testing.assert_allclose(Rc[0][:, 2], [0.0, 1.0, 0.0], atol=1e-15)  # optical axis
    np.testing.assert_allclose(Rc[0][:, 0], [1.0, 0.0, 0.0], atol=1e-15)  # image x = body -y


def test_xyz_yaw_golden():
    sp = XYZYawSpace(LO, HI)
    st = sp.space.allocState()
    sp.set_state(st, [1.0, 2.0, 0.5], quaternion_wxyz=yaw_quaternion_wxyz(math.pi / 2))
    assert sp.read(st) == pytest.approx((1.0, 2.0, 0.5, math.pi / 2), abs=1e-15)
    p, Rc = sp.poses(np.array(sp.read(st)))
    np.testing.assert_allclose(Rc[0], yaw_to_matrix(math.pi / 2, CAMERA_FORWARD_MOUNT), atol=1e-15)
    np.testing.assert_allclose(Rc[0][:, 2], [0.0, 1.0, 0.0], atol=1e-15)
    assert sp.read(sp.set_state(st, [0, 0, 0], yaw=3 * math.pi / 2))[3] == pytest.approx(-math.pi / 2)


@pytest.mark.parametrize("name", ["se3", "xyz_yaw"])
def test_interpolation_matches_ompl_and_numba(name):
    rng = np.random.default_rng(1)
    sp = make_space(name, LO, HI)
    ca, cb = sp.random_coords(rng, 40), sp.random_coords(rng, 40)
    s1, s2, out = sp.space.allocState(), sp.space.allocState(), sp.space.allocState()
    for a, b in zip(ca, cb):
        _write(sp, s1, a)
        _write(sp, s2, b)
        t = rng.uniform(0, 1, 5)
        mine = sp.interp_rows(np.repeat(a[None], 5, 0), np.repeat(b[None], 5, 0), t)
        for ti, m in zip(t, mine):
            sp.space.interpolate(s1, s2, float(ti), out)
            ref = np.array(sp.read(out))
            if name == "se3":  # q and -q are the same attitude
                ref[3:] *= np.sign(ref[3:] @ m[3:])
            np.testing.assert_allclose(m, ref, atol=1e-9)
        n = 7
        p, R = sp.edge_poses(a, b, n)
        p2, R2 = sp.poses(sp.interp_rows(np.repeat(a[None], n + 1, 0), np.repeat(b[None], n + 1, 0),
                                          np.arange(n + 1) / n))
        np.testing.assert_allclose(p, p2, atol=1e-12)
        np.testing.assert_allclose(R, R2, atol=1e-12)


def _write(sp, st, c):
    if sp.name == "se3":
        from field.rotations import xyzw_to_wxyz

        sp.set_state(st, c[:3], quaternion_wxyz=xyzw_to_wxyz(c[3:7]))
    else:
        sp.set_state(st, c[:3], yaw=float(c[3]))


# ----------------------------------------------------------------------------- objective


def _analytic(p, R):
    """Smooth stand-in metric: high near the y = 8 wall when looking at it (+y)."""
    look = np.clip(R[:, 1, 2], 0.0, None)
    return look * 10.0 / (1.0 + (8.0 - p[:, 1]) ** 2)


def test_shapings():
    th = ThresholdShaping(4.0)
    np.testing.assert_allclose(th(np.array([5.0, 4.0, 2.0, 0.0, np.nan])), [0.0, 0.0, 0.25, 1.0, 100.0])
    inv = InverseShaping(0.5)
    np.testing.assert_allclose(inv(np.array([0.5, -1.0, np.nan])), [1.0, 2.0, 2.0])
    assert set(SHAPINGS) >= {"threshold", "inverse"} and set(METRICS) >= {"trace", "logdet", "min_eig"}
    with pytest.raises(ValueError, match="objective.shaping"):
        make_shaping("cubic", "trace", 1.0)
    with pytest.raises(ValueError, match="objective.metric"):
        make_shaping("threshold", "volume", 1.0)
    with pytest.raises(ValueError, match="non-negative"):
        make_shaping("inverse", "logdet")


@pytest.mark.parametrize("name", ["se3", "xyz_yaw"])
@pytest.mark.parametrize("shaping", [ThresholdShaping(3.0), InverseShaping(0.1)])
def test_edge_cost_single_equals_batched(name, shaping):
    rng = np.random.default_rng(2)
    sp = make_space(name, LO, HI)
    ev = EdgeEvaluator(sp, _analytic, shaping, 0.7, 2.0, 0.1, 0.1)
    ca, cb = sp.random_coords(rng, 25), sp.random_coords(rng, 25)
    batched = ev.edge_costs(ca, cb)
    single = [ev.edge_cost(tuple(a), tuple(b)) for a, b in zip(ca, cb)]
    np.testing.assert_allclose(single, batched.cost, rtol=1e-12)
    np.testing.assert_allclose(batched.length, np.linalg.norm(cb[:, :3] - ca[:, :3], axis=1))
    # the trapezoid integral of a constant shaping is constant x length
    ev_c = EdgeEvaluator(sp, lambda p, R: np.zeros(len(p)), ThresholdShaping(1.0), 0.0, 1.0, 0.1, 0.1)
    np.testing.assert_allclose(ev_c.edge_costs(ca, cb).cost, batched.length, rtol=1e-12)


@pytest.mark.slow
def test_objective_is_used_by_ompl():
    """OMPL's C++ side calls the Python motionCost: the solution's cost is ours, not length."""
    seed_ompl(3)
    sp = XYZYawSpace(LO, HI)
    si = ob.SpaceInformation(sp.space)
    si.setStateValidityChecker(lambda s: True)
    si.setup()
    ev = EdgeEvaluator(sp, _analytic, ThresholdShaping(3.0), 1.0, 5.0, 0.1, 0.1)
    obj = InformationObjective(si, ev, sp.read)
    a, b = sp.space.allocState(), sp.space.allocState()
    sp.set_state(a, [1, 1, 1], yaw=0.0)
    sp.set_state(b, [7, 1, 1], yaw=1.0)
    pdef = ob.ProblemDefinition(si)
    pdef.setStartAndGoalStates(a, b)
    pdef.setOptimizationObjective(obj)
    pl = og.RRTstar(si)
    pl.setProblemDefinition(pdef)
    pl.setup()
    pl.solve(ob.PlannerTerminationCondition(lambda: pl.numIterations() >= 150))
    path = pdef.getSolutionPath()
    wp = np.array([sp.read(path.getState(i)) for i in range(path.getStateCount())])
    ours = ev.edge_costs(wp[:-1], wp[1:]).cost.sum()
    assert path.cost(obj).value() == pytest.approx(ours, rel=1e-9)
    assert pl.bestCost().value() == pytest.approx(ours, rel=1e-9)
    assert ours > np.linalg.norm(wp[1:, :3] - wp[:-1, :3], axis=1).sum() + 1.0  # information part counts
    assert obj.calls > 100 and obj.cache_info().hits > 0


# ----------------------------------------------------------------------------- planning


def _opts(**kw):
    base = dict(planner="rrtstar", time_limit=30.0, max_iterations=150, seed=1, validity_resolution=0.02)
    base.update(kw)
    return PlanOptions(**base)


def _check_result(r, problem):
    assert r.solved and r.exact and r.status == "exact" and r.message == ""
    K = len(r.positions)
    assert K >= 2 and r.positions.shape == (K, 3) and r.rotations.shape == (K, 3, 3)
    assert r.information.shape == (K,) and np.all(np.isfinite(r.information))
    np.testing.assert_allclose(r.positions[0], problem.start_position, atol=1e-9)
    np.testing.assert_allclose(r.positions[-1], problem.goal_position, atol=1e-9)
    np.testing.assert_allclose(r.rotations @ np.swapaxes(r.rotations, 1, 2), np.broadcast_to(np.eye(3), (K, 3, 3)),
                               atol=1e-9)
    np.testing.assert_allclose(r.rotations, r.body_rotations @ problem.R_body_cam, atol=1e-12)
    assert np.all(problem.valid_fn(r.positions, r.body_rotations))
    seg = np.linalg.norm(np.diff(r.positions, axis=0), axis=1).sum()
    assert r.path_length == pytest.approx(seg, rel=1e-9)
    assert r.information_min == pytest.approx(r.information.min())
    assert r.information_mean == pytest.approx(r.information.mean())
    assert r.cost == pytest.approx(r.length_weight * r.path_length + r.information_weight * r.information_cost)
    assert r.planning_time > 0 and r.iterations > 0 and r.cost_trace.shape[1] == 3
    assert set(r.versions) >= {"numpy", "ompl", "numba", "scipy"}


@pytest.mark.parametrize("planner", sorted(PLANNERS))
@pytest.mark.slow
def test_every_planner_solves(toy, planner):
    r = plan_problem(toy, _opts(planner=planner, max_iterations=None if planner == "rrtconnect" else 200,
                                time_limit=8.0 if planner == "bitstar" else 30.0))
    _check_result(r, toy)
    assert r.planner == planner


@pytest.mark.slow
def test_se3_space_and_metrics(toy):
    for metric, shaping in (("logdet", "threshold"), ("min_eig", "inverse")):
        r = plan_problem(toy, _opts(space="se3", metric=metric, shaping=shaping, max_iterations=100))
        _check_result(r, toy)
        assert r.metric == metric


@pytest.mark.parametrize("planner", ["rrtstar", "bitstar", "prmstar"])
@pytest.mark.slow
def test_reproducible_with_iteration_limit(toy, planner):
    runs = [plan_problem(toy, _opts(planner=planner, seed=s, max_iterations=150)) for s in (7, 7, 8)]
    np.testing.assert_array_equal(runs[0].positions, runs[1].positions)
    np.testing.assert_array_equal(runs[0].information, runs[1].information)
    assert runs[0].iterations == runs[1].iterations and runs[0].cost == runs[1].cost
    assert runs[0].positions.shape != runs[2].positions.shape or not np.array_equal(runs[0].positions,
                                                                                   runs[2].positions)


@pytest.mark.slow
def test_perception_aware_beats_length_only():
    """Same seed and budget: >= 2x minimum information at <= 1.5x length."""
    problem = tradeoff_problem(n_landmarks=1200, voxel_size=0.5)
    kw = dict(planner="rrtstar", seed=3, max_iterations=250, time_limit=30.0)
    base = plan_problem(problem, _opts(information_weight=0.0, **kw))
    aware = plan_problem(problem, _opts(information_weight=1.0, **kw))
    assert base.solved and aware.solved
    assert aware.information_min >= 2.0 * base.information_min
    assert aware.path_length <= 1.5 * base.path_length


@pytest.fixture(scope="module")
def warm_toy(toy):
    """The toy problem after one short run of every planner: the timed tests below measure the
    time-limit logic, not numba compiling a planner's kernels on their first call (with a cold
    cache that took PRM*'s first query past 1.7 s on the 2-core VM, inside a 0.6 s limit)."""
    for planner in ("rrtstar", "rrtconnect", "bitstar", "prmstar"):
        plan_problem(toy, _opts(planner=planner, max_iterations=20))
    return toy


@pytest.mark.slow
def test_cost_trace_and_progress(warm_toy):
    toy = warm_toy
    seen = []
    r = plan_problem(toy, _opts(max_iterations=None, time_limit=1.0, progress_interval=0.1), on_progress=seen.append)
    tr = r.cost_trace
    assert len(seen) >= 3 and all(b.elapsed >= a.elapsed for a, b in zip(seen, seen[1:]))
    assert np.all(np.diff(tr[:, 0]) >= 0) and np.all(np.diff(tr[:, 1]) >= 0)
    finite = tr[np.isfinite(tr[:, 2]), 2]
    assert finite.size and np.all(np.diff(finite) <= 1e-9)  # best cost never gets worse
    # the trace ends at the planned path's cost (before the max-min reorientation)
    assert finite[-1] == pytest.approx(r.stats["reorient_cost_before"], rel=1e-6)
    assert 1.0 <= r.planning_time < 1.5


@pytest.mark.slow
def test_time_limit_is_respected(warm_toy):
    toy = warm_toy
    for planner in ("rrtstar", "bitstar", "prmstar"):
        r = plan_problem(toy, _opts(planner=planner, max_iterations=None, time_limit=0.6))
        assert r.planning_time < 1.2, planner


# ----------------------------------------------------------------------------- failures


def _problem(toy, **kw):
    d = {f: getattr(toy, f) for f in toy.__dataclass_fields__}
    d.update(kw)
    return Problem(**d)


def test_start_or_goal_invalid(toy):
    r = plan_problem(_problem(toy, start_position=np.array([4.0, 4.0, 1.5])), _opts())  # inside the pillar
    assert not r.solved and r.status == "invalid_start" and "collision" in r.message
    assert r.positions.shape == (0, 3) and r.information.shape == (0,)
    r = plan_problem(_problem(toy, goal_position=np.array([9.0, 4.0, 1.5])), _opts())
    assert not r.solved and r.status == "invalid_goal" and "outside the bounds" in r.message
    r = plan_problem(toy, _opts(min_information=1e30))
    assert r.status == "invalid_start" and "min_information" in r.message


@pytest.mark.slow
def test_unreachable_goal_and_zero_time(warm_toy):
    toy = warm_toy
    base = toy.valid_fn

    def walled(p, R):  # a wall across the room at x in [5.8, 6.2]
        p = np.atleast_2d(p)
        return base(p, R) & ~((p[:, 0] > 5.8) & (p[:, 0] < 6.2))

    prob = _problem(toy, valid_fn=walled)
    for planner in ("rrtstar", "rrtconnect", "prmstar", "bitstar"):
        r = plan_problem(prob, _opts(planner=planner, max_iterations=None, time_limit=0.5))
        assert not r.solved and r.status in ("approximate", "no_solution"), planner
        assert r.message and r.planning_time < 1.5
    r = plan_problem(toy, _opts(time_limit=0.0))
    assert not r.solved and r.status == "no_solution" and "time limit" in r.message


def test_bad_options_raise_naming_the_field():
    with pytest.raises(ValueError, match="planner.name"):
        PlanOptions(planner="astar")
    with pytest.raises(ValueError, match="objective.metric"):
        PlanOptions(metric="volume")
    with pytest.raises(ValueError, match="planner.time_limit"):
        PlanOptions(time_limit=-1)
    with pytest.raises(ValueError, match="planner.max_iterations"):
        PlanOptions(max_iterations=0)
    with pytest.raises(ValueError, match="objective.length_weight"):
        PlanOptions(planner="bitstar", length_weight=0.0)
    with pytest.raises(ValueError, match="unknown option"):
        PlanOptions().replace(colour="red")


@pytest.mark.slow
def test_prmstar_cannot_hang():
    """PRM* must never enter OMPL's threaded solve (it deadlocks with Python callbacks)."""
    code = textwrap.dedent(
        """
        from planner import PlanOptions, plan_problem
        from tests.planner.problems import toy_problem, tradeoff_problem
        p = toy_problem(n_landmarks=300, voxel_size=0.8)
        r = plan_problem(p, PlanOptions(planner="prmstar", time_limit=1.0, seed=0))
        print("OK", r.solved)
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=90)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "OK True" in out.stdout


# ----------------------------------------------------------------------------- post-processing, results


def test_shortcut_never_lowers_min_information(toy):
    r = plan_problem(toy, _opts(planner="rrtconnect", max_iterations=None, information_weight=1.0))
    sp = make_space("xyz_yaw", toy.lower, toy.upper)
    metric = toy.metric_backends["field"]("trace", None)
    ev = EdgeEvaluator(sp, metric, ThresholdShaping(float(r.threshold)), 1.0, 1.0,
                       0.02 * np.linalg.norm(toy.upper - toy.lower), 0.02 * 2 * math.pi)
    val = Validity(sp, toy.valid_fn, ev.step_m, ev.step_rad)
    wp = _waypoints_from(r, sp)
    before = path_min_metric(sp, ev, wp)
    short = shortcut_path(wp, sp, val, ev, np.random.default_rng(0))
    assert len(short) <= len(wp)
    assert path_min_metric(sp, ev, short) >= before
    assert np.all(val.motions_valid(short[:-1], short[1:]))
    assert ev.edge_costs(short[:-1], short[1:]).cost.sum() <= ev.edge_costs(wp[:-1], wp[1:]).cost.sum() + 1e-9
    rs = plan_problem(toy, _opts(planner="rrtconnect", max_iterations=None, simplify=True))
    assert rs.solved and rs.information_min >= r.information_min - 1e-9


def _waypoints_from(r, sp):
    # the dense path contains the waypoints; rebuild xyz+yaw coords of the waypoints from it
    idx = [int(np.argmin(np.linalg.norm(r.positions - w, axis=1))) for w in r.waypoints]
    yaw = np.arctan2(r.body_rotations[idx, 1, 0], r.body_rotations[idx, 0, 0])
    return np.column_stack([r.positions[idx], yaw])


@pytest.mark.slow
def test_save_writes_files_atomically(toy, tmp_path):
    r = plan_problem(toy, _opts(max_iterations=100))
    out = r.save(tmp_path / "res")
    names = sorted(p.name for p in out.iterdir())
    assert names == ["path.csv", "plan.png", "result.json"]
    data = json.loads((out / "result.json").read_text())
    assert data["solved"] is True and data["seed"] == 1 and data["n_poses"] == len(r.positions)
    assert data["path_length"] == pytest.approx(r.path_length) and data["versions"]["ompl"]
    assert data["cost_trace"]["columns"] == ["elapsed_s", "iterations", "best_cost"]
    rows = (out / "path.csv").read_text().strip().splitlines()
    assert rows[0] == "x,y,z,cam_qw,cam_qx,cam_qy,cam_qz,body_qw,body_qx,body_qy,body_qz,information"
    assert len(rows) == len(r.positions) + 1
    vals = np.array([list(map(float, row.split(","))) for row in rows[1:]])
    np.testing.assert_allclose(vals[:, :3], r.positions, atol=1e-7)
    np.testing.assert_allclose(quat_wxyz_to_matrix(vals[:, 3:7]), r.rotations, atol=1e-7)
    assert (out / "plan.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # unsolved results save too
    bad = plan_problem(toy, _opts(time_limit=0.0))
    bad.save(tmp_path / "bad")
    assert json.loads((tmp_path / "bad" / "result.json").read_text())["solved"] is False


def test_dense_path_keeps_waypoints():
    sp = XYZYawSpace(LO, HI)
    ev = EdgeEvaluator(sp, None, ThresholdShaping(1.0), 1.0, 0.0, 0.1, 0.1)
    wp = np.array([[1, 1, 1, 0.0], [2, 1, 1, 0.5], [2, 3, 1, -3.0]])
    d = dense_path(sp, ev, wp)
    assert len(d) == ev.segment_counts(wp[:-1], wp[1:]).sum() + 1
    for w in wp:
        assert np.min(np.linalg.norm(d - w, axis=1)) < 1e-12
