"""Back-face culling with landmark normals: the field, the point cloud and the scenes wiring."""

from __future__ import annotations

import math

import numpy as np
import pytest

from field import ConeVisibility, HarmonicVisibility, InformationField, PointCloudInformation, QuadraticVisibility
from field.rotations import look_at, so3_exp
from field.tolerances import FIELD_VS_POINTCLOUD_RTOL

VIS = QuadraticVisibility.from_fov(half_fov=np.pi / 4)
ROUNDING_RTOL = 1e-12  # the same sums, landmarks added and removed in another order


def _scene(seed, n=150):
    rng = np.random.default_rng(seed)
    lm = rng.uniform([-1, -1, -1], [3, 3, 2], (n, 3))
    nrm = rng.normal(size=(n, 3))
    return rng, lm, nrm / np.linalg.norm(nrm, axis=1, keepdims=True)


def _rel(a, b):
    return np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300)


@pytest.mark.parametrize("kernel", ["trace", "info"])
@pytest.mark.parametrize("vis", [VIS, HarmonicVisibility.fit_cone(np.pi / 4, degree=4)], ids=["quadratic", "harmonic"])
def test_culled_field_equals_culled_pointcloud_at_voxel_centers(kernel, vis):
    rng, lm, nrm = _scene(3)
    f = InformationField.build(lm, (0, 0, 0), (2, 2, 1), 0.25, vis, kernel=kernel, sigma=0.3, max_range=2.5,
                               normals=nrm)  # fmt: skip
    plain = InformationField.build(lm, (0, 0, 0), (2, 2, 1), 0.25, vis, kernel=kernel, sigma=0.3, max_range=2.5)
    c = f.voxel_centers
    R = so3_exp(rng.normal(size=(len(c), 3)) * 2.0)
    pc = PointCloudInformation(lm, sigma=0.3, normals=nrm)
    ref = pc.metric(c, R, visibility=vis, max_range=2.5)
    assert _rel(f.metric(c, R, "trace"), ref) < FIELD_VS_POINTCLOUD_RTOL
    assert plain.normals is None and f.normals.shape == lm.shape
    # about half the landmarks face any point: with a non-negative visibility (the cone),
    # culling only removes information, and a real share of it
    cone = ConeVisibility(np.pi / 4)
    culled = pc.metric(c, R, visibility=cone, max_range=2.5)
    full = PointCloudInformation(lm, sigma=0.3).metric(c, R, visibility=cone, max_range=2.5)
    assert np.all(culled <= full) and culled.sum() < 0.8 * full.sum()
    if kernel == "info":
        assert _rel(f.information(c, R), pc.information(c, R, visibility=vis, max_range=2.5)) < FIELD_VS_POINTCLOUD_RTOL


def test_golden_wall_landmark_counts_only_in_front():
    """One landmark on a wall at y = 0 facing +y: seen from y = +1, not from y = -1."""
    lm = np.array([[0.5, 0.0, 0.5]])
    f = InformationField.build(lm, (0, -1.5, 0), (1, 1.5, 1), 1.0, VIS, normals=[[0.0, 1.0, 0.0]])
    front, back = np.array([[0.5, 1.0, 0.5]]), np.array([[0.5, -1.0, 0.5]])
    assert f.metric(front, look_at(lm - front), "trace", "nearest")[0] > 0.0
    assert f.metric(back, look_at(lm - back), "trace", "nearest")[0] == 0.0
    # every landmark facing every voxel: the same field as without normals
    g = InformationField.build(lm, (0, 0.5, 0), (1, 1.5, 1), 0.25, VIS, normals=[[0.0, 1.0, 0.0]])
    h = InformationField.build(lm, (0, 0.5, 0), (1, 1.5, 1), 0.25, VIS)
    np.testing.assert_array_equal(g.kernel_data, h.kernel_data)


