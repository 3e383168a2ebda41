"""Tiled fields (issue 17): the same numbers as the dense field, a Dask build, bad stores refused."""

import errno
import json
import os
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("zarr")

from field import HarmonicVisibility, InformationField, QuadraticVisibility, build_tiled, open_tiled  # noqa: E402
from field import tiled as tiled_mod  # noqa: E402
from field.tiled import TiledFieldError  # noqa: E402

# A grid whose corner and voxel are not round numbers (centres and bucket edges not exact in binary)
LOWER = np.array([-1.3, 0.17, -0.4])
UPPER = np.array([3.1, 3.6, 1.9])
VS = 0.3
SIGMA = 0.01
RMAX = 1.6


def _landmarks(n=300, seed=0):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(LOWER - 1.0, UPPER + 1.0, (n, 3))
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    return pts, nrm


def _vis(name):
    return QuadraticVisibility.from_fov(0.8) if name == "quadratic" else HarmonicVisibility.fit_cone(0.8, 4)


def _bits(a):
    a = np.ascontiguousarray(a)
    return a.view(np.uint32 if a.dtype == np.float32 else np.uint64)


def _assert_bitwise(tiled, dense):
    full = tiled.subfield()
    assert full.shape == dense.shape
    assert np.array_equal(full.lower, dense.lower)
    assert full.kernel_data.dtype == dense.kernel_data.dtype
    np.testing.assert_array_equal(_bits(full.kernel_data), _bits(dense.kernel_data))


KW = dict(sigma=SIGMA, min_range=0.05, max_range=RMAX)


@pytest.mark.parametrize("kernel", ["trace", "position_trace", "info"])
@pytest.mark.parametrize("vis", ["quadratic", "harmonic"])
@pytest.mark.parametrize("cull", [False, True])
def test_tiled_kernels_equal_dense_bitwise(tmp_path, kernel, vis, cull):
    pts, nrm = _landmarks()
    normals = nrm if cull else None
    dtype = np.float32 if kernel != "position_trace" else np.float64
    dense = InformationField.build(pts, LOWER, UPPER, VS, _vis(vis), kernel=kernel, dtype=dtype, normals=normals, **KW)
    t = build_tiled(pts, LOWER, UPPER, VS, _vis(vis), tmp_path / "m.zarr", kernel=kernel, dtype=dtype,
                    normals=normals, block_voxels=(5, 4, 3), client="inline", **KW)  # fmt: skip
    _assert_bitwise(t, dense)
    _assert_bitwise(open_tiled(tmp_path / "m.zarr"), dense)


@pytest.mark.parametrize("perturbation", ["global", "centred"])
def test_tiled_unlimited_range_and_global_form(tmp_path, perturbation):
    pts, _ = _landmarks(80, seed=3)
    vis = _vis("quadratic")
    kw = dict(sigma=SIGMA, kernel="info", perturbation=perturbation, dtype=np.float64)
    dense = InformationField.build(pts, LOWER, UPPER, VS, vis, **kw)
    t = build_tiled(pts, LOWER, UPPER, VS, vis, tmp_path / "m.zarr", block_voxels=6, client="inline", **kw)
    _assert_bitwise(t, dense)
    assert len(t.stored_blocks) == int(np.prod(t.n_blocks))


@pytest.mark.parametrize("cull", [False, True])
def test_tiled_add_remove_equal_dense(tmp_path, cull):
    pts, nrm = _landmarks(400, seed=1)
    vis = _vis("harmonic")
    n0 = 250
    nk = (lambda s: nrm[s]) if cull else (lambda s: None)
    kw = dict(kernel="trace", dtype=np.float32, **KW)
    dense = InformationField.build(pts[:n0], LOWER, UPPER, VS, vis, normals=nk(slice(0, n0)), **kw)
    t = build_tiled(pts[:n0], LOWER, UPPER, VS, vis, tmp_path / "m.zarr", normals=nk(slice(0, n0)), block_voxels=4,
                    client="inline", **kw)  # fmt: skip
    dense.add_landmarks(pts[n0:], nk(slice(n0, None)))
    t.add_landmarks(pts[n0:], nk(slice(n0, None)))
    _assert_bitwise(t, dense)
    gone = pts[[3, 7, 260, 399, 100]]
    dense.remove_landmarks(gone)
    t.remove_landmarks(gone)
    _assert_bitwise(t, dense)
    np.testing.assert_array_equal(t.landmarks, dense.landmarks)
    again = open_tiled(tmp_path / "m.zarr")
    _assert_bitwise(again, dense)
    np.testing.assert_array_equal(again.landmarks, dense.landmarks)
    with pytest.raises(ValueError, match="read-only"):
        again.add_landmarks(pts[:2], nk(slice(0, 2)))


