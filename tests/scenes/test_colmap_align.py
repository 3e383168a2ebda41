"""Gauges of a real map (issue 28, item 4): ``landmarks.transform`` as 3x4 or 4x4,
``landmarks.align.camera_centres`` (the similarity fitted to known camera positions), and
``plan()`` of a scenario given as a dict."""

from __future__ import annotations

import logging
import os

import numpy as np
import pytest
import yaml

from planner.worlds import load_scenario
from scenes import EXAMPLES_DIR, ScenarioError
from scenes.colmap import apply_similarity, load_colmap
from scenes.landmark_sources import colmap_model

pytest.importorskip("pycolmap")

EXAMPLE = os.path.join(EXAMPLES_DIR, "colmap_room.yaml")
MODEL = os.path.join(EXAMPLES_DIR, "colmap_room", "sparse")


def _example():
    d = yaml.safe_load(open(EXAMPLE, encoding="utf-8").read())
    d["scene"]["mesh"] = os.path.join(EXAMPLES_DIR, "colmap_room", "room.ply")
    d["landmarks"]["path"] = MODEL
    return d


def _load(tmp_path, d, check_world=False):
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(d))
    return load_scenario(p, check_world=check_world)


def _example_similarity():
    d = _example()
    return d["landmarks"]["scale"], np.array(d["landmarks"]["transform"], dtype=np.float64)


def _unaligned():
    d = _example()["landmarks"]
    return load_colmap(MODEL, d["min_track_length"], d["max_reprojection_error"])


def _write_centres(path, names, centres, header="# image_name x y z (m, world frame)\n"):
    with open(path, "w", encoding="utf-8") as f:
        f.write(header)
        for n, c in zip(names, centres):
            f.write(f"{n} {float(c[0])!r} {float(c[1])!r} {float(c[2])!r}\n")
    return path


def _aligned_dict(tmp_path, names=None, centres=None):
    """The example with landmarks.align instead of scale and transform; the known centres are the
    model's centres mapped by the example's similarity (so the fit must find that similarity)."""
    scale, T = _example_similarity()
    base = _unaligned()
    known, _ = apply_similarity(base.camera_centers, None, scale, T)
    f = _write_centres(tmp_path / "centres.txt", base.image_names if names is None else names,
                       known if centres is None else centres)  # fmt: skip
    d = _example()
    del d["landmarks"]["scale"], d["landmarks"]["transform"]
    d["landmarks"]["align"] = {"camera_centres": str(f)}
    return d, base, known


# ----------------------------------------------------------------------------- transform 3x4 / 4x4
def test_transform_3x4_is_the_4x4_without_its_last_row(tmp_path):
    full = _load(tmp_path, _example())
    d = _example()
    d["landmarks"]["transform"] = d["landmarks"]["transform"][:3]
    short = _load(tmp_path, d)
    assert short.landmarks.transform == full.landmarks.transform
    assert short.landmarks.transform[3] == (0.0, 0.0, 0.0, 1.0)
    np.testing.assert_array_equal(colmap_model(short.landmarks).points, colmap_model(full.landmarks).points)


def test_transform_3x4_rotation_only(tmp_path):
    """``[R | t]`` with a pure rotation (scale 1): points x -> R x + t."""
    th = 0.3
    R = np.array([[np.cos(th), -np.sin(th), 0.0], [np.sin(th), np.cos(th), 0.0], [0.0, 0.0, 1.0]])
    t = np.array([1.0, 2.0, 0.5])
    d = _example()
    del d["landmarks"]["scale"]
    d["landmarks"]["transform"] = np.hstack([R, t[:, None]]).tolist()
    s = _load(tmp_path, d)
    np.testing.assert_allclose(colmap_model(s.landmarks).points, _unaligned().points @ R.T + t, atol=1e-12)


BAD_TRANSFORMS = [
    ([[1, 0, 0, 0], [0, 1, 0, 0]], r"^landmarks\.transform: expected a 3x4 or 4x4 list of lists, got list"),
    ([[1, 0, 0, 0]] * 5, r"^landmarks\.transform: expected a 3x4 or 4x4 list of lists"),
    ([[1, 0, 0], [0, 1, 0], [0, 0, 1]], r"^landmarks\.transform\[0\]: "),
    ([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]],
     r"^landmarks\.transform: last row must be \[0, 0, 0, 1\], got \[0\.0, 0\.0, 1\.0, 1\.0\]"),
    ([[1, 0.5, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]], r"^landmarks\.transform: not a similarity"),  # shear
    ([[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]], r"^landmarks\.transform: not a similarity"),  # per-axis scale
    ([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, -1, 0]], r"^landmarks\.transform: not a similarity"),  # a reflection
    ([[1, 0, 0, 1e9], [0, 1, 0, 0], [0, 0, 1, 0]], r"^landmarks\.transform\[0\]\[3\]: translation must be within"),
]


