"""The tiled field's block cache (issue 31): LRU by bytes within its budget, exact hit and miss
counts, and queries answered from the resident blocks bit for bit as the dense field answers them."""

import numpy as np
import pytest

pytest.importorskip("zarr")

from field import HarmonicVisibility, InformationField, QuadraticVisibility, build_tiled, open_tiled  # noqa: E402
from field.limits import MIN_TILED_CACHE_BLOCKS  # noqa: E402

# A grid whose corner and voxel are not round numbers (voxel coordinates not exact in binary)
LOWER = np.array([-1.3, 0.17, -0.4])
UPPER = np.array([3.1, 3.6, 1.9])
VS = 0.3
KW = dict(sigma=0.01, min_range=0.05, max_range=1.6)
BV = 4  # voxels per block edge: a 15 x 12 x 8 grid of 4 x 3 x 2 blocks, edge blocks partial


#: Relative to the batch's largest value: the query kernels are compiled with fast-math
#: reassociation, so the last bits of a sum depend on the compiled loop (the dense field's own
#: serial and parallel builds differ there); the voxels and weights are the dense field's.
LAST_BITS = 1e-15
#: The same for the non-linear metrics (logdet, min_eig) and their gradients: the last-bit
#: differences of the information, amplified by its condition number (Cholesky, eigenvalues).
CONDITIONED = 1e-12


def _assert_same(b, a, what="", tol=LAST_BITS):
    """``b`` equals the dense answer ``a`` to the last bits: the same non-finite entries, the same
    finite ones within ``LAST_BITS`` of the largest."""
    a, b = np.asarray(a), np.asarray(b)
    assert b.shape == a.shape and b.dtype == a.dtype, what
    np.testing.assert_array_equal(np.isfinite(b), np.isfinite(a), err_msg=what)
    np.testing.assert_array_equal(b[~np.isfinite(a)], a[~np.isfinite(a)], err_msg=what)
    fin = np.isfinite(a)
    scale = np.abs(a[fin]).max() if fin.any() else 0.0
    np.testing.assert_allclose(b[fin], a[fin], rtol=0, atol=tol * scale, err_msg=what)


def _vis(name):
    return QuadraticVisibility.from_fov(0.8) if name == "quadratic" else HarmonicVisibility.fit_cone(0.8, 4)


def _landmarks(n=300, seed=0):
    rng = np.random.default_rng(seed)
    # a corner of the site left empty: some blocks are not stored
    return rng.uniform(LOWER - 1.0, [0.5, UPPER[1] + 1.0, UPPER[2] + 1.0], (n, 3))


def _poses(n, seed, lower=LOWER, upper=UPPER):
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    return rng.uniform(lower, upper, (n, 3)), Rotation.random(n, random_state=seed).as_matrix()


def _border_positions(t, n=400, seed=0):
    """Positions on and next to block faces, voxel faces and voxel centres, the grid's borders."""
    rng = np.random.default_rng(seed)
    bv = np.array(t.block_voxels)
    idx = rng.integers(0, 3, (n, 3)) + (rng.integers(0, np.array(t.n_blocks) + 1, (n, 3))) * bv - 1
    frac = rng.choice([0.0, 0.5, 1e-9, 1 - 1e-9], (n, 3))
    return np.clip(t.lower + (idx + frac) * t.voxel_size, t.lower, t.upper)


@pytest.fixture(scope="module", params=[("trace", "quadratic"), ("info", "harmonic"), ("trace", "harmonic")],
                ids=lambda p: "-".join(p))  # fmt: skip
def pair(request, tmp_path_factory):
    kernel, vis = request.param
    pts = _landmarks()
    kw = dict(kernel=kernel, dtype=np.float32, **KW)
    dense = InformationField.build(pts, LOWER, UPPER, VS, _vis(vis), **kw)
    t = build_tiled(pts, LOWER, UPPER, VS, _vis(vis), tmp_path_factory.mktemp("c") / "m.zarr", block_voxels=BV,
                    client="inline", **kw)  # fmt: skip
    assert 0 < len(t.stored_blocks) < int(np.prod(t.n_blocks))
    return dense, t


def _batch(t, n, seed):
    P, R = _poses(n, seed)
    B = _border_positions(t, seed=seed)
    P = np.concatenate([P, B, [t.lower, t.upper]])
    R = np.concatenate([R, _poses(B.shape[0] + 2, seed + 1)[1]])
    return P, R


