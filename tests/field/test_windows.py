"""Matchable windows in the field build and the point cloud: ``windows=LandmarkWindows(...)``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from field import InformationField, PointCloudInformation
from field.metrics import METRICS
from field.rotations import yaw_to_matrix
from field.visibility import HarmonicVisibility, QuadraticVisibility
from field.windows import LandmarkWindows

VIS_Q = QuadraticVisibility(a2=0.3, a1=0.5, a0=0.4)
VIS_H = HarmonicVisibility((0.5, 0.3, 0.1))
BOX = ([-3.0, -3.0, -1.0], [3.0, 3.0, 1.0])

_rng = np.random.default_rng(7)
LANDMARKS = _rng.uniform([-4, -4, -1.5], [4, 4, 1.5], (120, 3))
_ax = _rng.normal(size=(120, 3))
AXIS = _ax / np.linalg.norm(_ax, axis=1, keepdims=True)
WINDOWS = LandmarkWindows(_rng.uniform(0.5, 2.0, 120), _rng.uniform(2.5, 5.0, 120), AXIS,
                          _rng.uniform(0.6, 2.0, 120))  # fmt: skip


def _field(kernel, windows=WINDOWS, visibility=VIS_Q, landmarks=LANDMARKS, **kw):
    return InformationField.build(landmarks, BOX[0], BOX[1], 0.5, visibility, kernel=kernel, max_range=6.0,
                                  windows=windows, **kw)  # fmt: skip


def _centre_poses(field, n=60, seed=0):
    rng = np.random.default_rng(seed)
    c = field.voxel_centers[rng.choice(field.n_voxels, n, replace=False)]
    return c, yaw_to_matrix(rng.uniform(-math.pi, math.pi, n))


@pytest.mark.parametrize("visibility", [VIS_Q, VIS_H], ids=["quadratic", "harmonic"])
def test_field_equals_point_cloud_with_windows_at_voxel_centres(visibility):
    """Every metric of the info field built with windows equals the exact point cloud with the
    same windows at voxel centres (nearest voxel: the centre's own kernel), and the windows
    changed the values (the comparison is not the unwindowed one)."""
    f = _field("info", visibility=visibility)
    t, R = _centre_poses(f)
    pc = PointCloudInformation(LANDMARKS, windows=WINDOWS)
    plain = PointCloudInformation(LANDMARKS)
    a = f.information(t, R)
    b = pc.information(t, R, visibility, max_range=6.0)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-10 * np.abs(b).max())
    assert np.abs(plain.information(t, R, visibility, max_range=6.0) - b).max() > 1e-3 * np.abs(b).max()
    for name in METRICS:
        fa = f.metric(t, R, metric=name)
        fb = pc.metric(t, R, visibility, metric=name, max_range=6.0)
        finite = np.isfinite(fb)
        np.testing.assert_array_equal(np.isfinite(fa), finite, err_msg=name)
        np.testing.assert_allclose(fa[finite], fb[finite], rtol=1e-6, atol=1e-9 * np.abs(fb[finite]).max(),
                                   err_msg=name)  # fmt: skip


@pytest.mark.parametrize("kernel", ["trace", "position_trace"])
def test_scalar_field_equals_point_cloud_with_windows(kernel):
    f = _field(kernel)
    t, R = _centre_poses(f, seed=1)
    pc = PointCloudInformation(LANDMARKS, windows=WINDOWS)
    np.testing.assert_allclose(f.metric(t, R), pc.metric(t, R, VIS_Q, metric=kernel, max_range=6.0), rtol=1e-9)


def test_landmark_outside_its_window_contributes_nothing():
    """A landmark whose window excludes every voxel centre (a cone pointing away from the box, or
    a distance range beyond it) leaves the kernel bit-identical to the build without it; one
    whose window holds every centre gives the plain build's kernel."""
    base = LANDMARKS[:30]
    w_all = LandmarkWindows(np.zeros(31), np.full(31, 50.0), np.tile([0.0, 0.0, 1.0], (31, 1)), np.full(31, math.pi))
    without = _field("info", windows=w_all.take(slice(0, 30)), landmarks=base)
    far = np.array([[0.0, 0.0, 5.0]])  # above the box: every centre is below it
    cone_away = LandmarkWindows(np.r_[w_all.min_distance[:30], 0.0], np.r_[w_all.max_distance[:30], 50.0],
                                np.vstack([w_all.axis[:30], [[0.0, 0.0, 1.0]]]),
                                np.r_[w_all.half_angle[:30], 0.5])  # fmt: skip
    too_near = LandmarkWindows(np.r_[w_all.min_distance[:30], 20.0], np.r_[w_all.max_distance[:30], 50.0],
                               w_all.axis, w_all.half_angle)  # fmt: skip
    for w in (cone_away, too_near):
        f = _field("info", windows=w, landmarks=np.vstack([base, far]))
        np.testing.assert_array_equal(f.kernel_data, without.kernel_data)
    plain = InformationField.build(np.vstack([base, far]), BOX[0], BOX[1], 0.5, VIS_Q, kernel="info", max_range=6.0)
    full = _field("info", windows=w_all, landmarks=np.vstack([base, far]))
    np.testing.assert_array_equal(full.kernel_data, plain.kernel_data)
    assert full.matchable and not plain.matchable


def test_window_mask_is_the_distance_range_and_the_cone():
    w = LandmarkWindows([1.0], [3.0], [[1.0, 0.0, 0.0]], [math.radians(30)])
    t = np.array([[2.0, 0, 0], [0.5, 0, 0], [3.5, 0, 0], [2.0, 2.0 * math.tan(math.radians(29)), 0],
                  [2.0, 2.0 * math.tan(math.radians(31)), 0], [-2.0, 0, 0]])  # fmt: skip
    np.testing.assert_array_equal(w.mask(t, [[0.0, 0.0, 0.0]])[:, 0], [True, False, False, True, False, False])


def test_from_observations_scales_by_ratio_and_focal():
    w = LandmarkWindows.from_observations([2.0], [4.0], [[0, 0, 1.0]], [0.2], scale_ratio=2.0, max_angle_deg=45.0,
                                          focal_ratio=0.5)  # fmt: skip
    assert w.min_distance.tolist() == [0.5] and w.max_distance.tolist() == [4.0]
    assert w.half_angle[0] == pytest.approx(0.2 + math.pi / 4)
    assert LandmarkWindows.from_observations([1.0], [2.0], [[0, 0, 1.0]], [3.0], max_angle_deg=90).half_angle[0] == math.pi


@pytest.mark.parametrize("kwargs, message", [
    ({"scale_ratio": 0.5}, "scale_ratio: must be a number in [1, 100], got 0.5"),
    ({"scale_ratio": float("nan")}, "scale_ratio: must be a number in [1, 100], got nan"),
    ({"max_angle_deg": -1}, "max_angle_deg: must be a number in [0, 180] deg, got -1"),
    ({"max_angle_deg": True}, "max_angle_deg: must be a number in [0, 180] deg, got True"),
    ({"focal_ratio": 0.0}, "focal_ratio: must be a finite number > 0, got 0.0"),
])  # fmt: skip
def test_from_observations_validation_names_the_argument(kwargs, message):
    with pytest.raises(ValueError) as e:
        LandmarkWindows.from_observations([1.0], [2.0], [[0, 0, 1.0]], [0.1], **kwargs)
    assert str(e.value) == message


@pytest.mark.parametrize("args, message", [
    (([-1.0], [2.0], [[0, 0, 1.0]], [0.1]), "windows.min_distance[0]: must be >= 0 m, got -1.0"),
    (([3.0], [2.0], [[0, 0, 1.0]], [0.1]), "windows.max_distance[0]: must be >= min_distance (3.0 m), got 2.0"),
    (([1.0], [2.0], [[0, 0, 2.0]], [0.1]), "windows.axis[0]: must be a unit vector"),
    (([1.0], [2.0], [[0, 0, 1.0]], [4.0]), "windows.half_angle[0]: must be in [0, pi] rad, got 4.0"),
    (([1.0, 1.0], [2.0], [[0, 0, 1.0]], [0.1]), "windows.min_distance: expected shape (1,) (one per landmark)"),
    (([np.nan], [2.0], [[0, 0, 1.0]], [0.1]), "windows.min_distance[0]: must be finite, got nan"),
])  # fmt: skip
def test_windows_validation_names_the_array(args, message):
    with pytest.raises(ValueError) as e:
        LandmarkWindows(*args)
    assert str(e.value).startswith(message)


def test_build_refuses_wrong_windows_and_updates():
    with pytest.raises(ValueError, match=r"^windows: expected 120 windows \(one per landmark\), got 30$"):
        _field("trace", windows=WINDOWS.take(slice(0, 30)))
    with pytest.raises(ValueError, match=r"^windows: expected a field.windows.LandmarkWindows or None, got dict$"):
        _field("trace", windows={})
    with pytest.raises(ValueError, match=r"^windows: expected 120 windows"):
        PointCloudInformation(LANDMARKS, windows=WINDOWS.take(slice(0, 30)))
    f = _field("trace")
    with pytest.raises(ValueError, match=r"^add_landmarks: this field was built with matchable windows"):
        f.add_landmarks([[0.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match=r"^remove_landmarks: this field was built with matchable windows"):
        f.remove_landmarks(LANDMARKS[:1])


def test_saved_field_records_matchable_and_old_files_load_as_off(tmp_path):
    f = _field("position_trace")
    f.save(tmp_path / "w.npz")
    g = InformationField.load(tmp_path / "w.npz")
    assert g.matchable is True
    np.testing.assert_array_equal(g.kernel_data, f.kernel_data)
    plain = _field("position_trace", windows=None)
    plain.save(tmp_path / "p.npz")
    assert InformationField.load(tmp_path / "p.npz").matchable is False
    # a file written before the key existed: no "matchable" in its metadata
    import json

    with np.load(tmp_path / "p.npz") as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays["meta"]))
    del meta["matchable"]
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(tmp_path / "old.npz", **arrays)
    assert InformationField.load(tmp_path / "old.npz").matchable is False