def test_update_touches_only_reached_blocks(tmp_path, monkeypatch):
    pts, _ = _landmarks(200, seed=2)
    vis = _vis("quadratic")
    t = build_tiled(pts, LOWER, UPPER, VS, vis, tmp_path / "m.zarr", block_voxels=3, client="inline",
                    sigma=SIGMA, max_range=0.5)  # fmt: skip
    written = []
    real = tiled_mod._write_block
    monkeypatch.setattr(tiled_mod, "_write_block", lambda arr, spec, b, block: (written.append(b), real(arr, spec, b, block)))
    t.add_landmarks(np.array([[0.0, 1.0, 0.5]]))
    assert 0 < len(written) <= 27 < int(np.prod(t.n_blocks))


def test_unreached_blocks_are_not_stored(tmp_path):
    pts = np.array([[-1.0, 0.5, 0.0], [-0.9, 0.6, 0.1]])
    vis = _vis("quadratic")
    dense = InformationField.build(pts, LOWER, UPPER, VS, vis, sigma=SIGMA, max_range=0.7)  # both default to float64
    t = build_tiled(pts, LOWER, UPPER, VS, vis, tmp_path / "m.zarr", block_voxels=4, client="inline", sigma=SIGMA,
                    max_range=0.7)  # fmt: skip
    assert 0 < len(t.stored_blocks) < int(np.prod(t.n_blocks)) / 4
    meta = json.load(open(tmp_path / "m.zarr" / "zarr.json"))["attributes"]["fisher_tiled_field"]
    assert set(meta["blocks"]) == {f"{i}.{j}.{k}" for i, j, k in t.stored_blocks}
    _assert_bitwise(t, dense)
    assert t.stored_nbytes < t.dense_nbytes


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    pts, _ = _landmarks(300, seed=5)
    vis = _vis("harmonic")
    kw = dict(kernel="info", dtype=np.float32, **KW)
    dense = InformationField.build(pts, LOWER, UPPER, VS, vis, **kw)
    t = build_tiled(pts, LOWER, UPPER, VS, vis, tmp_path_factory.mktemp("q") / "m.zarr", block_voxels=4,
                    client="inline", cache_bytes=2**20, **kw)  # fmt: skip
    return dense, t


def _poses(n, seed, lower=LOWER, upper=UPPER):
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(seed)
    return rng.uniform(lower, upper, (n, 3)), Rotation.random(n, random_state=seed).as_matrix()


def _border_positions(t, n=400, seed=0, faces=True):
    """Positions on block faces, voxel faces (``faces``), within 1e-9 voxel of them and voxel
    centres, next to block borders."""
    rng = np.random.default_rng(seed)
    vs, bv = t.voxel_size, np.array(t.block_voxels)
    idx = rng.integers(0, 3, (n, 3)) + (rng.integers(0, np.array(t.n_blocks), (n, 3))) * bv - 1
    frac = rng.choice([0.0, 0.5, 1e-9, 1 - 1e-9] if faces else [0.5, 1e-9, 1 - 1e-9], (n, 3))
    return np.clip(t.lower + (idx + frac) * vs, t.lower, t.upper)


@pytest.mark.parametrize("interpolation", ["nearest", "trilinear"])
def test_tiled_queries_match_dense(pair, interpolation):
    dense, t = pair
    t.clear_cache()
    P, R = _poses(3000, 1)
    # exactly on a voxel face of this non-round grid, the nearest voxel is decided by rounding
    # (either side is right): those are tested on a round grid below
    B = _border_positions(t, faces=interpolation == "trilinear")
    P = np.concatenate([P, B, [dense.lower, dense.upper]])
    R = np.concatenate([R, np.tile(R[:1], (B.shape[0] + 2, 1, 1))])
    for metric in ("trace", "logdet", "min_eig", "position_trace"):
        a = dense.metric(P, R, metric=metric, interpolation=interpolation)
        b = t.metric(P, R, metric=metric, interpolation=interpolation)
        # same stored numbers; the sub-field's origin lower + i0 * voxel_size makes the voxel
        # coordinate of a position differ in the last bits (weights ~1e-16 relative)
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12 * np.abs(a[np.isfinite(a)]).max())
    np.testing.assert_allclose(t.information(P, R, interpolation=interpolation),
                               dense.information(P, R, interpolation=interpolation), rtol=1e-12, atol=1e-3)
    assert isinstance(t.metric(P[0], R[0], interpolation=interpolation), float)
    assert t.cache_stats["bytes"] <= max(t.cache_bytes, 2 * 6**3 * 25 * 21 * 4)


