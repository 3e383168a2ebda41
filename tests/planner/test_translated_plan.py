"""A plan must not depend on where the map's origin is (issue 12, acceptance 2).

The ``room`` example, rebuilt as a mesh-file scene with a landmark file, and start, goal and
field box all translated by (100, 50, 0) m, plans the same path (shifted) with the same seed
and iteration limit, and the metric along it agrees to 1e-9 relative.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
import yaml

from planner import plan
from planner.api import example_scenarios
from planner.worlds import load_scenario
from scenes import build_world

SHIFT = np.array([100.0, 50.0, 0.0])
PATH_ATOL = 1e-6  # m: the same RRT* decisions, positions equal up to rounding of the shifted coordinates
METRIC_RTOL = 1e-9


def _floats(v):
    return [float(x) for x in v]


def _translated_room(tmp_path, perturbation="centred"):
    src = example_scenarios()["room"]
    sc = load_scenario(src)
    world = build_world(sc)
    mesh = world.mesh.copy()
    mesh.apply_translation(SHIFT)
    mesh.export(tmp_path / "room.ply")
    np.save(tmp_path / "landmarks.npy", world.landmarks + SHIFT)
    raw = yaml.safe_load(open(src, encoding="utf-8"))
    raw["name"] = "room_translated"
    raw["field"]["perturbation"] = perturbation
    raw["scene"] = {"mesh": "room.ply", "solids": [
        [_floats(np.asarray(b.center) - np.asarray(b.half_extents) + SHIFT),
         _floats(np.asarray(b.center) + np.asarray(b.half_extents) + SHIFT)] for b in world.solids]}
    raw["landmarks"] = {"source": "file", "file": "landmarks.npy"}
    raw["field"]["lower"] = _floats(world.bounds[0] + SHIFT)
    raw["field"]["upper"] = _floats(world.bounds[1] + SHIFT)
    for end in ("start", "goal"):
        raw[end]["position"] = _floats(np.asarray(raw[end]["position"]) + SHIFT)
    path = tmp_path / "room_translated.yaml"
    path.write_text(yaml.safe_dump(raw))
    return src, str(path), world


@pytest.mark.parametrize("metric", ["position_trace", "trace"])  # the default, and the one the old form broke
@pytest.mark.slow
def test_translated_room_plans_the_same_path(tmp_path, metric):
    src, moved, world = _translated_room(tmp_path)
    wm = build_world(load_scenario(moved))
    assert len(wm.solids) == len(world.solids) and wm.landmarks.shape == world.landmarks.shape
    np.testing.assert_allclose(wm.bounds, world.bounds + SHIFT, atol=1e-12)
    kw = dict(seed=3, max_iterations=600, time_limit=60.0, metric=metric)
    a = plan(src, **kw)
    b = plan(moved, **kw)
    assert a.solved and b.solved and a.iterations == b.iterations == 600
    assert a.positions.shape == b.positions.shape
    np.testing.assert_allclose(b.positions, a.positions + SHIFT, rtol=0, atol=PATH_ATOL)
    np.testing.assert_allclose(b.rotations, a.rotations, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.information, a.information, rtol=METRIC_RTOL, atol=0)
    assert abs(b.path_length - a.path_length) <= 1e-9 * a.path_length
    assert a.metric == b.metric == metric and os.path.basename(moved) == "room_translated.yaml"


@pytest.mark.slow
def test_global_perturbation_plans_differently_when_translated(tmp_path):
    """The old convention, pinned: the paper's global form sees the shift (its trace carries the
    lever arm from the origin), so the same seed plans another path or reads other values. (With the
    trace: the default position_trace is the same in both conventions.)"""
    src, moved, _ = _translated_room(tmp_path, perturbation="global")
    raw = yaml.safe_load(open(src, encoding="utf-8"))
    raw["field"]["perturbation"] = "global"
    orig = tmp_path / "room_global.yaml"
    orig.write_text(yaml.safe_dump(raw))
    kw = dict(seed=3, max_iterations=600, time_limit=60.0, metric="trace")
    a = plan(str(orig), **kw)
    b = plan(moved, **kw)
    assert a.solved and b.solved
    same_path = a.positions.shape == b.positions.shape and np.allclose(b.positions, a.positions + SHIFT, atol=1e-3)
    assert not same_path or not np.allclose(b.information, a.information, rtol=1e-3)