@pytest.mark.parametrize("transform,match", BAD_TRANSFORMS, ids=[m for _, m in BAD_TRANSFORMS])
def test_bad_transform_names_the_key(tmp_path, transform, match):
    d = _example()
    d["landmarks"]["transform"] = transform
    with pytest.raises(ScenarioError, match=match):
        _load(tmp_path, d)


# ----------------------------------------------------------------------------- align
def test_align_recovers_the_similarity(tmp_path, caplog):
    d, base, known = _aligned_dict(tmp_path)
    with caplog.at_level(logging.INFO, logger="scenes"):
        s = _load(tmp_path, d)
        m = colmap_model(s.landmarks)
    scale, T = _example_similarity()
    ref, _ = apply_similarity(base.points, None, scale, T)
    np.testing.assert_allclose(m.points, ref, atol=1e-9)
    np.testing.assert_allclose(m.camera_centers, known, atol=1e-9)
    s_T = float(np.cbrt(np.linalg.det(T[:3, :3])))  # the example's transform is a similarity of its own
    np.testing.assert_allclose(m.normals, base.normals @ (T[:3, :3] / s_T).T, atol=1e-9)
    a = m.alignment
    assert a["n_matched"] == len(base.image_names) == 47 and a["n_inliers"] == 47 and a["outlier_images"] == []
    assert abs(a["landmarks.scale"] - scale * s_T) < 1e-9
    np.testing.assert_allclose(np.array(a["landmarks.transform"])[:3, :3] * a["landmarks.scale"], scale * T[:3, :3],
                               atol=1e-9)  # fmt: skip
    np.testing.assert_allclose(np.array(a["landmarks.transform"])[:3, 3], T[:3, 3], atol=1e-9)
    assert a["residual_rms_m"] < 1e-9 and a["camera_centres"] == str(tmp_path / "centres.txt")
    assert "landmarks.align: 47 of 47 model images matched in " in caplog.text
    assert "residual rms" in caplog.text


def test_align_misregistered_image_left_out_and_noise_reported(tmp_path, caplog):
    base = _unaligned()
    scale, T = _example_similarity()
    known, _ = apply_similarity(base.camera_centers, None, scale, T)
    rng = np.random.default_rng(0)
    known = known + rng.normal(0.0, 0.01, known.shape)
    known[5] += [2.0, 0.0, 0.0]  # one image's known centre is wrong by 2 m
    d, _, _ = _aligned_dict(tmp_path, centres=known)
    with caplog.at_level(logging.INFO, logger="scenes"):
        a = colmap_model(_load(tmp_path, d).landmarks).alignment
    assert a["outlier_images"] == [base.image_names[5]] and a["n_inliers"] == 46
    assert 0.005 < a["residual_rms_m"] < 0.03 and a["residual_max_all_m"] > 1.5
    assert abs(a["landmarks.scale"] / (scale * np.cbrt(np.linalg.det(T[:3, :3]))) - 1.0) < 0.01
    assert f"1 image(s) left out of the fit (residual over 5 times the median): ['{base.image_names[5]}']" in caplog.text


def test_align_subset_and_names_with_spaces(tmp_path):
    """Only some images have known centres; a name may contain spaces (the last 3 fields are x y z)."""
    d, base, known = _aligned_dict(tmp_path)
    f = tmp_path / "centres.txt"
    lines = [f"{n} {float(c[0])!r} {float(c[1])!r} {float(c[2])!r}" for n, c in zip(base.image_names[:10], known[:10])]
    lines.insert(3, "")
    lines.append("an image not in the model.png 1 2 3")
    f.write_text("\n".join(lines) + "\n")
    a = colmap_model(_load(tmp_path, d).landmarks).alignment
    assert a["n_matched"] == 10 and a["residual_rms_m"] < 1e-9


def _bad_centres(tmp_path, text):
    d, _, _ = _aligned_dict(tmp_path)
    (tmp_path / "centres.txt").write_bytes(text if isinstance(text, bytes) else text.encode())
    return d