def _metrics(t):
    return ("trace", "logdet", "min_eig", "position_trace") if t.kernel == "info" else ("trace",)


def _small(t):
    """The same store with the smallest cache it accepts."""
    return open_tiled(t.path, cache_bytes=MIN_TILED_CACHE_BLOCKS * t.cache_stats["slot_bytes"] + 4096)


@pytest.mark.parametrize("interpolation", ["nearest", "trilinear"])
@pytest.mark.parametrize("n", [300, 3000])  # the serial and the parallel kernels
def test_metric_information_gradient_equal_dense(pair, interpolation, n):
    from field import field_gradient

    dense, t = pair
    P, R = _batch(t, n, 1)
    t.clear_cache()
    for tt in (t, _small(t)):
        for metric in _metrics(t):
            what = f"{metric} {interpolation} budget={tt.cache_bytes}"
            tol = LAST_BITS if metric in ("trace", "position_trace") else CONDITIONED
            _assert_same(tt.metric(P, R, metric=metric, interpolation=interpolation),
                         dense.metric(P, R, metric=metric, interpolation=interpolation), what, tol)  # fmt: skip
            g1 = tt.gradient(P, R, metric=metric, interpolation=interpolation)
            g0 = field_gradient(dense, P, R, metric=metric, interpolation=interpolation)
            for k in ("value", "d_position", "d_rotation"):
                _assert_same(getattr(g1, k), getattr(g0, k), f"gradient {k} {what}", tol)
        if t.kernel == "info":
            _assert_same(tt.information(P, R, interpolation=interpolation),
                         dense.information(P, R, interpolation=interpolation))  # fmt: skip
    assert isinstance(t.metric(P[0], R[0], interpolation=interpolation), float)
    g = t.gradient(P[0], R[0], interpolation=interpolation)
    assert isinstance(g.value, float) and g.d_position.shape == (3,)


# ------------------------------------------------------------------------------------------------ the LRU

GRID_LO, GRID_HI, GRID_VS = np.zeros(3), np.array([10.0, 10.0, 2.0]), 0.25  # 10 x 10 x 2 blocks of 4^3 voxels


@pytest.fixture(scope="module")
def grid(tmp_path_factory):
    """A trace store of 200 blocks, those at x >= 7 m not stored (no landmark within range)."""
    pts = np.random.default_rng(3).uniform([0, 0, 0], [6, 10, 2], (400, 3))
    kw = dict(kernel="trace", sigma=0.01, max_range=1.0, dtype=np.float32)
    vis = _vis("quadratic")
    dense = InformationField.build(pts, GRID_LO, GRID_HI, GRID_VS, vis, **kw)
    t = build_tiled(pts, GRID_LO, GRID_HI, GRID_VS, vis, tmp_path_factory.mktemp("g") / "m.zarr", block_voxels=4,
                    client="inline", **kw)  # fmt: skip
    assert t.n_blocks == (10, 10, 2) and 100 < len(t.stored_blocks) < 200
    return dense, t


def _centre(t, b):
    """The centre of block ``b``: a trilinear query there reads only that block (with its margin)."""
    return t.lower + (np.array(b) * 4 + 2.0) * t.voxel_size


