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
@pytest.mark.slow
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
@pytest.mark.slow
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
                    client="inline", cache_bytes=2**22, **kw)  # fmt: skip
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
@pytest.mark.slow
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


@pytest.mark.slow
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


@pytest.mark.slow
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


def _edit_meta(store, fn, reseal=False):
    """Edit the store's metadata with ``fn``; ``reseal``: recompute its checksum (a forged store
    whose values the value checks must still refuse)."""
    path = store / "zarr.json"
    doc = json.load(open(path))
    meta = doc["attributes"]["fisher_tiled_field"]
    fn(meta)
    if reseal:
        meta[tiled_mod.CHECKSUM_KEY] = tiled_mod._meta_digest(meta)
    json.dump(doc, open(path, "w"))


@pytest.mark.slow
def test_incomplete_and_bad_meta(store):
    _edit_meta(store, lambda m: m.update(complete=False), reseal=True)
    with pytest.raises(TiledFieldError, match="incomplete"):
        open_tiled(store)
    _edit_meta(store, lambda m: m.update(complete=True, kernel="nope"), reseal=True)
    with pytest.raises(TiledFieldError, match="kernel"):
        open_tiled(store)
    _edit_meta(store, lambda m: m.update(kernel="trace", blocks={"99.0.0": "0" * 64}), reseal=True)
    with pytest.raises(TiledFieldError, match="outside the grid"):
        open_tiled(store)
    _edit_meta(store, lambda m: m.update(version=1))
    with pytest.raises(TiledFieldError, match="format version '1', expected 2; rebuild the store"):
        open_tiled(store)


def _drop_block(m):
    m["blocks"].pop(sorted(m["blocks"])[0])


# the edits of the issue (a dropped block reads as zeros, a relabelled kernel, a changed visibility
# or voxel size) and the other keys: every one is refused by the checksum over all the metadata
META_EDITS = {
    "drop_block": _drop_block,
    "kernel": lambda m: m.update(kernel="position_trace"),
    "visibility_a2": lambda m: m["visibility"].update(a2=-5.0),
    "voxel_size": lambda m: m.update(voxel_size=0.5),
    "dtype": lambda m: m.update(dtype="float32"),
    "perturbation": lambda m: m.update(perturbation="centred" if m["perturbation"] == "global" else "global"),
    "sigma": lambda m: m.update(sigma=2 * m["sigma"]),
    "max_range": lambda m: m.update(max_range=None),
    "lower": lambda m: m.update(lower=[m["lower"][0] + 0.1, *m["lower"][1:]]),
    "block_voxels": lambda m: m.update(block_voxels=[8, 8, 8]),
    "landmarks_checksum": lambda m: m.update(landmarks_checksum="0" * 64),
    "inputs": lambda m: m["inputs"].update(n_landmarks=800),
    "arrays": lambda m: m["arrays"].update(kernels="0" * 64),
    "checksum": lambda m: m.update(meta_sha256="0" * 64),
    "extra_key": lambda m: m.update(note="x"),
}


@pytest.mark.parametrize("edit", sorted(META_EDITS))
def test_any_metadata_edit_is_refused(store, edit):
    _edit_meta(store, META_EDITS[edit])
    with pytest.raises(TiledFieldError) as info:
        open_tiled(store)
    msg = str(info.value)
    assert msg.startswith(f"{store}: the store's metadata ({store / 'zarr.json'}) does not match its checksum"), msg
    assert "\n" not in msg


@pytest.mark.parametrize("node,edit", [
    ("kernels", lambda d: d.update(fill_value=1.0)),
    ("kernels", lambda d: d["chunk_key_encoding"]["configuration"].update(separator=".")),
    ("kernels", lambda d: d.update(codecs=d["codecs"][:1])),
    ("landmarks", lambda d: d.update(shape=[d["shape"][0] - 1, 3])),
])  # fmt: skip
def test_array_metadata_edit_is_refused(store, node, edit):
    path = store / node / "zarr.json"
    doc = json.load(open(path))
    edit(doc)
    json.dump(doc, open(path, "w"))
    with pytest.raises(TiledFieldError, match=f"^{store}: the {node} array's metadata .* does not match the checksum "
                                              "recorded in the store's metadata"):  # fmt: skip
        open_tiled(store)