def test_tiled_queries_on_a_round_grid_to_the_last_bits(tmp_path):
    pts = np.random.default_rng(4).uniform([0, 0, 0], [4, 4, 2], (200, 3))
    vis = _vis("quadratic")
    kw = dict(kernel="trace", sigma=SIGMA, max_range=RMAX, dtype=np.float32)
    dense = InformationField.build(pts, [0, 0, 0], [4, 4, 2], 0.25, vis, **kw)
    t = build_tiled(pts, [0, 0, 0], [4, 4, 2], 0.25, vis, tmp_path / "m.zarr", block_voxels=5, client="inline", **kw)
    P, R = _poses(2000, 2, [0, 0, 0], [4, 4, 2])
    P = np.concatenate([P, _border_positions(t)])
    R = np.concatenate([R, np.tile(R[:1], (400, 1, 1))])
    for interpolation in ("nearest", "trilinear"):
        # the same voxels and weights here (round numbers); the values can still differ in the last
        # bit: the tiled query splits the batch per block, and small batches run the serial build
        # of the query kernel, compiled apart from the parallel one (fast-math contraction)
        np.testing.assert_allclose(t.metric(P, R, interpolation=interpolation),
                                   dense.metric(P, R, interpolation=interpolation), rtol=4e-15, atol=0)


def test_tiled_gradient_best_view_outside(pair):
    from field import best_view, field_gradient

    dense, t = pair
    P, R = _poses(200, 3)
    g0, g1 = field_gradient(dense, P, R, metric="logdet"), t.gradient(P, R, metric="logdet")
    for k in ("value", "d_position", "d_rotation"):
        np.testing.assert_allclose(getattr(g1, k), getattr(g0, k), rtol=1e-9, atol=1e-9)
    b0, b1 = best_view(dense, P[:20], metric="trace"), t.best_view(P[:20], metric="trace")
    np.testing.assert_allclose(b1.value, b0.value, rtol=1e-9)
    out = P[:3] + [[100.0, 0, 0]] * 3
    with pytest.raises(ValueError, match="outside"):
        t.metric(out, R[:3])
    assert np.isnan(t.metric(out, R[:3], outside="nan")).all()
    np.testing.assert_allclose(t.metric(out, R[:3], outside="clip"), dense.metric(out, R[:3], outside="clip"))


def test_subfield_budget_names_keys(pair, monkeypatch):
    dense, t = pair
    monkeypatch.setattr("field.limits.MAX_FIELD_BYTES", 1000)
    monkeypatch.setattr(tiled_mod, "check_field_size", __import__("field.limits", fromlist=["x"]).check_field_size)
    with pytest.raises(ValueError, match="field.lower/upper"):
        t.subfield()


# ------------------------------------------------------------------------------------------------ Dask


@pytest.fixture(scope="module")
def dask_client(request):
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    client = distributed.Client(cluster)

    def close():
        client.close()
        cluster.close()

    request.addfinalizer(close)
    return client


def test_dask_build_on_local_cluster(tmp_path, dask_client):
    pts, nrm = _landmarks(300, seed=7)
    vis = _vis("quadratic")
    kw = dict(kernel="info", dtype=np.float32, normals=nrm, **KW)
    dense = InformationField.build(pts, LOWER, UPPER, VS, vis, **kw)
    stats = {}
    t = build_tiled(pts, LOWER, UPPER, VS, vis, tmp_path / "m.zarr", block_voxels=4, client=dask_client,
                    blocks_per_task=3, progress=True, stats=stats, **kw)  # fmt: skip
    _assert_bitwise(t, dense)
    assert stats["tasks"] > 2 and len(stats["peak_rss_per_worker"]) == 2  # both workers did blocks