BAD_ALIGN = [
    (lambda tp, d: d["landmarks"].update(transform=[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]),
     r"^landmarks\.align: landmarks\.transform and landmarks\.align together: give one"),
    (lambda tp, d: d["landmarks"].update(scale=2.0),
     r"^landmarks\.scale: only used without landmarks\.align \(the alignment estimates the scale\), got 2\.0"),
    (lambda tp, d: d["landmarks"].update(align={"camera_centres": "nowhere.txt"}),
     r"^landmarks\.align\.camera_centres: file not found: 'nowhere\.txt'"),
    (lambda tp, d: d["landmarks"].update(align={"camera_center": "x"}),
     r"^landmarks\.align\.camera_center: unknown key; expected one of \['camera_centres'\]"),
    (lambda tp, d: d["landmarks"].update(source="file", file=os.path.join(EXAMPLES_DIR, "colmap_room", "room.ply"),
                                         path=None, min_track_length=2, max_reprojection_error=None),
     r"^landmarks\.align\.camera_centres: only used with landmarks\.source: colmap"),
]


@pytest.mark.parametrize("mutate,match", BAD_ALIGN, ids=[m for _, m in BAD_ALIGN])
def test_bad_align_keys(tmp_path, mutate, match):
    d, _, _ = _aligned_dict(tmp_path)
    mutate(tmp_path, d)
    with pytest.raises(ScenarioError, match=match):
        _load(tmp_path, d)


@pytest.mark.slow
def test_bad_centre_files_name_the_key_and_line(tmp_path):
    base = _unaligned()
    n = base.image_names
    key = r"^landmarks\.align\.camera_centres: "
    cases = [
        (f"{n[0]} 1 2 3\n{n[1]} 1 2\n", key + r"camera centres file .*centres\.txt, line 2: expected `image_name x y z`"
                                             r", got 3 field\(s\)"),
        (f"{n[0]} 1 2 3\n{n[1]} 1 two 3\n", key + r".*line 2: x y z must be numbers, got '1 two 3'"),
        (f"{n[0]} 1 nan 3\n", key + r".*line 1: coordinates must be finite and within \+-"),
        (f"{n[0]} 1 2 3\n{n[0]} 1 2 3\n", key + rf".*line 2: image '{n[0]}' is named twice"),
        ("# only a comment\n\n", key + r"camera centres file .*: no `image_name x y z` line"),
        (b"\xff\xfe 1 2 3\n", key + r"camera centres file .*: not UTF-8 text \(byte 0\)"),
        (f"{n[0]} 0 0 0\n{n[1]} 1 0 0\n", key + r"2 of the model's 47 registered images have a known centre in .*"
                                                r"an alignment needs at least 3"),
        ("x.png 0 0 0\ny.png 1 0 0\nz.png 0 1 0\n", key + r"0 of the model's 47 registered images .*names matched "
                                                          r"exactly; the model's \['frame"),
        ("".join(f"{m} {k} {2 * k} 1\n" for k, m in enumerate(n[:6])),  # known centres on a line
         key + r"the registered camera centres are degenerate \(coincident or collinear\) \(6 matched images in "),
    ]
    for text, match in cases:
        with pytest.raises(ScenarioError, match=match):
            _load(tmp_path, _bad_centres(tmp_path, text))


def test_centres_file_over_the_limit_is_refused_before_reading(tmp_path, monkeypatch):
    import scenes.tolerances as tol

    monkeypatch.setattr(tol, "CAMERA_CENTRES_MAX_BYTES", 100)
    d, _, _ = _aligned_dict(tmp_path)
    with pytest.raises(ScenarioError, match=r"^landmarks\.align\.camera_centres: camera centres file: .* bytes, more "
                                            r"than the limit 100"):  # fmt: skip
        _load(tmp_path, d)


# ----------------------------------------------------------------------------- plan(dict)
def test_plan_takes_a_dict_and_records_the_alignment(tmp_path):
    from planner import plan

    d, _, _ = _aligned_dict(tmp_path)
    d["planner"].update(time_limit=1.0, max_iterations=60)
    r = plan(d)
    a = r.stats["landmarks_alignment"]
    assert a["n_matched"] == 47 and a["residual_rms_m"] < 1e-9
    assert r.to_dict()["stats"]["landmarks_alignment"]["n_inliers"] == 47
    assert r.scenario["landmarks"]["align"]["camera_centres"] == str(tmp_path / "centres.txt")


def test_plan_of_another_type_names_scenario_from_dict():
    from planner import plan

    with pytest.raises(ValueError, match=r"^scenario: expected a Scenario, a mapping "
                                         r"\(planner\.worlds\.scenario_from_dict\), a YAML path or an example name, "
                                         r"got int$"):  # fmt: skip
        plan(3)