def test_store_records_its_inputs(tmp_path):
    pts, _ = _landmarks(50, seed=9)
    vis = _vis("quadratic")
    t = build_tiled(pts, LOWER, UPPER, VS, vis, tmp_path / "m.zarr", block_voxels=4, client="inline", **KW)
    same = tiled_mod.field_inputs(pts, LOWER, UPPER, VS, vis, **KW)
    assert t.inputs == same and open_tiled(tmp_path / "m.zarr").input_differences(same) == []
    fewer = tiled_mod.field_inputs(pts[:40], LOWER, UPPER, VS, vis, **KW)
    assert t.input_differences(fewer)[0] == ("n_landmarks", 50, 40)
    moved = tiled_mod.field_inputs(pts + 0.01, LOWER, UPPER, VS, vis, **KW)
    assert [d[0] for d in t.input_differences(moved)] == ["landmarks_sha256"]
    other = tiled_mod.field_inputs(pts, LOWER, UPPER, 0.5, vis, sigma=SIGMA, min_range=0.05, max_range=2.0)
    assert t.input_differences(other) == [("voxel_size", VS, 0.5), ("max_range", RMAX, 2.0)]
    assert tiled_mod.describe_input("n_landmarks", 800) == "800 landmarks"
    t.add_landmarks(pts[:3] + 0.5)  # an update records the new landmarks
    grown = tiled_mod.field_inputs(np.concatenate([pts, pts[:3] + 0.5]), LOWER, UPPER, VS, vis, **KW)
    assert open_tiled(tmp_path / "m.zarr").input_differences(grown) == []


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


