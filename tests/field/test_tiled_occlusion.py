"""Occlusion in the tiled build (issue 29, item 3): ``build_tiled(occluder=...)`` equals the dense
occluded build, the store records the setting, and a store is not reused across it."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import trimesh

pytest.importorskip("zarr")

from field import InformationField, build_tiled  # noqa: E402
from field.tiled import field_inputs  # noqa: E402
from field.visibility import HarmonicVisibility, QuadraticVisibility  # noqa: E402
from scenes.occlusion import HAS_EMBREE, Occlusion, RayOccluder  # noqa: E402

VIS_Q = QuadraticVisibility(a2=0.3, a1=0.5, a0=0.4)
VIS_H = HarmonicVisibility((0.5, 0.3, 0.1))

# a wall in the plane x = 0 (|y|, |z| < 2, 0.1 m thick) with landmarks on both sides; with 1 m
# voxels over [-3, 3]^3 and blocks of 3 voxels the block faces y = 0 and z = 0 cut across the
# wall and x = 0 runs inside it; blocks of (2, 4, 5) voxels cut it at other places
WALL = trimesh.creation.box((0.1, 4.0, 4.0))
_rng = np.random.default_rng(3)
LANDMARKS = np.vstack([_rng.normal([2.0, 0.0, 0.0], 0.4, (60, 3)), _rng.normal([-1.5, 0.5, 1.2], 0.4, (40, 3)),
                       _rng.uniform(-3.5, 3.5, (60, 3))])  # fmt: skip
LO, HI = [-3.0, -3.0, -3.0], [3.0, 3.0, 3.0]
KW = dict(sigma=0.01, min_range=0.05, max_range=4.0)


def _bits(a):
    a = np.ascontiguousarray(a)
    return a.view(np.uint32 if a.dtype == np.float32 else np.uint64)


@pytest.mark.parametrize("kernel, vis, block", [("trace", VIS_Q, 3), ("position_trace", VIS_H, (2, 4, 5)),
                                                ("info", VIS_Q, (2, 4, 5)), ("info", VIS_H, 3)])
def test_tiled_occluded_equals_dense_occluded_bitwise(tmp_path, kernel, vis, block):
    """Every stored number of the tiled occluded build is the dense occluded build's, bit for
    bit (the same rays, the same masked sums), on both sides of a wall that block faces cross;
    and the wall changed the field in blocks on both sides of those faces."""
    occ = Occlusion(WALL).line_of_sight()
    dense = InformationField.build(LANDMARKS, LO, HI, 1.0, vis, kernel=kernel, occluder=occ, **KW)
    plain = InformationField.build(LANDMARKS, LO, HI, 1.0, vis, kernel=kernel, **KW)
    tiled = build_tiled(LANDMARKS, LO, HI, 1.0, vis, tmp_path / "m.zarr", kernel=kernel, occluder=occ,
                        block_voxels=block, client="inline", **KW)  # fmt: skip
    assert tiled.occlusion is True
    full = tiled.subfield()
    assert full.occlusion is True and full.shape == dense.shape
    np.testing.assert_array_equal(_bits(full.kernel_data), _bits(dense.kernel_data))
    changed = np.any((dense.kernel_data != plain.kernel_data).reshape(*dense.shape, -1), axis=-1)
    assert changed[:3].any() and changed[3:].any()  # on both sides of x = 0
    assert changed[:, :3].any() and changed[:, 3:].any()  # and of the block face y = 0 across the wall


@pytest.mark.slow
def test_dask_workers_rebuild_the_scene_and_give_the_same_field(tmp_path):
    """On a local cluster of two worker processes the occluder travels as the mesh and each worker
    casts its own rays: the store is the dense occluded field, bit for bit."""
    distributed = pytest.importorskip("distributed")
    occ = Occlusion(WALL).line_of_sight()
    dense = InformationField.build(LANDMARKS, LO, HI, 1.0, VIS_Q, kernel="trace", occluder=occ, **KW)
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    client = distributed.Client(cluster)
    try:
        stats = {}
        t = build_tiled(LANDMARKS, LO, HI, 1.0, VIS_Q, tmp_path / "m.zarr", kernel="trace", occluder=occ,
                        block_voxels=3, client=client, blocks_per_task=1, stats=stats, **KW)  # fmt: skip
    finally:
        client.close()
        cluster.close()
    assert stats["tasks"] == 8 and len(stats["peak_rss_per_worker"]) == 2  # both workers did blocks
    np.testing.assert_array_equal(_bits(t.subfield().kernel_data), _bits(dense.kernel_data))


def test_block_visibility_is_chunked_by_the_pair_limit(tmp_path, monkeypatch):
    """A block's visibility is asked for in sub-blocks of at most OCCLUSION_BLOCK_PAIRS
    voxel-landmark pairs (bounded memory whatever the block size); the field does not change."""
    import field.pair_blocks as pb

    occ = Occlusion(WALL).line_of_sight()
    whole = build_tiled(LANDMARKS, LO, HI, 1.0, VIS_Q, tmp_path / "a.zarr", occluder=occ, block_voxels=6,
                        client="inline", **KW)  # fmt: skip
    calls = []

    def counting(c, lm, start, idx):
        calls.append(len(idx))
        return occ(c, lm, start, idx)

    monkeypatch.setattr(pb, "OCCLUSION_BLOCK_PAIRS", 500)  # the dense and the tiled build's one loop
    chunked = build_tiled(LANDMARKS, LO, HI, 1.0, VIS_Q, tmp_path / "b.zarr", occluder=counting, block_voxels=6,
                          client="inline", **KW)  # fmt: skip
    assert len(calls) > 20 and max(calls) <= 500
    np.testing.assert_array_equal(_bits(chunked.subfield().kernel_data), _bits(whole.subfield().kernel_data))


def test_occluder_pickles_as_its_mesh_and_is_cached_per_process():
    """The line of sight travels as the mesh's vertices and faces (no Embree object): an unpickled
    copy answers the same, and copies of one mesh share one ray-casting scene per process."""
    occ = Occlusion(WALL)
    los = occ.line_of_sight()
    blob = pickle.dumps(los)
    assert len(blob) < 4096  # 8 vertices, 12 faces, tolerances: no scene inside
    a, b = pickle.loads(blob), pickle.loads(blob)
    assert a.scene() is b.scene()
    centers = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    start = np.array([0, len(LANDMARKS), 2 * len(LANDMARKS)])
    idx = np.tile(np.arange(len(LANDMARKS)), 2)
    np.testing.assert_array_equal(a(centers, LANDMARKS, start, idx), occ.occluder(centers, LANDMARKS, start, idx))
    assert a.engine == ("embree" if HAS_EMBREE else "triangle")


def test_occluder_rejects_a_bad_mesh():
    with pytest.raises(ValueError, match=r"^vertices: expected shape \(N, 3\), got \(4,\)$"):
        RayOccluder(np.zeros(4), np.zeros((1, 3), dtype=np.int64))
    with pytest.raises(ValueError, match=r"^faces: expected at least one face of 3 vertex indices in \[0, 3\), "
                                         r"got shape \(1, 3\) with indices 0\.\.5$"):
        RayOccluder(np.zeros((3, 3)), np.array([[0, 1, 5]]))


def test_build_tiled_validates_occluder(tmp_path):
    with pytest.raises(ValueError, match=r"^occluder: expected a callable or None, got int$"):
        build_tiled(LANDMARKS, LO, HI, 1.0, VIS_Q, tmp_path / "m.zarr", occluder=3, client="inline", **KW)
    assert not (tmp_path / "m.zarr").exists()


def test_dask_build_needs_a_picklable_occluder(tmp_path):
    """On Dask the occluder must travel to the workers: a closure is refused up front, naming it."""
    distributed = pytest.importorskip("distributed")
    del distributed

    def local(c, lm, s, i):
        return np.ones(len(i), dtype=bool)

    with pytest.raises(ValueError, match=r"^occluder: must be picklable to run on Dask workers"):
        build_tiled(LANDMARKS, LO, HI, 1.0, VIS_Q, tmp_path / "m.zarr", occluder=local,
                    client=_FakeClient(), **KW)  # fmt: skip
    assert not (tmp_path / "m.zarr").exists()


class _FakeClient:
    """Stands in for a ``distributed.Client`` (the check happens before any task is submitted)."""


def test_store_records_occlusion_and_inputs_compare_it(tmp_path):
    """The store records the setting (metadata and inputs); a store built with occlusion differs
    from the inputs without it, and one without from the inputs with it."""
    occ = Occlusion(WALL).line_of_sight()
    t = build_tiled(LANDMARKS, LO, HI, 1.0, VIS_Q, tmp_path / "occ.zarr", occluder=occ, block_voxels=3,
                    client="inline", **KW)  # fmt: skip
    p = build_tiled(LANDMARKS, LO, HI, 1.0, VIS_Q, tmp_path / "plain.zarr", block_voxels=3, client="inline", **KW)
    assert t.occlusion is True and p.occlusion is False
    assert t.inputs["occlusion"] is True and p.inputs["occlusion"] is False
    with_occ = field_inputs(LANDMARKS, LO, HI, 1.0, VIS_Q, occlusion=True, **KW)
    without = field_inputs(LANDMARKS, LO, HI, 1.0, VIS_Q, **KW)
    assert t.input_differences(with_occ) == [] and p.input_differences(without) == []
    assert t.input_differences(without) == [("occlusion", True, False)]
    assert p.input_differences(with_occ) == [("occlusion", False, True)]
    with pytest.raises(ValueError, match=r"^occlusion: expected true or false, got 'yes'$"):
        field_inputs(LANDMARKS, LO, HI, 1.0, VIS_Q, occlusion="yes", **KW)


def test_older_store_without_the_setting_opens_as_without_occlusion(tmp_path):
    from field import open_tiled
    from field import tiled as tm

    p = build_tiled(LANDMARKS, LO, HI, 1.0, VIS_Q, tmp_path / "m.zarr", block_voxels=3, client="inline", **KW)
    raw = dict(p._raw)
    raw.pop("occlusion")
    raw["inputs"] = {k: v for k, v in raw["inputs"].items() if k != "occlusion"}
    tm._set_attrs(p.path, raw)
    old = open_tiled(p.path)
    assert old.occlusion is False and "occlusion" not in old.inputs
    assert old.input_differences(field_inputs(LANDMARKS, LO, HI, 1.0, VIS_Q, **KW)) == []
    assert old.input_differences(field_inputs(LANDMARKS, LO, HI, 1.0, VIS_Q, occlusion=True, **KW)) == [
        ("occlusion", False, True)]
    raw["occlusion"] = "yes"
    tm._set_attrs(p.path, raw)
    with pytest.raises(ValueError, match=r"not a valid tiled field store: meta\.occlusion: expected true or false, "
                                         r"got 'yes'"):
        open_tiled(p.path)


def test_occluded_store_refuses_updates(tmp_path):
    occ = Occlusion(WALL).line_of_sight()
    t = build_tiled(LANDMARKS, LO, HI, 1.0, VIS_Q, tmp_path / "m.zarr", occluder=occ, block_voxels=3,
                    client="inline", **KW)  # fmt: skip
    with pytest.raises(ValueError, match=r"^add_landmarks: this field was built with occlusion"):
        t.add_landmarks(LANDMARKS[:2])
    with pytest.raises(ValueError, match=r"^remove_landmarks: this field was built with occlusion"):
        t.remove_landmarks(LANDMARKS[:2])


# ----------------------------------------------------------------------------- the CLI and field.path
def _scenario_file(tmp_path, occlusion, path=None):
    import yaml

    from tests.scenes.test_scenes_scenario import MINIMAL

    scene = {"builtin": "warehouse", "params": {"size": [8.0, 8.0, 3.0], "rows": 2, "segments": 1,
                                                "shelf_height": 2.5}}  # fmt: skip
    field = {"voxel_size": 1.0, "occlusion": occlusion}
    if path is not None:
        field["path"] = path
    p = tmp_path / f"occ_{occlusion}_{path is not None}.yaml"
    p.write_text(yaml.safe_dump({**MINIMAL, "scene": scene, "field": field}))
    return p


def test_build_field_cli_with_occlusion_serves_the_dense_occluded_field(tmp_path, capsys):
    """``build-field`` with field.occlusion writes an occluded store; planning on it (field.path)
    reads the dense occluded field bit for bit; a scenario without occlusion refuses that store
    naming field.path and the setting."""
    from planner.cli import main
    from scenes import build_field, build_world
    from scenes.scenario import ScenarioError, load_scenario

    out = tmp_path / "map.zarr"
    src = _scenario_file(tmp_path, True)
    assert main(["build-field", str(src), "--out", str(out), "--scheduler", "inline", "--quiet",
                 "--dtype", "float64"]) == 0  # fmt: skip
    capsys.readouterr()
    dense_sc = load_scenario(src)
    world = build_world(dense_sc)
    dense = build_field(dense_sc, world)
    assert dense.occlusion is True
    served = build_field(load_scenario(_scenario_file(tmp_path, True, str(out))), world)
    assert served.occlusion is True
    np.testing.assert_array_equal(_bits(served.kernel_data), _bits(dense.kernel_data))
    with pytest.raises(ScenarioError, match=r"^field\.path: .*map\.zarr was built for occlusion in the build, the "
                                            r"scenario has no occlusion in the build; rebuild it"):
        build_field(load_scenario(_scenario_file(tmp_path, False, str(out))), world)
