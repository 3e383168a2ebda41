"""The lattice max-min of the information between start and goal (planner.trajectory.maximin)."""

import math

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

import planner.trajectory.maximin as maximin
from planner.trajectory.maximin import lattice_bottleneck, maximin_path, shortest_path
from planner.worlds import load, world_and_field


def _grid(shape):
    shape = np.asarray(shape, np.int64)
    strides = np.array([shape[1] * shape[2], shape[2], 1], np.int64)
    ijk = np.stack(np.meshgrid(*(np.arange(n) for n in shape), indexing="ij"), -1).reshape(-1, 3)
    return shape, strides, ijk


def _mask(free, shape, strides, ijk):
    """Edge mask of a lattice whose position edges are free when both ends are."""
    mask = np.zeros(len(free), np.uint8)
    for a in range(3):
        i0 = np.flatnonzero(free & (ijk[:, a] < shape[a] - 1))
        mask[i0[free[i0 + strides[a]]]] |= np.uint8(1 << a)
    return mask


def _two_corridors():
    """5 x 3 x 1 positions, 4 yaws: start (0, 1), goal (4, 1); the middle row is blocked between
    them, so a path goes along y = 0 (a node of value 1 at x = 2, all yaws) or along y = 2 (value
    5 at x = 3 except 7 at yaw bin 2). Everything else is 10. The answer is 7."""
    shape, strides, ijk = _grid((5, 3, 1))
    free = ~((ijk[:, 1] == 1) & (ijk[:, 0] >= 1) & (ijk[:, 0] <= 3))
    n_pos, bins = len(free), 4
    values = np.full((bins, n_pos), 10.0)
    values[:, ~free] = -np.inf
    pos = {tuple(c[:2]): i for i, c in enumerate(ijk)}
    values[:, pos[2, 0]] = 1.0
    values[:, pos[3, 2]] = 5.0
    values[2, pos[3, 2]] = 7.0
    return values.reshape(-1), _mask(free, shape, strides, ijk), shape, strides, pos, n_pos


def test_two_corridors_closed_form():
    values, mask, shape, strides, pos, n_pos = _two_corridors()
    s, g = pos[0, 1], pos[4, 1]  # yaw bin 0
    assert lattice_bottleneck(values, mask, strides, s, g)[0] == 7.0
    assert lattice_bottleneck(values, mask, strides, s, g, buckets=1)[0] == 7.0
    path = shortest_path(values, 7.0, mask, strides, shape, s, g)
    p, b = path % n_pos, path // n_pos
    # 6 position steps along y = 2 and the fewest yaw steps to pass (3, 2) at bin 2 and back: 4
    assert len(path) == 11 and path[0] == s and path[-1] == g
    assert np.all(values[path] >= 7.0)
    assert np.count_nonzero(np.diff(p)) == 6 and np.count_nonzero(np.diff(b)) == 4
    assert len(shortest_path(values, 7.5, mask, strides, shape, s, g)) == 0
    # the upper corridor cut at (1, 2) (a -inf node is never entered): the low node decides
    cut = values.copy()
    cut[np.arange(4) * n_pos + pos[1, 2]] = -np.inf
    assert lattice_bottleneck(cut, mask, strides, s, g)[0] == 1.0
    assert np.all(cut[shortest_path(cut, 1.0, mask, strides, shape, s, g)] >= 1.0)
    # the goal's own value caps the answer
    low_goal = values.copy()
    low_goal[g] = 3.0
    assert lattice_bottleneck(low_goal, mask, strides, s, g)[0] == 3.0
    # no edge at all: not connected
    assert lattice_bottleneck(values, np.zeros_like(mask), strides, s, g)[0] == -np.inf