def _open(t, slots):
    """The store with a cache of exactly ``slots`` blocks."""
    s = t.cache_stats["slot_bytes"]
    return open_tiled(t.path, cache_bytes=slots * s + s // 4**3)  # and the pool's row of zeros


def _query(t, blocks):
    P = np.array([_centre(t, b) for b in blocks])
    return t.metric(P, np.broadcast_to(np.eye(3), (len(blocks), 3, 3)), interpolation="trilinear")


def _check_bytes(t):
    st = t.cache_stats
    resident = sum(t._cache.view(s).nbytes for s in t._cache.lru.values())
    assert st["bytes"] == resident == st["entries"] * st["slot_bytes"]
    assert st["bytes"] <= st["budget"] and st["pool_bytes"] <= st["budget"] and st["entries"] <= st["capacity"]


def test_lru_by_bytes_exact_counts_and_eviction_order(grid):
    dense, t0 = grid
    t = _open(t0, 30)
    st = t.cache_stats
    assert st["capacity"] == 30 and st["budget"] == 30 * st["slot_bytes"] + 40
    assert st["slot_bytes"] == 4**3 * 10 * 4  # 4^3 voxels, 10 float32 numbers each
    assert (st["hits"], st["misses"], st["hit_rate"], st["entries"], st["bytes"], st["evictions"]) == (0, 0, None, 0, 0, 0)
    b = t.stored_blocks[:31]
    _query(t, b[:30])  # one batch: 30 misses, all resident
    _check_bytes(t)
    st = t.cache_stats
    assert (st["hits"], st["misses"], st["entries"], st["evictions"]) == (0, 30, 30, 0)
    assert t.cached_blocks == b[:30]
    _query(t, [b[0]])  # a hit: b[0] becomes the most recently used
    assert t.cached_blocks == b[1:30] + [b[0]]
    _query(t, [b[30]])  # a miss: the least recently used (b[1]) goes
    _check_bytes(t)
    st = t.cache_stats
    assert (st["hits"], st["misses"], st["entries"], st["evictions"]) == (1, 31, 30, 1)
    assert t.cached_blocks == b[2:30] + [b[0], b[30]]
    assert st["hit_rate"] == 1 / 32
    _query(t, b[2:30] + [b[0], b[30]])  # all resident: 30 hits, nothing read
    assert (t.cache_stats["hits"], t.cache_stats["misses"]) == (31, 31)
    empty = [x for x in np.ndindex(*t.n_blocks) if x not in set(t.stored_blocks)][:3]
    assert np.array_equal(_query(t, empty), np.zeros(3))  # blocks not stored read as zeros, no lookup
    assert (t.cache_stats["hits"], t.cache_stats["misses"]) == (31, 31)
    t.clear_cache()
    assert (t.cache_stats["entries"], t.cache_stats["bytes"], t.cached_blocks) == (0, 0, [])


def test_batch_larger_than_the_cache_is_answered_in_pieces(grid):
    dense, t0 = grid
    t = _open(t0, 27)
    P, R = _poses(4000, 5, GRID_LO, GRID_HI)  # reads every stored block: more than 27
    for interpolation in ("nearest", "trilinear"):
        _assert_same(t.metric(P, R, interpolation=interpolation), dense.metric(P, R, interpolation=interpolation))
        _check_bytes(t)
    st = t.cache_stats
    assert st["entries"] == 27 and st["evictions"] > 0 and st["misses"] >= len(t.stored_blocks)
    assert t.metric(np.zeros((0, 3)), np.zeros((0, 3, 3))).shape == (0,)


def test_cache_budget_below_the_minimum_is_refused(grid):
    _, t = grid
    slot = t.cache_stats["slot_bytes"]
    assert _open(t, MIN_TILED_CACHE_BLOCKS).cache_stats["capacity"] == MIN_TILED_CACHE_BLOCKS == 27
    small = MIN_TILED_CACHE_BLOCKS * slot + 39
    with pytest.raises(ValueError, match=rf"^cache_bytes: must hold at least 27 blocks of this store \(.*"
                                         rf"{MIN_TILED_CACHE_BLOCKS * slot + 40} bytes.*\), got {small}$"):  # fmt: skip
        open_tiled(t.path, cache_bytes=small)
    for bad in (0, -1, float("nan"), float("inf"), True, "1e9"):
        with pytest.raises(ValueError, match=rf"^cache_bytes: must be a positive number of bytes, got {bad!r}$"):
            open_tiled(t.path, cache_bytes=bad)


def test_default_budget_is_raised_to_the_minimum(grid, monkeypatch):
    from field import tiled

    _, t = grid
    assert open_tiled(t.path).cache_bytes == tiled.DEFAULT_CACHE_BYTES
    monkeypatch.setattr(tiled, "DEFAULT_CACHE_BYTES", 1000)  # fewer than 27 blocks of this store
    assert open_tiled(t.path).cache_bytes == MIN_TILED_CACHE_BLOCKS * t.cache_stats["slot_bytes"] + 40
    assert open_tiled(t.path).cache_stats["capacity"] == MIN_TILED_CACHE_BLOCKS


def test_subfield_leaves_the_cache_alone(grid):
    dense, t0 = grid
    t = _open(t0, 30)
    b = t.stored_blocks[:5]
    _query(t, b)
    before = (t.cached_blocks, t.cache_stats)
    sub = t.subfield()  # every block of the store, more than the cache holds
    assert (t.cached_blocks, t.cache_stats) == before
    np.testing.assert_array_equal(sub.kernel_data, dense.kernel_data)
