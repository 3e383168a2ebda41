"""CollisionChecker.is_valid_many's one-kernel pre-pass (sphere and capsule robots without mesh
solids) against the numpy pre-pass it replaces: the same booleans pose by pose and the same
``last_stats``, in every built-in scene, near and far from surfaces, out of bounds, inside solids."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scenes import corridor, room, two_walls, warehouse
from scenes.collision import CollisionChecker
from scenes.tolerances import GRID_SAFETY, INSIDE_TOL

#: The built-in scenes (a small warehouse: its distance grid builds in well under a second).
SCENES = {
    "room": room,
    "two_walls": two_walls,
    "warehouse": functools.partial(warehouse, size=(10.0, 12.0, 4.0), rows=3, segments=2, shelf_height=3.0,
                                   cross_aisle=2.0, end_aisle=1.5),
    "corridor": corridor,
}

#: Robots of the fast path: (name, keyword arguments of CollisionChecker).
ROBOTS = {
    "sphere": dict(shape="sphere", radius=0.2, margin=0.05),
    "capsule": dict(shape="capsule", radius=0.2, length=0.4, margin=0.02),
}


@functools.cache
def _geometry(scene):
    return SCENES[scene]()


@functools.cache
def _checker(scene, robot, cover, bounded):
    """Checker of ``robot`` in ``scene``: exact box distances (``cover``) or the distance grid."""
    g = _geometry(scene)
    return CollisionChecker(g.mesh, g.solids, bounds=g.bounds if bounded else None, solids_cover_mesh=cover,
                            grid_pitch=0.08, **ROBOTS[robot])


def _poses(g, cc, rng, n=400):
    """Positions of every kind: uniform over the bounds grown by 0.5 m (some out of bounds), inside
    solid boxes (centres and random points), off box faces at the decision thresholds of the exact
    distance (inscribed and bounding radius +- GRID_SAFETY, +- 1e-9), on faces and just inside
    them (the inside test's tolerance), and near mesh surfaces."""
    lo, hi = g.bounds[0] - 0.5, g.bounds[1] + 0.5
    out = [rng.uniform(lo, hi, size=(n, 3))]
    boxes = list(g.solids)
    picks = [boxes[k] for k in rng.integers(0, len(boxes), size=n // 4)]
    out.append(np.array([b.center for b in picks]))
    out.append(np.array([np.asarray(b.center) + np.asarray(b.rotation) @ (rng.uniform(-1, 1, 3) * b.half_extents)
                         for b in picks]))
    offsets = []
    for r in (cc.inscribed_radius, cc.bounding_radius):
        for s in (-GRID_SAFETY, GRID_SAFETY, 0.0):
            for e in (-1e-9, 0.0, 1e-9):
                offsets.append(r + s + e)
    offsets += [0.0, -INSIDE_TOL / 2, -2 * INSIDE_TOL]  # on a face, within and past the inside tolerance
    faces = []
    for b in picks:
        axis = rng.integers(0, 3)
        sign = rng.choice([-1.0, 1.0])
        local = rng.uniform(-1, 1, 3) * b.half_extents
        local[axis] = sign * (b.half_extents[axis] + offsets[rng.integers(0, len(offsets))])
        faces.append(np.asarray(b.center) + np.asarray(b.rotation) @ local)
    out.append(np.array(faces))
    pts, idx = g.mesh.sample(n, return_index=True, seed=int(rng.integers(1 << 31)))
    normals = g.mesh.face_normals[idx]
    out.append(pts + normals * rng.uniform(-0.1, cc.bounding_radius + 0.3, size=(n, 1)))
    return np.ascontiguousarray(np.concatenate(out))


def _compare(cc, P, R=None):
    """The fast and the general path on the same poses: booleans, is_valid_many and last_stats."""
    assert cc._fast_prepass()
    fast = cc._valid_fast(P, R)
    fast_stats = dict(cc.last_stats)
    general = cc._valid_general(P, R)
    general_stats = dict(cc.last_stats)
    np.testing.assert_array_equal(fast, general)
    assert fast_stats == general_stats
    public = cc.is_valid_many(P, R)  # the public entry takes the fast path
    np.testing.assert_array_equal(public, general)
    assert cc.last_stats == general_stats
    return general_stats


@pytest.mark.parametrize("scene", sorted(SCENES))
@pytest.mark.parametrize("robot", sorted(ROBOTS))
@pytest.mark.parametrize("cover", [True, False], ids=["boxes", "grid"])
@pytest.mark.parametrize("bounded", [True, False], ids=["bounded", "unbounded"])
def test_fast_prepass_equals_the_general_path_pose_by_pose(scene, robot, cover, bounded):
    g = _geometry(scene)
    cc = _checker(scene, robot, cover, bounded)
    rng = np.random.default_rng(7)
    P = _poses(g, cc, rng)
    R = None
    if robot == "capsule":  # random orientations: fcl's answer depends on them
        q = rng.normal(size=(len(P), 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        w, x, y, z = q.T
        R = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                      2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                      2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=1).reshape(-1, 3, 3)
    stats = _compare(cc, P, R)
    # every stage decides some poses: the comparison covers each branch of the kernel (the walls
    # lie outside the bounds: inside-solid poses are counted as out of bounds there)
    for key in ("out_of_bounds" if bounded else "inside_solid", "grid_free", "grid_hit", "fcl"):
        assert stats[key] > 0, (key, stats)
    if not bounded:
        assert stats["out_of_bounds"] == 0
    assert stats["inside_mesh_solid"] == 0 and stats["poses"] == len(P)
    assert sum(stats[k] for k in ("out_of_bounds", "inside_solid", "grid_free", "grid_hit", "fcl")) == len(P)


@pytest.mark.filterwarnings("ignore:invalid value encountered in cast:RuntimeWarning")  # the numpy path's cast
def test_fast_prepass_far_off_the_grid():
    cc = _checker("room", "sphere", False, False)
    far = np.array([[1e6, 0.0, 0.0], [-1e300, 1e300, 0.0], [1e19, 1e19, 1e19]])  # off the grid: undecided -> fcl
    stats = _compare(cc, far)
    assert stats["fcl"] == 3 and stats["out_of_bounds"] == 0


def test_fast_prepass_matches_is_valid():
    g = _geometry("warehouse")
    cc = _checker("warehouse", "sphere", True, True)
    P = _poses(g, cc, np.random.default_rng(11), n=60)
    np.testing.assert_array_equal(cc.is_valid_many(P), [cc.is_valid(p) for p in P])


def test_fast_prepass_single_and_empty():
    cc = _checker("room", "sphere", True, True)
    centre = _geometry("room").bounds.mean(axis=0)
    single = cc.is_valid_many(centre)
    assert single.shape == (1,) and single.dtype == bool
    assert cc.is_valid_many(centre)[0] == cc._valid_general(centre[None], None)[0]
    empty = cc.is_valid_many(np.zeros((0, 3)))
    assert empty.shape == (0,) and empty.dtype == bool
    assert cc.last_stats == {"poses": 0, "out_of_bounds": 0, "inside_solid": 0, "inside_mesh_solid": 0,
                             "grid_free": 0, "grid_hit": 0, "fcl": 0}


def test_box_robot_and_mesh_solids_keep_the_general_path():
    g = _geometry("room")
    assert not CollisionChecker(g.mesh, g.solids, shape="box", size=(0.3, 0.3, 0.2), bounds=g.bounds)._fast_prepass()
    assert _checker("room", "sphere", True, True)._fast_prepass()


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scene=st.sampled_from(sorted(SCENES)), robot=st.sampled_from(sorted(ROBOTS)), cover=st.booleans(),
       data=st.data())
def test_fast_prepass_property(scene, robot, cover, data):
    g = _geometry(scene)
    cc = _checker(scene, robot, cover, True)
    lo, hi = g.bounds[0] - 1.0, g.bounds[1] + 1.0
    n = data.draw(st.integers(0, 30))
    coords = [[data.draw(st.floats(float(lo[k]), float(hi[k]), allow_nan=False)) for k in range(3)]
              for _ in range(n)]
    P = np.array(coords, dtype=np.float64).reshape(-1, 3)
    _compare(cc, P)


@pytest.mark.parametrize("positions, message", [
    (1.0, "positions: expected shape (N, 3) or (3,), got ()"),
    ([1.0, 2.0], "positions: expected shape (N, 3) or (3,), got (2,)"),
    ([[1.0, 2.0]], "positions: expected shape (N, 3) or (3,), got (1, 2)"),
    (np.zeros((2, 3, 1)), "positions: expected shape (N, 3) or (3,), got (2, 3, 1)"),
    ([[0.0, np.nan, 1.0]], "positions: must be finite"),
    ([np.inf, 0.0, 1.0], "positions: must be finite"),
])
def test_fast_prepass_keeps_the_input_checks(positions, message):
    cc = _checker("room", "sphere", True, True)
    with pytest.raises(ValueError) as err:
        cc.is_valid_many(positions)
    assert str(err.value) == message