def test_add_remove_save_load_with_normals(tmp_path):
    rng, lm, nrm = _scene(8)
    a, b = slice(0, 100), slice(100, None)
    for kernel in ("trace", "info"):
        full = InformationField.build(lm[a], (0, 0, 0), (2, 2, 1), 0.5, VIS, kernel=kernel, normals=nrm[a])
        full.add_landmarks(lm[b], normals=nrm[b])
        once = InformationField.build(lm, (0, 0, 0), (2, 2, 1), 0.5, VIS, kernel=kernel, normals=nrm)
        assert _rel(full.kernel_data, once.kernel_data) < ROUNDING_RTOL
        full.remove_landmarks(lm[b])
        part = InformationField.build(lm[a], (0, 0, 0), (2, 2, 1), 0.5, VIS, kernel=kernel, normals=nrm[a])
        assert np.max(np.abs(full.kernel_data - part.kernel_data)) <= ROUNDING_RTOL * np.abs(once.kernel_data).max()
        np.testing.assert_array_equal(full.normals, nrm[a])
        full.save(tmp_path / f"{kernel}.npz")
        back = InformationField.load(tmp_path / f"{kernel}.npz")
        np.testing.assert_array_equal(back.kernel_data, full.kernel_data)
        np.testing.assert_array_equal(back.normals, full.normals)
    plain = InformationField.build(lm, (0, 0, 0), (2, 2, 1), 0.5, VIS)
    assert plain.normals is None
    plain.save(tmp_path / "plain.npz")
    assert InformationField.load(tmp_path / "plain.npz").normals is None
    with pytest.raises(ValueError, match="normals: this field culls back faces"):
        once.add_landmarks(lm[:3])
    with pytest.raises(ValueError, match="normals: this field was built without normals"):
        plain.add_landmarks(lm[:3], normals=nrm[:3])


def test_normals_are_validated():
    lm = np.zeros((2, 3))
    with pytest.raises(ValueError, match=r"normals: expected 2 rows"):
        InformationField.build(lm, (0, 0, 0), (1, 1, 1), 0.5, VIS, normals=[[0.0, 0.0, 1.0]])
    with pytest.raises(ValueError, match=r"normals\[1\]: must be a unit vector"):
        InformationField.build(lm, (0, 0, 0), (1, 1, 1), 0.5, VIS, normals=[[0.0, 0.0, 1.0], [0.0, 2.0, 0.0]])
    with pytest.raises(ValueError, match=r"normals\[0\]: is not finite"):
        PointCloudInformation(lm, normals=[[math.nan, 0.0, 1.0], [0.0, 1.0, 0.0]])


@pytest.mark.slow
def test_scenes_wiring(tmp_path):
    import dataclasses

    import scenes
    from planner.worlds import load_scenario
    from scenes import ScenarioError, build_field, build_world, field_normals

    s = load_scenario("scenes/examples/two_walls.yaml")
    w = build_world(s)
    n = w.landmark_normals
    assert n.shape == w.landmarks.shape and np.allclose(np.linalg.norm(n, axis=1), 1.0)
    np.testing.assert_allclose(n, np.asarray(w.mesh.face_normals)[w.landmark_faces], atol=1e-12)
    assert field_normals(s, w) is None and build_field(s, w).normals is None
    sc = dataclasses.replace(s, field=dataclasses.replace(s.field, cull_backfaces=True))
    f = build_field(sc, w)
    np.testing.assert_array_equal(f.normals, n)
    # the walls' outer faces carry landmarks too: between the walls, culling removes them
    R = scenes.PoseSpec(position=(0, 0, 0), yaw_deg=-90.0).camera_rotation(s.camera)[None]
    P = np.array([[6.0, 1.0, 1.5]])
    assert f.metric(P, R)[0] <= build_field(s, w).metric(P, R)[0]  # the scenario's default metric
    np.savetxt(tmp_path / "lm.txt", w.landmarks[:50])
    from_file = dataclasses.replace(sc, landmarks=dataclasses.replace(sc.landmarks, source="file",
                                                                      file=str(tmp_path / "lm.txt")))  # fmt: skip
    wf = build_world(from_file)
    assert wf.landmark_normals is None
    with pytest.raises(ScenarioError, match="field.cull_backfaces"):
        build_field(from_file, wf)