def test_unreachable_scheduler(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setattr(tiled_mod, "SCHEDULER_TIMEOUT_S", 1.0)
    pts, _ = _landmarks(20)
    with pytest.raises(ConnectionError, match="cannot reach the Dask scheduler at 'tcp://127.0.0.1:9'"):
        build_tiled(pts, LOWER, UPPER, VS, _vis("quadratic"), tmp_path / "m.zarr", client="tcp://127.0.0.1:9", **KW)
    assert not os.path.exists(tmp_path / "m.zarr") and not os.path.exists(tmp_path / "m.zarr.tmp")


# ------------------------------------------------------------------------------------------------ bad stores


@pytest.fixture
def store(tmp_path):
    pts, _ = _landmarks(200, seed=8)
    build_tiled(pts, LOWER, UPPER, VS, _vis("quadratic"), tmp_path / "m.zarr", block_voxels=4, client="inline", **KW)
    return tmp_path / "m.zarr"


def _chunk_files(store):
    out = []
    for root, _, files in os.walk(store / "kernels"):
        out += [os.path.join(root, f) for f in files if f != "zarr.json"]
    return sorted(out)


def test_not_a_field(tmp_path):
    import zarr

    with pytest.raises(TiledFieldError, match="no such tiled field store"):
        open_tiled(tmp_path / "nothing.zarr")
    (tmp_path / "empty.zarr").mkdir()
    with pytest.raises(TiledFieldError, match="not a tiled field store"):
        open_tiled(tmp_path / "empty.zarr")
    zarr.open_group(tmp_path / "other.zarr", mode="w").attrs["x"] = 1
    with pytest.raises(TiledFieldError, match="not a tiled field store"):
        open_tiled(tmp_path / "other.zarr")


def _edit_meta(store, fn):
    path = store / "zarr.json"
    doc = json.load(open(path))
    fn(doc["attributes"]["fisher_tiled_field"])
    json.dump(doc, open(path, "w"))


def test_incomplete_and_bad_meta(store):
    _edit_meta(store, lambda m: m.update(complete=False))
    with pytest.raises(TiledFieldError, match="incomplete"):
        open_tiled(store)
    _edit_meta(store, lambda m: m.update(complete=True, kernel="nope"))
    with pytest.raises(TiledFieldError, match="kernel"):
        open_tiled(store)
    _edit_meta(store, lambda m: m.update(kernel="trace", blocks={"99.0.0": "0" * 64}))
    with pytest.raises(TiledFieldError, match="outside the grid"):
        open_tiled(store)


@pytest.mark.parametrize("damage", ["truncate", "flip", "delete"])
def test_damaged_chunk(store, damage):
    f = open_tiled(store)
    chunk = _chunk_files(store)[len(_chunk_files(store)) // 2]
    raw = open(chunk, "rb").read()
    if damage == "truncate":
        open(chunk, "wb").write(raw[: len(raw) // 2])
    elif damage == "flip":
        open(chunk, "wb").write(raw[:-9] + bytes([raw[-9] ^ 0xFF]) + raw[-8:])
    else:
        os.unlink(chunk)
    with pytest.raises(TiledFieldError, match="block .* (cannot be read|does not match its checksum)"):
        f.subfield()


def test_tampered_landmarks(store):
    import zarr

    g = zarr.open_group(store, mode="r+")
    g["landmarks"][0, 0] = 123.0
    with pytest.raises(TiledFieldError, match="landmarks do not match"):
        open_tiled(store)


def test_full_disk_leaves_nothing(tmp_path, monkeypatch):
    pts, _ = _landmarks(100)
    vis = _vis("quadratic")
    old = build_tiled(pts, LOWER, UPPER, VS, vis, tmp_path / "m.zarr", block_voxels=4, client="inline", **KW)
    before = old.subfield().kernel_data.copy()
    calls = []

    def full(arr, spec, b, block):
        calls.append(b)
        if len(calls) > 3:
            raise OSError(errno.ENOSPC, "No space left on device")
        tiled_mod.__dict__["_real_write"](arr, spec, b, block)

    monkeypatch.setitem(tiled_mod.__dict__, "_real_write", tiled_mod._write_block)
    monkeypatch.setattr(tiled_mod, "_write_block", full)
    with pytest.raises(OSError, match="disk is full.*nothing was written"):
        build_tiled(pts[:50], LOWER, UPPER, VS, vis, tmp_path / "new.zarr", block_voxels=4, client="inline", **KW)
    assert not os.path.exists(tmp_path / "new.zarr") and not os.path.exists(tmp_path / "new.zarr.tmp")
    calls.clear()
    with pytest.raises(OSError, match="disk is full"):  # overwriting: the old store stays whole
        build_tiled(pts[:50], LOWER, UPPER, VS, vis, tmp_path / "m.zarr", block_voxels=4, client="inline",
                    overwrite=True, **KW)  # fmt: skip
    np.testing.assert_array_equal(open_tiled(tmp_path / "m.zarr").subfield().kernel_data, before)
    with pytest.raises(FileExistsError):
        build_tiled(pts, LOWER, UPPER, VS, vis, tmp_path / "m.zarr", client="inline", **KW)


def test_field_imports_without_the_scale_extra():
    code = ("import sys\nfor m in ('dask', 'distributed', 'zarr'): sys.modules[m] = None\n"
            "import field\nfrom field import build_tiled, open_tiled\nprint('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr
