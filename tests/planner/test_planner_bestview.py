"""Orientation-optimal planning (spaces xyz_best_yaw / xyz_best_view) and the field top view."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("scenes")

from field import best_view, best_yaw  # noqa: E402
from field.rotations import look_at, yaw_to_matrix  # noqa: E402
from planner import PlanOptions, plan, plan_problem  # noqa: E402
from planner.api import load, problem_from_scenario  # noqa: E402
from planner.api import world_and_field as _world_and_field
from planner.cli import main  # noqa: E402
from planner.presentation.plots import layer_index, plot_field_top_view, save_field_top_view  # noqa: E402
from planner.sampling._kernels import look_at_rows  # noqa: E402
from planner.sampling.bestview import OrientationTable, orientation_table  # noqa: E402
from planner.sampling.objective import EdgeEvaluator, ThresholdShaping  # noqa: E402
from planner.sampling.spaces import SPACES, make_space  # noqa: E402
from planner.worlds import scenario_from_dict  # noqa: E402
from scenes import ScenarioError, scenario_to_dict  # noqa: E402
from tests.planner.problems import toy_problem  # noqa: E402

PNG = b"\x89PNG\r\n\x1a\n"
FAST = dict(planner="rrtstar", time_limit=30.0, max_iterations=150, seed=3)


def _wrap(a):
    return (np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi


@pytest.fixture(scope="module")
def two_walls():
    sc = load("two_walls")
    world, fld = _world_and_field(sc, need_field=True)
    return sc, world, fld


@pytest.fixture(scope="module")
def yaw_space(two_walls):
    sc, world, fld = two_walls
    M = sc.camera.mount()
    table = OrientationTable.build(fld, "position_trace", "best_yaw", M)
    return make_space("xyz_best_yaw", world.bounds[0], world.bounds[1], M, table=table)


# ----------------------------------------------------------------------------- spaces


@pytest.mark.slow
def test_best_yaw_space_at_voxel_centers_is_the_best_yaw(two_walls, yaw_space):
    sc, _, fld = two_walls
    M = sc.camera.mount()
    c = fld.voxel_centers
    yaw, value = best_yaw(fld, c, metric="position_trace", R_body_cam=M, return_value=True)
    assert np.abs(_wrap(yaw_space.yaw(c) - yaw)).max() == 0.0  # exact at the centers
    p, R = yaw_space.poses(c)
    np.testing.assert_array_equal(p, c)
    np.testing.assert_allclose(R, yaw_to_matrix(yaw, M), atol=1e-15)
    np.testing.assert_allclose(yaw_space.body_rotations(c), yaw_to_matrix(yaw, np.eye(3)), atol=1e-15)
    m = fld.metric(p, R, metric="position_trace", interpolation="trilinear")
    np.testing.assert_allclose(m, value, rtol=1e-12, atol=1e-9 * np.abs(value).max())
    # and it is the best: no fixed yaw does better at any center
    for y in np.linspace(-math.pi, math.pi, 24, endpoint=False):
        mf = fld.metric(c, yaw_to_matrix(np.full(len(c), y), M), metric="position_trace", interpolation="trilinear")
        assert np.all(m >= mf - 1e-9 * np.abs(value).max())


@pytest.mark.slow
def test_best_view_space_at_voxel_centers(two_walls):
    sc, world, fld = two_walls
    table = OrientationTable.build(fld, "position_trace", "best_view")
    sp = make_space("xyz_best_view", world.bounds[0], world.bounds[1], sc.camera.mount(), table=table)
    c = fld.voxel_centers
    bv = best_view(fld, c, metric="position_trace")
    np.testing.assert_allclose(sp.axes(c), bv.optical_axis, atol=1e-12)
    p, R = sp.poses(c)
    np.testing.assert_allclose(fld.metric(p, R, metric="position_trace", interpolation="trilinear"), bv.value,
                               rtol=1e-10, atol=1e-9 * np.abs(bv.value).max())
    # the body turns with the camera
    np.testing.assert_allclose(sp.body_rotations(c) @ sp.R_body_cam, R, atol=1e-12)


def test_look_at_kernel_matches_field_look_at():
    rng = np.random.default_rng(0)
    z = rng.normal(size=(200, 3))
    z = np.vstack([z, [[0, 0, 1.0], [0, 0, -1.0], [1e-12, 0, 1.0]]])
    z /= np.linalg.norm(z, axis=1, keepdims=True)
    np.testing.assert_allclose(look_at_rows(z), look_at(z), atol=1e-14)


@pytest.mark.parametrize("name", ["xyz_best_yaw", "xyz_best_view"])
def test_table_space_edges_match_batched_path(two_walls, name):
    """The one-edge numba path (edge_poses, edge_cost) equals the batched one (poses of the
    interpolated coords, edge_costs), and the start/goal attitude is ignored."""
    sc, world, fld = two_walls
    kind = SPACES[name].table_kind
    sp = make_space(name, world.bounds[0], world.bounds[1], sc.camera.mount(),
                    table=OrientationTable.build(fld, "position_trace", kind, sc.camera.mount()))
    assert sp.dim == 3
    rng = np.random.default_rng(1)
    a, b = sp.random_coords(rng, 2)
    n = 17
    P, R = sp.edge_poses(a, b, n)
    coords = sp.interp_rows(np.repeat(a[None], n + 1, 0), np.repeat(b[None], n + 1, 0), np.arange(n + 1) / n)
    P2, R2 = sp.poses(coords)
    np.testing.assert_allclose(P, P2, atol=1e-14)
    np.testing.assert_allclose(R, R2, atol=1e-13)

    def metric_fn(p, Rc):
        return fld.metric(p, Rc, metric="position_trace", interpolation="trilinear", outside="clip")

    ev = EdgeEvaluator(sp, metric_fn, ThresholdShaping(5e8), 1.0, 1.0, 0.1, 0.05)
    ca, cb = sp.random_coords(rng, 5), sp.random_coords(rng, 5)
    batch = ev.edge_costs(ca, cb).cost
    one = [ev.edge_cost(tuple(x), tuple(y)) for x, y in zip(ca, cb)]
    np.testing.assert_allclose(one, batch, rtol=1e-12)
    st = sp.space.allocState()
    sp.set_state(st, [1.0, 2.0, 1.5], yaw=2.0)
    assert sp.read(st) == (1.0, 2.0, 1.5)
    np.testing.assert_array_equal(sp.coords_from_pose([1.0, 2.0, 1.5], [1.0, 0, 0, 0]), [1.0, 2.0, 1.5])


def test_table_space_needs_a_table_and_the_problem_a_field(two_walls):
    sc, world, _ = two_walls
    with pytest.raises(ValueError, match="orientation table"):
        make_space("xyz_best_yaw", world.bounds[0], world.bounds[1])
    prob = toy_problem(n_landmarks=200, voxel_size=1.0)
    import dataclasses

    with pytest.raises(ValueError, match="information field"):
        plan_problem(dataclasses.replace(prob, field_fn=None), PlanOptions(space="xyz_best_yaw", max_iterations=5))
    with pytest.raises(ValueError):  # trace field, logdet metric
        orientation_table(problem_from_scenario(sc), "best_yaw", "logdet")


# ----------------------------------------------------------------------------- planning


@pytest.mark.slow
def test_best_yaw_plans_reproducibly_and_sees_more(two_walls):
    sc, _, fld = two_walls
    M = sc.camera.mount()
    r1 = plan(sc, space="xyz_best_yaw", **FAST)
    r2 = plan(sc, space="xyz_best_yaw", **FAST)
    assert r1.solved and r1.space == "xyz_best_yaw" and r1.iterations == 150
    np.testing.assert_array_equal(r1.positions, r2.positions)
    assert r1.stats["orientation_table_time"] >= 0.0
    # the path's attitude is the table's best yaw at every sample (start/goal yaw ignored)
    tab = orientation_table(problem_from_scenario(sc), "best_yaw", "position_trace")
    y = tab.yaw_at(r1.positions)
    np.testing.assert_allclose(r1.rotations, yaw_to_matrix(y, M), atol=1e-12)
    assert abs(math.atan2(r1.body_rotations[0, 1, 0], r1.body_rotations[0, 0, 0]) - y[0]) < 1e-12
    # information with the best yaw vs the same positions with any fixed yaw: never worse at
    # 90 % of the samples for every fixed yaw (between voxel centers the yaw is interpolated,
    # not re-solved), and better on average
    m = r1.information
    scale = np.abs(m).max()
    for yy in np.linspace(-math.pi, math.pi, 12, endpoint=False):
        mf = fld.metric(r1.positions, yaw_to_matrix(np.full(len(m), yy), M), metric="position_trace",
                        interpolation="trilinear", outside="clip")
        assert np.mean(m >= mf - 1e-9 * scale) >= 0.9, yy
        assert m.mean() > mf.mean()
    # the path length is the position length (no yaw term)
    p = r1.positions
    assert r1.path_length == pytest.approx(np.linalg.norm(np.diff(p, axis=0), axis=1).sum(), rel=1e-9)


@pytest.mark.slow
def test_best_yaw_with_prmstar_and_best_view_with_rrtstar(two_walls):
    sc = two_walls[0]
    r = plan(sc, space="xyz_best_yaw", planner="prmstar", time_limit=30.0, max_iterations=150, seed=1)
    assert r.solved and len(r.positions) > 2
    r = plan(sc, space="xyz_best_view", **FAST)
    assert r.solved
    fld = two_walls[2]
    bv = best_view(fld, fld.voxel_centers, metric="position_trace")
    assert r.information.mean() <= bv.value.max() * (1 + 1e-9)


def test_toy_problem_best_yaw_and_dense_path():
    prob = toy_problem(n_landmarks=300, voxel_size=1.0)
    opts = PlanOptions(space="xyz_best_yaw", max_iterations=60, time_limit=30.0, seed=0, simplify=True)
    r = plan_problem(prob, opts)
    assert r.solved and r.waypoints.shape[1] == 3
    assert [k[:3] for k in prob.cache] == [("orientation_table", "best_yaw", "position_trace")]  # cached on the problem
    r2 = plan_problem(prob, opts)
    assert r2.stats["orientation_table_time"] < 0.05
    np.testing.assert_array_equal(r.positions, r2.positions)


def test_scenario_key_accepts_the_new_spaces(two_walls):
    d = scenario_to_dict(two_walls[0])
    for name in ("xyz_best_yaw", "xyz_best_view"):
        d["planner"]["space"] = name
        assert scenario_from_dict(d, base_dir=two_walls[0].base_dir).planner.space == name
    d["planner"]["space"] = "xyz_best"
    with pytest.raises(ScenarioError, match="planner.space"):
        scenario_from_dict(d, base_dir=two_walls[0].base_dir)


# ----------------------------------------------------------------------------- plots and CLI


@pytest.mark.slow
def test_top_view_plot(two_walls, tmp_path):
    sc, world, fld = two_walls
    out = save_field_top_view(fld, tmp_path / "sub" / "f.png", landmarks=world.landmarks,
                              triangles=np.asarray(world.mesh.triangles), start=sc.start.position, stride=2)
    data = out.read_bytes()
    assert data.startswith(PNG) and len(data) > 10_000
    assert not [p for p in out.parent.iterdir() if p.name.endswith(".tmp")]
    res = plot_field_top_view(fld, z=0.3, kind="best_yaw", R_body_cam=sc.camera.mount())
    assert res["z"] == pytest.approx(0.25) and len(res["value"]) == fld.shape[0] * fld.shape[1]
    assert layer_index(fld) == fld.shape[2] // 2
    bv = best_view(fld, res["positions"], metric="position_trace")
    assert np.all(res["value"] <= bv.value + 1e-9 * np.abs(bv.value).max())  # best yaw <= best view
    with pytest.raises(ValueError, match="z:"):
        plot_field_top_view(fld, z=10.0)


@pytest.mark.slow
def test_cli_field_and_run_space(tmp_path, capsys):
    out = tmp_path / "f.png"
    assert main(["field", "two_walls", "--out", str(out), "--stride", "3"]) == 0
    assert out.read_bytes().startswith(PNG)
    assert "->" in capsys.readouterr().out
    for args in (["--metric", "logdet"], ["--z", "-1"], ["--stride", "0"]):
        assert main(["field", "two_walls", "--out", str(tmp_path / "g.png"), *args]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error:")
    assert not (tmp_path / "g.png").exists()
    assert main(["field", str(tmp_path / "missing.yaml"), "--out", str(out)]) == 1
    capsys.readouterr()
    d = tmp_path / "run"
    assert main(["run", "two_walls", "--out", str(d), "--space", "xyz_best_yaw", "--max-iterations", "60",
                 "--time-limit", "30", "--quiet", "--no-plot"]) == 0
    assert '"space": "xyz_best_yaw"' in (d / "result.json").read_text()
    assert main(["run", "two_walls", "--out", str(d), "--space", "nope", "--quiet", "--force"]) == 1
    assert "planner.space" in capsys.readouterr().err