def test_shortest_path_metres_before_yaw_steps():
    """Route A (8 position steps) needs yaw bin 4 of 8 at one node (8 yaw steps there and back),
    route B (10 position steps) none: the shortest in metres is A, the fewest edges B."""
    shape, strides, ijk = _grid((7, 4, 1))
    x, y = ijk[:, 0], ijk[:, 1]
    free = ~(((y == 1) | (y == 2)) & (x >= 1) & (x <= 5))
    n_pos, bins = len(free), 8
    values = np.full((bins, n_pos), 10.0)
    values[:, ~free] = -np.inf
    node = int(np.flatnonzero((x == 3) & (y == 0))[0])
    values[:, node] = 1.0
    values[4, node] = 7.0
    values = values.reshape(-1)
    s, g = (int(np.flatnonzero((x == k) & (y == 1))[0]) for k in (0, 6))
    path = shortest_path(values, 7.0, _mask(free, shape, strides, ijk), strides, shape, s, g)
    p, b = path % n_pos, path // n_pos
    assert np.count_nonzero(np.diff(p)) == 8 and np.count_nonzero(np.diff(b)) == 8
    assert node in p and np.all(y[p] != 3)


def _brute_force(values, mask, strides, bins, s, g):
    """Binary search of a threshold, connectivity by scipy's connected_components."""
    n_pos = len(mask)
    rows, cols = [], []
    for a in range(3):
        i0 = np.flatnonzero(mask & (1 << a))
        for b in range(bins):
            rows.append(b * n_pos + i0)
            cols.append(b * n_pos + i0 + strides[a])
    for b in range(bins):
        rows.append(b * n_pos + np.arange(n_pos))
        cols.append(((b + 1) % bins) * n_pos + np.arange(n_pos))
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    weight = np.minimum(values[rows], values[cols])
    n = len(values)
    cand = np.unique(np.r_[weight[np.isfinite(weight)], values[s]])
    cand = cand[cand <= min(values[s], values[g])]

    def joined(t):
        keep = weight >= t
        graph = coo_matrix((np.ones(keep.sum()), (rows[keep], cols[keep])), shape=(n, n))
        labels = connected_components(graph, directed=False)[1]
        return labels[s] == labels[g]

    if len(cand) == 0 or not joined(cand[0]):
        return -np.inf
    lo, hi = 0, len(cand) - 1
    while lo < hi:
        mid = (lo + hi + 1) // 2
        lo, hi = (mid, hi) if joined(cand[mid]) else (lo, mid - 1)
    return cand[lo]


@pytest.mark.parametrize("seed", range(6))
def test_random_lattice_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    shape, strides, ijk = _grid((9, 7, 3))
    bins = int(rng.integers(4, 9))
    free = rng.random(len(ijk)) > 0.3
    s, g = 0, len(ijk) - 1
    free[[s, g]] = True
    values = np.round(rng.random((bins, len(ijk))) * 50) if seed % 2 else rng.random((bins, len(ijk)))
    values[:, ~free] = -np.inf
    if seed >= 2:  # start and goal above everything: the bottleneck is inside
        values[:, [s, g]] = 100.0
    values = values.reshape(-1)
    mask = _mask(free, shape, strides, ijk)
    expected = _brute_force(values, mask, strides, bins, s, g)
    assert expected < 100.0 or seed < 2
    for buckets in (1, 7, 1024):
        got, _ = lattice_bottleneck(values, mask, strides, s, g, buckets=buckets)
        assert got == expected
    if expected > -np.inf:
        path = shortest_path(values, expected, mask, strides, shape, s, g)
        assert path[0] == s and path[-1] == g and np.all(values[path] >= expected)


