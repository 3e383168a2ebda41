"""The 3D view's layers (figure data, not pixels): the field layer starts hidden, the path and
the field share one colour scale for one metric, frustums scaled to the scene, the ceiling a
layer of its own that starts hidden."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import trimesh
import yaml

pytest.importorskip("plotly")

from planner.presentation.view import (  # noqa: E402
    FRUSTUM_MAX_M,
    FRUSTUM_MIN_M,
    build_figure,
    path_frustum_length,
    view_data,
)
from planner.worlds import load_scenario  # noqa: E402

SCENARIO = {
    "name": "pillar_room",
    "seed": 0,
    "scene": {"mesh": "room.ply"},
    "landmarks": {"source": "surface", "count": 400},
    "camera": {"model": "cone", "half_fov_deg": 45.0, "max_range": 4.0},
    "field": {"voxel_size": 0.5, "lower": [0.0, 0.0, 0.0], "upper": [10.0, 6.0, 4.0]},
    "robot": {"shape": "sphere", "radius": 0.2},
    "start": {"position": [1.0, 3.0, 1.2], "yaw_deg": 90.0},
    "goal": {"position": [9.0, 3.0, 1.2], "yaw_deg": 90.0},
    "objective": {"metric": "trace"},
}


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """ViewData of a mesh room (floor, ceiling plane at 3 m, a 2.5 m pillar) with its field layer;
    the planning box ends at 4 m, above the ceiling."""
    root = tmp_path_factory.mktemp("layers")
    floor = trimesh.Trimesh([[0, 0, 0], [10, 0, 0], [10, 6, 0], [0, 6, 0]], [[0, 1, 2], [0, 2, 3]], process=False)
    ceiling = floor.copy()
    ceiling.apply_translation([0.0, 0.0, 3.0])
    pillar = trimesh.creation.box(extents=[1.0, 1.0, 2.5])
    pillar.apply_translation([5.0, 3.0, 1.25])
    trimesh.util.concatenate([floor, ceiling, pillar]).export(root / "room.ply")
    (root / "s.yaml").write_text(yaml.safe_dump(SCENARIO))
    return view_data(load_scenario(root / "s.yaml"))


def _as_result(data, information):
    """The scenario's ViewData turned into a plan of 5 poses from start to goal (no planning)."""
    K = len(information)
    t = np.linspace(data.start, data.goal, K)
    return dataclasses.replace(
        data, kind="result", positions=t, rotations=np.repeat(data.rotations[:1], K, axis=0),
        information=np.asarray(information, dtype=np.float64), arc_length=np.linspace(0, 8, K),
        pose_index=np.arange(K), pose_names=[str(i) for i in range(K)],
        pose_information=np.asarray(information, dtype=np.float64), seen=[np.zeros(0, dtype=np.int64)] * K,
        frustum_index=np.arange(K), summary={"planner": "rrtstar", "path_length": 8.0, "information_min": 1.0})


def _trace(fig, name):
    return next(t for t in fig.data if t.name == name)


def test_the_field_layer_starts_hidden_and_the_rest_shows(data):
    fig = build_figure(data)
    field = [t for t in fig.data if t.legendgroup == "field"]
    assert len(field) == 3 and all(t.visible == "legendonly" for t in field)
    assert field[0].name.startswith("field at z = ") and field[0].showlegend is not False  # one legend entry
    for name in ("scene mesh", "start", "goal", "camera at the selected pose"):
        assert _trace(fig, name).visible is None  # shown


def test_path_and_field_share_one_colour_scale_for_one_metric(data):
    assert data.field_metric == data.metric == "trace"
    fv = data.field_value
    res = _as_result(data, [0.5 * fv.min(), fv.min(), np.median(fv), fv.max(), 2.0 * fv.max()])
    fig = build_figure(res)
    path, field = _trace(fig, "path (trace)"), next(t for t in fig.data if t.name.startswith("field at z"))
    assert path.marker.colorscale == field.marker.colorscale
    assert (path.marker.cmin, path.marker.cmax) == (field.marker.cmin, field.marker.cmax)
    assert (path.line.cmin, path.line.cmax) == (path.marker.cmin, path.marker.cmax)
    values = np.concatenate([res.information, fv])
    log = values.max() > 100 * values[values > 0].min()
    lo, hi = (np.log10(values.min()), np.log10(values.max())) if log else (values.min(), values.max())
    assert path.marker.cmin == pytest.approx(lo, abs=1e-6) and path.marker.cmax == pytest.approx(hi, abs=1e-6)
    # another metric on the path: two scales, each its own
    other = build_figure(dataclasses.replace(res, metric="position_trace"))
    assert _trace(other, "path (position_trace)").marker.cmin is None
    assert next(t for t in other.data if t.name.startswith("field at z")).marker.cmin is None


def test_frustums_along_the_path_are_scaled_to_the_scene(data):
    assert path_frustum_length([[0, 0, 0], [10, 6, 3]], 4.0) == pytest.approx(0.05 * math.sqrt(145))
    assert path_frustum_length([[0, 0, 0], [1, 1, 1]], 4.0) == FRUSTUM_MIN_M
    assert path_frustum_length([[0, 0, 0], [100, 200, 10]], 4.0) == FRUSTUM_MAX_M
    assert path_frustum_length([[0, 0, 0], [10, 6, 3]], 0.3) == 0.3  # never past the camera's range
    assert path_frustum_length([[0, 0, 0], [10, 6, 3]], None) == pytest.approx(0.05 * math.sqrt(145))
    np.testing.assert_allclose(np.linalg.norm(data.frustum_corners, axis=1), 0.05 * math.sqrt(152))
    np.testing.assert_allclose(np.linalg.norm(data.pose_frustum_corners, axis=1), 4.0)  # the selected pose: its range
    fig = build_figure(_as_result(data, [1.0, 2.0, 3.0, 4.0, 5.0]))
    fr = _trace(fig, "camera frustums")
    pts = np.array([fr.x, fr.y, fr.z], dtype=float).T.reshape(5, 14, 3)  # apex, corners, breaks
    apex, corner = pts[:, 0], pts[:, 1]
    np.testing.assert_allclose(np.linalg.norm(corner - apex, axis=1), 0.05 * math.sqrt(152), atol=2e-3)


def test_the_ceiling_is_a_layer_of_its_own_that_starts_hidden(data):
    assert len(data.ceiling_triangles) == 2 and np.all(data.ceiling_triangles[:, :, 2] == 3.0)
    assert len(data.triangles) == 2 + 12  # the floor and the pillar (its top at 2.5 m included)
    assert np.any(np.all(data.triangles[:, :, 2] == 2.5, axis=1))
    fig = build_figure(data)
    ceiling = _trace(fig, "ceiling")
    assert ceiling.visible == "legendonly" and set(ceiling.z) == {3.0}
    assert max(_trace(fig, "scene mesh").z) == 2.5
