"""Planning on a tiled field without a dense box (issue 31, item 1): ``field.access: blocks``.

The store is built over the whole scene; the planning box lies strictly inside it, so a query
near the box's faces tells the dense sub-field (clamped at the faces) from the store's own field
(which goes on beyond them)."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

pytest.importorskip("zarr")

import field.limits  # noqa: E402
import field.tiled  # noqa: E402
from field import field_gradient  # noqa: E402
from planner import plan  # noqa: E402
from planner.cli import main  # noqa: E402
from planner.worlds import load_scenario  # noqa: E402
from scenes import ScenarioError, build_field, build_world  # noqa: E402
from scenes.tiled_box import TiledBox  # noqa: E402

SCENARIO = """
name: small_two_walls
seed: 0
scene:
  builtin: two_walls
  params: {length: 8.0, width: 5.0, height: 2.5}
landmarks: {count: 600, textured_only: true}
camera: {model: cone, half_fov_deg: 45.0, max_range: 3.0}
field: {voxel_size: 0.5, path: map.zarr%s}
robot: {shape: sphere, radius: 0.2, margin: 0.05}
start: {position: [1.0, 1.0, 1.2], yaw_deg: -90.0}
goal: {position: [7.0, 1.0, 1.2], yaw_deg: -90.0}
planner: {name: rrtstar, space: xyz_yaw, time_limit: 60.0, max_iterations: 60, validity_resolution: 0.02}
objective: {information_weight: 1.0, metric: trace}
trajectory: {max_iterations: 30, max_rounds: 1}
"""
#: The planning box inside the store's (the scene's 8 x 5 x 2.5 m), on the 0.5 m voxel grid.
BOX = ", lower: [0.5, 0.5, 0.5], upper: [7.5, 4.5, 2.0]"
#: Path states of the plans on the two fields agree to this (m, rad): the metric agrees to
#: rounding, so the planner takes the same decisions; only the last bits of the costs differ.
PATH_TOL = 1e-9
#: Relative agreement of costs and queries (the block queries' rounding, field.tiled).
VALUE_RTOL = 1e-12


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """A folder with ``map.zarr`` built over the whole scene (float64, 5-voxel blocks) and a
    writer of scenario YAMLs there: ``yaml(extra_field_keys) -> path``."""
    d = tmp_path_factory.mktemp("tiled_planning")
    (d / "build.yaml").write_text(SCENARIO % "")
    assert main(["build-field", str(d / "build.yaml"), "--scheduler", "inline", "--dtype", "float64",
                 "--block-voxels", "5", "--quiet"]) == 0  # fmt: skip
    count = iter(range(1000))

    def yaml(extra):
        p = d / f"s{next(count)}.yaml"
        p.write_text(SCENARIO % extra)
        return p

    return yaml


def _no_dense_box(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("a dense box was assembled on the blocks path")

    monkeypatch.setattr(field.tiled.TiledField, "subfield", refuse)


def _fields(store, monkeypatch):
    dense_sc = load_scenario(store(BOX + ", access: dense"))
    dense = build_field(dense_sc, build_world(dense_sc))
    blocks_sc = load_scenario(store(BOX + ", access: blocks"))
    with monkeypatch.context() as m:
        _no_dense_box(m)
        blocks = build_field(blocks_sc, build_world(blocks_sc))
    return dense, blocks


def test_block_queries_equal_the_dense_subfield_also_at_the_box_faces(store, monkeypatch):
    dense, blocks = _fields(store, monkeypatch)
    assert isinstance(blocks, TiledBox) and not hasattr(blocks, "kernel_data")
    np.testing.assert_array_equal(blocks.lower, dense.lower)
    assert blocks.shape == dense.shape
    rng = np.random.default_rng(4)
    lo, hi = dense.lower, dense.upper
    P = rng.uniform(lo, hi, (400, 3))
    # within half a voxel of a face (where the dense sub-field clamps), and on the faces
    P[:100] = np.where(rng.random((100, 3)) < 0.5, lo + rng.uniform(0, 0.25, (100, 3)), hi - rng.uniform(0, 0.25, (100, 3)))
    P[100:108] = [lo, hi, [lo[0], hi[1], lo[2]], [hi[0], lo[1], hi[2]], lo + 0.25, hi - 0.25, lo + 1e-12, hi - 1e-12]
    from scipy.spatial.transform import Rotation

    R = Rotation.random(len(P), random_state=5).as_matrix()
    for interpolation in ("nearest", "trilinear"):
        a = dense.metric(P, R, interpolation=interpolation)
        b = blocks.metric(P, R, interpolation=interpolation)
        np.testing.assert_allclose(b, a, rtol=VALUE_RTOL, atol=0)
    ga = field_gradient(dense, P, R)
    gb = blocks.gradient(P, R)
    scale = float(np.abs(ga.d_position).max())
    np.testing.assert_allclose(gb.value, ga.value, rtol=VALUE_RTOL, atol=0)
    np.testing.assert_allclose(gb.d_position, ga.d_position, rtol=1e-9, atol=1e-12 * scale)
    np.testing.assert_allclose(gb.d_rotation, ga.d_rotation, rtol=1e-9, atol=1e-12 * float(np.abs(ga.d_rotation).max()))
    # the outside policies are the dense field's, on the planning box
    out = hi + [0.1, 0.0, 0.0]
    with pytest.raises(ValueError, match=r"positions: .* lies outside the field"):
        blocks.metric(out, R[0])
    assert math.isnan(blocks.metric(out, R[0], outside="nan"))
    assert blocks.metric(out, R[0], outside="clip") == pytest.approx(dense.metric(out, R[0], outside="clip"),
                                                                      rel=VALUE_RTOL)  # fmt: skip


def test_plan_on_blocks_equals_plan_on_dense(store, monkeypatch):
    dense_yaml = store(BOX + ", access: dense")
    blocks_yaml = store(BOX + ", access: blocks")
    a = plan(dense_yaml, seed=3)
    with monkeypatch.context() as m:
        _no_dense_box(m)
        b = plan(blocks_yaml, seed=3)
    assert a.solved and b.solved
    assert a.stats["fused_edge_costs"] and not b.stats["fused_edge_costs"]
    assert a.iterations == b.iterations == 60
    assert a.positions.shape == b.positions.shape
    np.testing.assert_allclose(b.waypoints, a.waypoints, rtol=0, atol=PATH_TOL)
    np.testing.assert_allclose(b.positions, a.positions, rtol=0, atol=PATH_TOL)
    np.testing.assert_allclose(b.rotations, a.rotations, rtol=0, atol=PATH_TOL)
    assert b.cost == pytest.approx(a.cost, rel=VALUE_RTOL)
    np.testing.assert_allclose(b.information, a.information, rtol=VALUE_RTOL, atol=0)


def test_trajectory_on_blocks_equals_dense(store, monkeypatch):
    from planner import optimize_trajectory

    a = optimize_trajectory(str(store(BOX + ", access: dense")), init="straight")
    with monkeypatch.context() as m:
        _no_dense_box(m)
        b = optimize_trajectory(str(store(BOX + ", access: blocks")), init="straight")
    assert a.iterations == b.iterations and a.iterations > 0
    np.testing.assert_allclose(b.control_points, a.control_points, rtol=0, atol=1e-7)
    assert b.cost["total"] == pytest.approx(a.cost["total"], rel=1e-9)
    np.testing.assert_allclose(b.information, a.information, rtol=1e-7, atol=0)


def test_auto_reads_blocks_when_the_dense_box_is_over_the_budget(store, monkeypatch, caplog):
    y = store(BOX)  # access: auto (the default)
    sc = load_scenario(y)
    with caplog.at_level(logging.INFO, logger="scenes.world"):
        assert not isinstance(build_field(sc, build_world(sc)), TiledBox)
    assert "field.access auto: dense" in caplog.text
    monkeypatch.setattr(field.limits, "MAX_FIELD_BYTES", 10_000)
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="scenes.world"), monkeypatch.context() as m:
        _no_dense_box(m)
        assert isinstance(build_field(sc, build_world(sc)), TiledBox)
    assert "field.access auto: blocks (the dense field over the planning box does not fit" in caplog.text
    sc = load_scenario(store(BOX + ", access: dense"))
    with pytest.raises(ScenarioError) as info:
        build_field(sc, build_world(sc))
    msg = str(info.value)
    assert msg.startswith("field.lower: field.lower/upper: the trace field needs about") and \
        msg.endswith("; or plan on the blocks: field.access: blocks")  # fmt: skip


def test_field_access_is_validated_naming_the_key(store, tmp_path):
    with pytest.raises(ScenarioError) as info:
        load_scenario(store(BOX + ", access: sparse"))
    assert str(info.value) == "field.access: expected one of ['auto', 'dense', 'blocks'], got 'sparse'"
    p = tmp_path / "built.yaml"
    p.write_text((SCENARIO % "").replace("path: map.zarr", "access: blocks"))
    with pytest.raises(ScenarioError) as info:
        load_scenario(p)
    assert str(info.value) == ("field.access: blocks needs a tiled field store (field.path); a field built from the "
                               "scenario is dense, got access blocks with path null")  # fmt: skip


def test_blocks_path_refuses_what_needs_the_dense_box(store, monkeypatch):
    from planner.api import degenerate_field_cause

    sc = load_scenario(store(", lower: [0.5, 0.5, 0.5], upper: [7.5, 4.5, 2.0], access: blocks"))
    with monkeypatch.context() as m:  # the cause of a degenerate objective is looked for without the dense box
        _no_dense_box(m)
        cause = degenerate_field_cause(sc)
    assert cause == degenerate_field_cause(load_scenario(store(BOX + ", access: dense")))
    assert cause == "cause: all 600 landmarks lie outside the planning box [0.5, 0.5, 0.5] .. [7.5, 4.5, 2.0]"
    # a planning box the store does not cover
    wide = load_scenario(store(", lower: [-1.0, 0.5, 0.5], upper: [7.5, 4.5, 2.0], access: blocks"))
    with pytest.raises(ScenarioError, match=r"^field.lower: the planning box \[-1.0, 0.5, 0.5\] .. \[7.5, 4.5, 2.0\] "
                                            r"is not inside the tiled field"):  # fmt: skip
        build_field(wide, build_world(wide, check_poses=False))
    # the orientation-table spaces solve every voxel of the box
    with pytest.raises(ValueError, match=r"^planner.space: the best yaw spaces solve a table over every voxel .*"
                                         r"field.access: blocks"):  # fmt: skip
        plan(sc, space="xyz_best_yaw", seed=0)