def _rz(yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros((len(yaw), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    return R


@pytest.fixture(scope="module")
def two_walls():
    sc = load("two_walls")
    world, fld = world_and_field(sc, need_field=True)
    return sc, world, fld


@pytest.mark.slow
def test_two_walls_path(two_walls):
    sc, world, fld = two_walls
    bins = 16
    res = maximin_path(sc, yaw_bins=bins)
    R_bc = np.asarray(sc.camera.mount())
    m = sc.objective.metric
    yaw_s = math.atan2(sc.start.rotation()[1, 0], sc.start.rotation()[0, 0])
    yaw_g = math.atan2(sc.goal.rotation()[1, 0], sc.goal.rotation()[0, 0])
    own = [fld.metric(np.asarray(p.position), _rz(np.array([y]))[0] @ R_bc, metric=m, interpolation="trilinear", outside="clip")
           for p, y in ((sc.start, yaw_s), (sc.goal, yaw_g))]  # fmt: skip
    assert res.message == "" and math.isfinite(res.value) and res.value > 0
    assert res.value <= min(own)
    assert res.position_step == 0.5 * fld.voxel_size and res.yaw_bins == bins and res.free_nodes <= res.nodes
    P, yaws = res.positions, res.yaws
    assert P.shape == (len(yaws), 3) and len(yaws) >= 3
    np.testing.assert_array_equal(P[0], sc.start.position)
    np.testing.assert_array_equal(P[-1], sc.goal.position)
    assert yaws[0] == pytest.approx(yaw_s, abs=1e-12)
    assert math.remainder(yaws[-1] - yaw_g, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    # the metric recomputed at every pose is not below the value
    v = fld.metric(P, _rz(yaws) @ R_bc, metric=m, interpolation="trilinear", outside="clip")
    assert np.all(v >= res.value * (1 - 1e-9))
    # consecutive lattice poses: one position step at the same yaw, or one yaw bin in place
    step, dyaw = res.position_step, 2 * math.pi / bins
    dp = np.linalg.norm(np.diff(P, axis=0), axis=1)
    dy = np.abs(np.diff(yaws))
    assert np.all(dy <= math.pi)
    pos_step = np.isclose(dp, step, atol=1e-9) & (dy < 1e-9)
    yaw_step = (dp < 1e-9) & np.isclose(dy, dyaw, atol=1e-9)
    assert np.all((pos_step | yaw_step)[1:-1])
    # start and goal: joined to a nearby free node by a straight segment (the lattice is aligned
    # with the voxel centres, the poses need not lie on it), turning at most half a yaw bin
    join = (dp <= math.sqrt(3) * step + 1e-9) & (dy <= dyaw / 2 + 1e-9)
    assert (join | pos_step | yaw_step)[0] and (join | pos_step | yaw_step)[-1]
    # aligned lattice: between nodes, along the position edges at the node's yaw, the metric
    # (position_trace: linear in the kernel data, trilinear along one axis) is not below the value
    f = np.linspace(0.0, 1.0, 11)
    inner = np.flatnonzero(pos_step)
    Pd = (P[inner, None] + f[None, :, None] * (P[inner + 1] - P[inner])[:, None]).reshape(-1, 3)
    yd = np.repeat(yaws[inner], len(f))
    vd = fld.metric(Pd, _rz(yd) @ R_bc, metric=m, interpolation="trilinear", outside="clip")
    assert np.all(vd >= res.value * (1 - 1e-9))
    assert res.path_length == pytest.approx(dp.sum())
    assert res.path_length >= np.linalg.norm(P[-1] - P[0])
    # collision-free at the nodes and densely along the segments
    t = np.linspace(0.0, 1.0, 21)
    dense = (P[:-1, None, :] + t[None, :, None] * np.diff(P, axis=0)[:, None, :]).reshape(-1, 3)
    assert np.all(world.collision.is_valid_many(dense, None))


def test_two_walls_matches_brute_force(two_walls):
    """An independent lattice (as the prototype: positions, yaws, interior edge checks) and the
    binary search on it, at the field's voxel size and 8 yaw bins."""
    sc, world, fld = two_walls
    bins, edge_checks = 8, 2
    step = fld.voxel_size
    res = maximin_path(sc, position_step=step, yaw_bins=bins, edge_checks=edge_checks)
    lo, hi = np.asarray(world.bounds[0]), np.asarray(world.bounds[1])
    # the voxel centres inside the bounds (fld.lower + (i + 1/2) step)
    centres = [fld.lower[a] + step * (np.arange(fld.shape[a]) + 0.5) for a in range(3)]
    axes = [c[(c >= lo[a] - 1e-9) & (c <= hi[a] + 1e-9)] for a, c in enumerate(centres)]
    shape, strides, ijk = _grid([len(x) for x in axes])
    P = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    free = np.asarray(world.collision.is_valid_many(P, None), bool)
    mask = np.zeros(len(P), np.uint8)
    for a in range(3):
        i0 = np.flatnonzero(free & (ijk[:, a] < shape[a] - 1))
        i0 = i0[free[i0 + strides[a]]]
        ok = np.ones(len(i0), bool)
        for f in np.arange(1, edge_checks + 1) / (edge_checks + 1):
            ok &= np.asarray(world.collision.is_valid_many(P[i0] + f * (P[i0 + strides[a]] - P[i0]), None), bool)
        mask[i0[ok]] |= np.uint8(1 << a)
    R_bc = np.asarray(sc.camera.mount())
    values = np.full((bins, len(P)), -np.inf)
    for b in range(bins):
        R = np.ascontiguousarray(np.broadcast_to(_rz(np.array([2 * np.pi * b / bins]))[0] @ R_bc, (free.sum(), 3, 3)))
        values[b, free] = fld.metric(P[free], R, metric=sc.objective.metric, interpolation="trilinear", outside="clip")
    values = values.reshape(-1)
    node = {}
    for label, pose in (("s", sc.start), ("g", sc.goal)):
        i = int(np.argmin(np.where(free, np.linalg.norm(P - np.asarray(pose.position), axis=1), np.inf)))
        yaw = math.atan2(pose.rotation()[1, 0], pose.rotation()[0, 0]) % (2 * math.pi)
        node[label] = (round(yaw / (2 * math.pi / bins)) % bins) * len(P) + i
        own = fld.metric(np.asarray(pose.position), _rz(np.array([yaw]))[0] @ R_bc, metric=sc.objective.metric,
                         interpolation="trilinear", outside="clip")  # fmt: skip
        node[label + "_own"] = own
    expected = _brute_force(values, mask, strides, bins, node["s"], node["g"])
    expected = min(expected, node["s_own"], node["g_own"])
    assert res.value == pytest.approx(expected, rel=1e-12)
    assert res.nodes == bins * len(P) and res.free_nodes == bins * int(free.sum())


def test_not_connected_result(two_walls, monkeypatch):
    sc = two_walls[0]
    monkeypatch.setattr(maximin, "lattice_bottleneck", lambda *a, **k: (-np.inf, 0))
    res = maximin_path(sc, yaw_bins=4)
    assert math.isnan(res.value) and math.isnan(res.path_length)
    assert res.positions.shape == (0, 3) and res.yaws.shape == (0,)
    assert "not connected" in res.message


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"position_step": 0.0}, "position_step"),
        ({"position_step": -0.5}, "position_step"),
        ({"position_step": float("nan")}, "position_step"),
        ({"position_step": float("inf")}, "position_step"),
        ({"position_step": True}, "position_step"),
        ({"position_step": "0.5"}, "position_step"),
        ({"yaw_bins": 3}, "yaw_bins"),
        ({"yaw_bins": 8.0}, "yaw_bins"),
        ({"yaw_bins": True}, "yaw_bins"),
        ({"edge_checks": -1}, "edge_checks"),
        ({"edge_checks": 1.5}, "edge_checks"),
    ],
)
def test_bad_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name):
        maximin_path("two_walls", **kwargs)


def test_lattice_too_large(two_walls):
    with pytest.raises(ValueError, match=r"position_step=0\.02, yaw_bins=64.*nodes"):
        maximin_path(two_walls[0], position_step=0.02)
