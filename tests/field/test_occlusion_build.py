"""Occlusion in the field build: ``InformationField.build(occluder=...)`` and ``field.occlusion``."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from field import InformationField
from field.visibility import HarmonicVisibility, QuadraticVisibility
from scenes.occlusion import Occlusion

VIS_Q = QuadraticVisibility(a2=0.3, a1=0.5, a0=0.4)
VIS_H = HarmonicVisibility((0.5, 0.3, 0.1))

# a wall in the plane x = 0 (|y|, |z| < 2, 0.1 m thick); a cluster behind it, one in front of it
WALL = trimesh.creation.box((0.1, 4.0, 4.0))
_rng = np.random.default_rng(3)
BEHIND = _rng.normal([2.0, 0.0, 0.0], 0.2, (40, 3))
FRONT = _rng.normal([-1.5, 0.0, 3.2], 0.2, (25, 3))
LANDMARKS = np.vstack([BEHIND, FRONT])
BOX = ([-3.0, -3.0, -3.0], [3.0, 3.0, 3.0])


WALL_LO, WALL_HI = np.array([-0.05, -2.0, -2.0]), np.array([0.05, 2.0, 2.0])


def _plane_occluder(calls=None):
    """Exact line of sight for the wall (a box, by the slab test): the segment from a centre to a
    landmark misses ``[WALL_LO, WALL_HI]``."""

    def occluder(centers, landmarks, pair_start, pair_idx):
        if calls is not None:
            calls.append(int(pair_start[-1]))
        o = np.repeat(centers, np.diff(pair_start), axis=0)
        d = landmarks[pair_idx] - o
        with np.errstate(divide="ignore", invalid="ignore"):
            t0 = (WALL_LO - o) / d
            t1 = (WALL_HI - o) / d
        lo = np.nanmax(np.minimum(t0, t1), axis=1)
        hi = np.nanmin(np.maximum(t0, t1), axis=1)
        return ~((lo <= hi) & (hi >= 0.0) & (lo <= 1.0))

    return occluder


def _build(landmarks, kernel, occluder=None, visibility=VIS_Q, lower=BOX[0], upper=BOX[1], **kw):
    return InformationField.build(landmarks, lower, upper, 1.0, visibility, kernel=kernel, max_range=8.0,
                                  occluder=occluder, **kw)  # fmt: skip


def assert_same_sums(a, b):
    """Equal up to the rounding of the same terms summed in a different split (the kernels'
    vectorized sums over index ranges cut where hidden landmarks were): 1e-13 of the largest entry."""
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-13 * np.abs(b).max())


def _rows(field):
    return field.kernel_data.reshape(field.n_voxels, -1)


@pytest.mark.parametrize("kernel", ["trace", "position_trace", "info"])
def test_wall_hides_cluster_exactly(kernel):
    """In front of the wall (x < -1), where no ray to the cluster behind it passes the wall's edge,
    every kernel equals the kernel built without that cluster (to rounding); the field says so."""
    lo, hi = [-3.0, -1.0, -1.0], [-1.0, 1.0, 1.0]
    occluded = _build(LANDMARKS, kernel, _plane_occluder(), lower=lo, upper=hi)
    without = _build(FRONT, kernel, lower=lo, upper=hi)
    plain = _build(LANDMARKS, kernel, lower=lo, upper=hi)
    assert occluded.occlusion is True and plain.occlusion is False
    assert_same_sums(occluded.kernel_data, without.kernel_data)
    assert np.all(np.any(_rows(plain) != _rows(occluded), axis=1))  # the wall changed every voxel


@pytest.mark.parametrize("kernel", ["trace", "info"])
def test_clear_view_unchanged_and_partial_view_equals_visible_subset(kernel):
    """Over the whole box: a voxel that sees every landmark keeps the unoccluded kernel bit for
    bit; every voxel equals the kernel built from exactly the landmarks it sees."""
    occ = _plane_occluder()
    occluded = _build(LANDMARKS, kernel, occ)
    plain = _build(LANDMARKS, kernel)
    centers = occluded.voxel_centers
    vis = np.stack([occ(c[None], LANDMARKS, np.array([0, len(LANDMARKS)]), np.arange(len(LANDMARKS)))
                    for c in centers])  # fmt: skip
    clear = vis.all(axis=1)
    assert 0 < clear.sum() < len(centers)
    np.testing.assert_array_equal(_rows(occluded)[clear], _rows(plain)[clear])
    for v in np.flatnonzero(~clear)[::7]:
        sub = _build(LANDMARKS[vis[v]], kernel, lower=centers[v] - 0.5, upper=centers[v] + 0.5)
        assert_same_sums(_rows(occluded)[v], _rows(sub)[0])


def test_embree_occluder_matches_plane_wall():
    """The ray-cast occluder (scenes.occlusion) on the wall mesh gives the same field as the exact
    plane test (no landmark lies within the tolerance of the wall's edge here)."""
    a = _build(LANDMARKS, "trace", Occlusion(WALL).occluder)
    b = _build(LANDMARKS, "trace", _plane_occluder())
    np.testing.assert_array_equal(a.kernel_data, b.kernel_data)


def test_harmonic_and_culling_masked():
    """The generic kernels (harmonic basis) and back-face culling honour the mask too."""
    vis = VIS_H
    nrm = np.tile([-1.0, 0.0, 0.0], (len(LANDMARKS), 1))
    lo, hi = [-3.0, -1.0, -1.0], [-1.0, 1.0, 1.0]
    for kernel in ("trace", "info"):
        occluded = _build(LANDMARKS, kernel, _plane_occluder(), visibility=vis, lower=lo, upper=hi, normals=nrm)
        without = _build(FRONT, kernel, visibility=vis, lower=lo, upper=hi, normals=nrm[: len(FRONT)])
        assert_same_sums(occluded.kernel_data, without.kernel_data)


def test_blocks_bounded_by_pair_limit(monkeypatch):
    """The occluder is called on blocks of at most OCCLUSION_BLOCK_PAIRS pairs; the result does not
    depend on the blocking."""
    import field.pair_blocks as pb

    whole = _build(LANDMARKS, "trace", _plane_occluder())
    calls = []
    monkeypatch.setattr(pb, "OCCLUSION_BLOCK_PAIRS", 100)  # the dense and the tiled build's one loop
    blocked = _build(LANDMARKS, "trace", _plane_occluder(calls))
    assert len(calls) > 10 and max(calls) <= 100
    np.testing.assert_array_equal(whole.kernel_data, blocked.kernel_data)


def test_occluder_validated():
    with pytest.raises(ValueError, match=r"^occluder: expected a callable or None, got int$"):
        _build(LANDMARKS, "trace", 3)
    with pytest.raises(ValueError, match=r"^occluder: expected a \(\d+,\) bool array, got \(2,\) int64$"):
        _build(LANDMARKS, "trace", lambda c, lm, s, i: np.zeros(2, dtype=np.int64))


def test_occluded_field_refuses_updates():
    f = _build(LANDMARKS, "trace", _plane_occluder())
    with pytest.raises(ValueError, match=r"^add_landmarks: this field was built with occlusion"):
        f.add_landmarks(FRONT[:2])
    with pytest.raises(ValueError, match=r"^remove_landmarks: this field was built with occlusion"):
        f.remove_landmarks(FRONT[:2])


def test_saved_field_records_occlusion(tmp_path):
    f = _build(LANDMARKS, "trace", _plane_occluder())
    f.save(tmp_path / "occ.npz")
    g = InformationField.load(tmp_path / "occ.npz")
    assert g.occlusion is True
    np.testing.assert_array_equal(g.kernel_data, f.kernel_data)
    with np.load(tmp_path / "occ.npz") as z:
        meta = json.loads(z["meta"].item())
    assert meta["occlusion"] is True
    plain = _build(LANDMARKS, "trace")
    plain.save(tmp_path / "plain.npz")
    assert InformationField.load(tmp_path / "plain.npz").occlusion is False


def _rewrite_meta(src, dst, edit):
    with np.load(src) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(arrays.pop("meta").item())
    edit(meta)
    np.savez(dst, meta=np.array(json.dumps(meta)), **arrays)


def test_older_file_without_occlusion_loads_as_false_and_bad_value_refused(tmp_path):
    f = _build(LANDMARKS, "trace")
    f.save(tmp_path / "a.npz")
    _rewrite_meta(tmp_path / "a.npz", tmp_path / "old.npz", lambda m: m.pop("occlusion"))
    assert InformationField.load(tmp_path / "old.npz").occlusion is False
    _rewrite_meta(tmp_path / "a.npz", tmp_path / "bad.npz", lambda m: m.update(occlusion="yes"))
    with pytest.raises(ValueError, match=r"meta\.occlusion: expected true or false, got str"):
        InformationField.load(tmp_path / "bad.npz")


# ----------------------------------------------------------------------------- scenario option
def test_scenario_option_validated():
    from scenes.scenario import ScenarioError, scenario_from_dict
    from tests.scenes.test_scenes_scenario import MINIMAL as base

    assert scenario_from_dict(base).field.occlusion is False
    assert scenario_from_dict({**base, "field": {"occlusion": True}}).field.occlusion is True
    with pytest.raises(ScenarioError, match=r"field\.occlusion"):
        scenario_from_dict({**base, "field": {"occlusion": "yes"}})
    # a tiled store records the setting (tests/field/test_tiled_occlusion.py): the scenario may ask for it
    assert scenario_from_dict({**base, "field": {"occlusion": True, "path": "map.zarr"}}).field.occlusion is True


def test_build_field_with_occlusion_option():
    """scenes.build_field honours field.occlusion: the field records it and, among a warehouse's
    shelves, counts less at some voxels and never more."""
    from scenes import build_field, build_world
    from scenes.scenario import scenario_from_dict
    from tests.scenes.test_scenes_scenario import MINIMAL

    scene = {"builtin": "warehouse", "params": {"size": [12.0, 12.0, 4.0], "rows": 2, "segments": 1,
                                                "shelf_height": 3.0}}  # fmt: skip
    raw = {**MINIMAL, "scene": scene, "field": {"voxel_size": 1.0}}
    plain_sc = scenario_from_dict(raw, check_world=False)
    occ_sc = scenario_from_dict({**raw, "field": {"voxel_size": 1.0, "occlusion": True}}, check_world=False)
    world = build_world(plain_sc)
    plain, occ = build_field(plain_sc, world), build_field(occ_sc, world)
    assert plain.occlusion is False and occ.occlusion is True
    a, b = _rows(plain), _rows(occ)
    assert np.any(a != b)
    assert np.all(b[:, 0] <= a[:, 0] + 1e-9 * np.abs(a[:, 0]).max())  # fewer landmarks, never more weight


# ----------------------------------------------------------------------------- the packet pass
def _shelves():
    boxes = []
    rng = np.random.default_rng(11)
    for _ in range(12):
        b = trimesh.creation.box(rng.uniform(0.1, 2.0, 3))
        b.apply_translation(rng.uniform(-3.0, 3.0, 3))
        boxes.append(b)
    return trimesh.util.concatenate(boxes)


@pytest.mark.skipif(not __import__("scenes.occlusion").occlusion.HAS_EMBREE, reason="needs embreex")
def test_packet_pass_answers_as_the_per_ray_pass():
    """The 8-ray packets (rtcOccluded8 from each voxel centre) give exactly the per-ray embreex
    answers, on a cluttered scene with pair counts that are not multiples of 8 and landmarks at
    the centre itself."""
    mesh = _shelves()
    rng = np.random.default_rng(5)
    centers = rng.uniform(-4.0, 4.0, (300, 3))
    lm = np.vstack([rng.uniform(-4.0, 4.0, (200, 3)), centers[:3]])
    counts = rng.integers(0, 30, len(centers))
    counts[:3] = 5
    start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    idx = rng.integers(0, len(lm), int(start[-1])).astype(np.int64)
    idx[start[:3]] = len(lm) - 3 + np.arange(3)  # a landmark at its own centre: clear
    packets = Occlusion(mesh)
    assert packets._packet_scene() is not None
    per_ray = Occlusion(mesh)
    per_ray._packets = None
    a = packets.occluder(centers, lm, start, idx)
    b = per_ray.occluder(centers, lm, start, idx)
    assert 0.2 < a.mean() < 0.95 and a[start[:3]].all()
    np.testing.assert_array_equal(a, b)
    assert packets.rays_cast == per_ray.rays_cast == len(idx)


def test_packet_pass_falls_back_when_its_self_check_fails(monkeypatch, caplog):
    import scenes.occlusion as om

    monkeypatch.setattr(om, "_packets_self_check", lambda *a: False)
    occ = Occlusion(WALL)
    with caplog.at_level("WARNING", logger="scenes.occlusion"):
        field = _build(LANDMARKS, "trace", occ.occluder)
    if om._LIB is not None:
        assert "casting rays one by one" in caplog.text
    assert occ._packet_scene() is None
    np.testing.assert_array_equal(field.kernel_data, _build(LANDMARKS, "trace", _plane_occluder()).kernel_data)


@pytest.mark.skipif(not __import__("scenes.occlusion").occlusion.HAS_EMBREE, reason="needs embreex")
def test_packet_pass_equals_per_ray_on_the_room_examples_grid():
    """On the room example's 1 m grid (voxel centres and wall landmarks on round coordinates: rays
    graze the edges the boxes' faces share) the packet pass gives the per-ray answers, pair for pair
    (a packet scene built without Embree's robust mode lets 427 of these 59,721 rays slip through)."""
    import os

    from planner.worlds import load_scenario
    from scenes import EXAMPLES_DIR, build_world, field_max_range, field_normals

    sc = load_scenario(os.path.join(EXAMPLES_DIR, "room.yaml"))
    world = build_world(sc)
    pairs = []

    def grab(c, lm, start, idx):
        pairs.append((c.copy(), lm.copy(), start.copy(), idx.copy()))
        return np.ones(len(idx), dtype=bool)

    InformationField.build(world.landmarks, world.bounds[0], world.bounds[1], 1.0, VIS_Q, sigma=world.camera_sigma,
                           min_range=sc.camera.min_range, max_range=field_max_range(sc),
                           normals=field_normals(sc, world), occluder=grab)  # fmt: skip
    per_ray = Occlusion(world.mesh)
    per_ray._packets = None
    for c, lm, start, idx in pairs:
        np.testing.assert_array_equal(world.occlusion.occluder(c, lm, start, idx), per_ray.occluder(c, lm, start, idx))
    assert world.occlusion._packet_scene() is not None