@pytest.mark.slow
def test_field_imports_without_the_scale_extra():
    code = ("import sys\nfor m in ('dask', 'distributed', 'zarr'): sys.modules[m] = None\n"
            "import field\nfrom field import build_tiled, open_tiled\nprint('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr


# ------------------------------------------------------------------------------------------------ hostile files

# Each case runs in a subprocess under an address-space limit and a timeout (tests.helpers.run_bounded):
# the old reads hung on a FIFO and read /dev/zero without end.
_HOSTILE_CHILD = r"""
import json, os, shutil, sys
import numpy as np
from field import open_tiled
cases, src, work, ref = json.loads(os.environ["CASES"])
ref = np.load(ref)
out = {}
for name, op in cases:
    dst = os.path.join(work, name)
    shutil.copytree(src, dst, symlinks=True)
    kind, rel, arg = op
    target = os.path.join(dst, rel)
    if kind == "fifo":
        os.unlink(target); os.mkfifo(target)
    elif kind == "symlink":
        os.unlink(target); os.symlink(arg, target)
    elif kind == "oversize":
        with open(target, "r+b") as fh:
            fh.truncate(int(arg))
    elif kind == "folder":
        os.unlink(target); os.mkdir(target)
    elif kind == "delete":
        os.unlink(target)
    elif kind == "rename":
        os.replace(target, os.path.join(dst, arg))
    elif kind == "swap":
        other = os.path.join(dst, arg)
        os.replace(target, target + ".x"); os.replace(other, target); os.replace(target + ".x", other)
    elif kind == "extra":
        open(target, "wb").write(b"not a chunk")
    elif kind == "json":
        doc = json.load(open(target))
        node = doc
        *path, last = arg[0]
        for k in path:
            node = node[k]
        if arg[1] == "__delete__":
            node.pop(last, None)
        else:
            node[last] = arg[1]
        json.dump(doc, open(target, "w"))
    elif kind == "text":
        open(target, "w").write(arg)
    try:
        data = open_tiled(dst).subfield().kernel_data
        out[name] = "equal" if np.array_equal(data, ref) else "different"
    except ValueError as exc:
        out[name] = "ValueError: " + str(exc)
    except Exception as exc:
        out[name] = "other " + type(exc).__name__ + ": " + str(exc)
print(json.dumps(out))
"""


def _hostile(store, tmp_path, cases):
    from tests.helpers import run_bounded

    ref = tmp_path / "ref.npy"
    np.save(ref, open_tiled(store).subfield().kernel_data)
    work = tmp_path / "work"
    work.mkdir()
    env = {"CASES": json.dumps([cases, str(store), str(work), str(ref)])}
    res = run_bounded(_HOSTILE_CHILD, timeout=60, env=env)
    assert res.returncode == 0, res.stderr[-2000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


def _rel_chunks(store):
    return [os.path.relpath(c, store) for c in _chunk_files(store)]


@pytest.mark.slow
def test_hostile_chunk_files_are_refused_by_name(store, tmp_path):
    chunk = _rel_chunks(store)[3]
    cases = [
        ("fifo", ["fifo", chunk, None]),
        ("dev_zero", ["symlink", chunk, "/dev/zero"]),
        ("oversize", ["oversize", chunk, 2**30]),
        ("folder", ["folder", chunk, None]),
        ("meta_fifo", ["fifo", "zarr.json", None]),
        ("meta_dev_zero", ["symlink", "zarr.json", "/dev/zero"]),
        ("kernels_meta_fifo", ["fifo", "kernels/zarr.json", None]),
        ("landmarks_chunk_fifo", ["fifo", _rel_chunks_of(store, "landmarks")[0], None]),
    ]
    out = _hostile(store, tmp_path, cases)
    for name, (_, rel, _) in cases:
        msg = out[name]
        assert msg.startswith(f"ValueError: {tmp_path / 'work' / name}: "), (name, msg)
        assert os.path.join(name, rel) in msg and "\n" not in msg, (name, msg)
        kind = {"fifo": "a FIFO", "dev_zero": "a character device", "oversize": "more than the limit",
                "folder": "a folder"}.get(name, "a FIFO" if "fifo" in name else "character device")
        assert kind in msg, (name, msg)


def _rel_chunks_of(store, node):
    out = []
    for root, _, files in os.walk(store / node):
        out += [os.path.relpath(os.path.join(root, f), store) for f in files if f != "zarr.json"]
    return sorted(out)


def test_chunk_swapped_after_open_is_refused(store):
    f = open_tiled(store)
    chunk = _chunk_files(store)[2]
    os.unlink(chunk)
    os.mkfifo(chunk)
    with pytest.raises(TiledFieldError, match=f"block .*: {chunk} is a FIFO, not a regular file"):
        f.subfield()


@pytest.mark.slow
def test_fuzz_mutated_stores(store, tmp_path):
    """Edited metadata keys and values, dropped, renamed, swapped and replaced chunks, FIFOs and
    /dev/zero: each store opens with the original numbers or raises a one-line ValueError."""
    rng = np.random.default_rng(0)
    chunks = _rel_chunks(store)
    meta = json.load(open(store / "zarr.json"))["attributes"]["fisher_tiled_field"]
    values = [None, 0, -5, 0.5, 1e308, "x", [], {}, True, [1, 2, 3]]
    cases = []
    for key in sorted(meta):
        cases.append((f"del_{key}", ["json", "zarr.json", [["attributes", "fisher_tiled_field", key], "__delete__"]]))
        v = values[int(rng.integers(len(values)))]
        cases.append((f"set_{key}", ["json", "zarr.json", [["attributes", "fisher_tiled_field", key], v]]))
    for key in ("shape", "chunk_grid", "data_type", "fill_value", "codecs", "zarr_format"):
        v = values[int(rng.integers(len(values)))]
        cases.append((f"kernels_{key}", ["json", "kernels/zarr.json", [[key], v]]))
    cases += [
        ("meta_garbage", ["text", "zarr.json", "{not json"]),
        ("meta_deep", ["text", "zarr.json", "[" * 100000]),
        ("kernels_meta_garbage", ["text", "kernels/zarr.json", "[]"]),
        ("drop_chunk", ["delete", chunks[0], None]),
        ("rename_chunk", ["rename", chunks[1], "kernels/c/99"]),
        ("swap_chunks", ["swap", chunks[2], chunks[3]]),
        ("fifo_chunk", ["fifo", chunks[4], None]),
        ("zero_chunk", ["symlink", chunks[5], "/dev/zero"]),
        ("null_chunk", ["symlink", chunks[6], "/dev/null"]),
        ("extra_file", ["extra", "kernels/c/notes.txt", None]),  # not read: opens with the original numbers
    ]
    out = _hostile(store, tmp_path, cases)
    assert out.pop("extra_file") == "equal"
    assert len(out) == len(cases) - 1
    for name, msg in out.items():
        assert msg.startswith(f"ValueError: {tmp_path / 'work' / name}"), (name, msg)
        assert "\n" not in msg and len(msg) < 600, (name, msg)


# ------------------------------------------------------------------------------------------------ scheduler


def _serve(handler_factory):
    import socketserver
    import threading

    server = socketserver.ThreadingTCPServer(("127.0.0.1", 0), handler_factory)
    server.daemon_threads = True
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


@pytest.mark.timeout(40)
@pytest.mark.parametrize("server", ["http", "eager_text"])
@pytest.mark.slow
def test_scheduler_that_is_not_dask(tmp_path, monkeypatch, server):
    """An HTTP server waits for a request (no handshake within the timeout); a proxy that answers
    text at once (read by Dask as a frame length of 3 EiB): one line naming the key, in time."""
    import http.server
    import socketserver
    import time

    pytest.importorskip("distributed")

    class Eager(socketserver.BaseRequestHandler):
        def handle(self):
            self.request.sendall(b"HTTP/1.0 400 Bad Request\r\n\r\n")

    monkeypatch.setattr(tiled_mod, "SCHEDULER_TIMEOUT_S", 2.0)
    srv = _serve(http.server.SimpleHTTPRequestHandler if server == "http" else Eager)
    addr = f"tcp://127.0.0.1:{srv.server_address[1]}"
    pts, _ = _landmarks(20)
    t0 = time.monotonic()
    try:
        with pytest.raises(ConnectionError) as info:
            build_tiled(pts, LOWER, UPPER, VS, _vis("quadratic"), tmp_path / "m.zarr", client=addr,
                        client_key="--scheduler", **KW)  # fmt: skip
    finally:
        srv.shutdown()
    elapsed = time.monotonic() - t0
    msg = str(info.value)
    assert msg.startswith(f"--scheduler: {addr!r} is not a Dask scheduler ("), msg
    assert ("no Dask handshake within 2 s" if server == "http" else "a length of") in msg
    assert "\n" not in msg and elapsed < 2.0 + 3.0
    assert not os.path.exists(tmp_path / "m.zarr") and not os.path.exists(tmp_path / "m.zarr.tmp")


@pytest.mark.slow
def test_local_cluster_is_quiet():
    """Without -v no Dask INFO line reaches stderr (scheduler, nanny and worker processes)."""
    from tests.helpers import run_bounded

    pytest.importorskip("distributed")
    code = ("import logging\nlogging.basicConfig(level=logging.WARNING)\nfrom field import tiled\n"
            "ex = tiled._executor(None, 1)\nassert ex.client.submit(lambda: 41 + 1).result() == 42\n"
            "assert ':8787' not in ex.client.dashboard_link, ex.client.dashboard_link\n"
            "ex.close()\nprint('ok')")  # fmt: skip
    res = run_bounded(code, timeout=90, as_bytes=8 * 2**30)
    assert res.returncode == 0 and "ok" in res.stdout, res.stderr[-2000:]
    assert "INFO" not in res.stderr and "distributed." not in res.stderr, res.stderr[-2000:]


@pytest.mark.slow
def test_scheduler_address_of_a_dask_scheduler_is_accepted(dask_client):
    """The handshake probe passes a real scheduler: the address connects and runs tasks."""
    addr = dask_client.scheduler.address
    assert addr.startswith("tcp://")
    tiled_mod._probe_scheduler(addr, 5.0, "client")
    ex = tiled_mod._executor(addr, key="--scheduler")
    try:
        assert ex.run(lambda a, b: a * b, [(6, 7), (2, 3)], progress=False) == [42, 6]
    finally:
        ex.close()
