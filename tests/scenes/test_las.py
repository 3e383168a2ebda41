"""LAS point clouds as landmarks (``landmarks: {source: file, file: cloud.las}``, read with laspy)."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from planner.worlds import load_scenario
from scenes import ScenarioError, build_world
from scenes.cloud_io import load_point_cloud
from tests.helpers import run_bounded, small_two_walls_yaml

laspy = pytest.importorskip("laspy")

SCALE = np.array([1e-4, 1e-4, 1e-4])
OFFSET = np.array([100.0, -20.0, 0.5])
LANDMARKS_LINE = "landmarks: {count: 150, textured_only: true}"


@pytest.fixture(scope="module")
def surface_world():
    """The small two-walls world with landmarks sampled on its surfaces (points and face normals)."""
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "s.yaml"
        p.write_text(small_two_walls_yaml(150, 200))
        w = build_world(load_scenario(p))
    return w.landmarks.copy(), w.landmark_normals.copy()


def _write_las(path, points, normals=None, names=("nx", "ny", "nz")):
    """A LAS 1.2 file (point format 3) with scaled integer coordinates; normals as float32 extra dimensions.

    Returns the coordinates laspy stores: ``X * scale + offset`` with ``X = round((x - offset) / scale)``."""
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.scales, header.offsets = SCALE, OFFSET
    if normals is not None:
        header.add_extra_dims([laspy.ExtraBytesParams(name=n, type=np.float32) for n in names])
    las = laspy.LasData(header)
    ints = np.round((points - OFFSET) / SCALE).astype(np.int32)
    las.X, las.Y, las.Z = ints[:, 0], ints[:, 1], ints[:, 2]
    if normals is not None:
        for k, n in enumerate(names):
            las[n] = normals[:, k].astype(np.float32)
    las.write(path)
    return ints * SCALE + OFFSET


def _scenario(tmp_path, name, **field):
    text = small_two_walls_yaml(150, 200).replace(LANDMARKS_LINE, f"landmarks: {{source: file, file: {name}}}")
    assert text.count(name) == 1
    if field:
        text = text.replace("field: {voxel_size: 0.5}", "field: {voxel_size: 0.5, cull_backfaces: true}")
    p = tmp_path / "las.yaml"
    p.write_text(text)
    return p


def test_las_points_without_normals_are_the_scaled_integers(tmp_path, surface_world):
    pts, _ = surface_world
    expected = _write_las(tmp_path / "pc.las", pts)
    got, normals = load_point_cloud(tmp_path / "pc.las")
    np.testing.assert_array_equal(got, expected)
    assert normals is None
    assert np.abs(got - pts).max() <= 0.5e-4 + 1e-12  # half the scale
    w = build_world(load_scenario(_scenario(tmp_path, "pc.las")))
    np.testing.assert_array_equal(w.landmarks, expected)
    assert w.landmark_normals is None


@pytest.mark.parametrize("names", [("nx", "ny", "nz"), ("normal_x", "normal_y", "normal_z")])
def test_las_normals_from_extra_dimensions_reach_the_world_and_plan(tmp_path, surface_world, names):
    pts, nrm = surface_world
    expected = _write_las(tmp_path / "pcn.las", pts, 3.0 * nrm, names)  # not unit: normalized on reading
    got, normals = load_point_cloud(tmp_path / "pcn.las")
    np.testing.assert_array_equal(got, expected)
    n32 = (3.0 * nrm).astype(np.float32).astype(np.float64)
    np.testing.assert_allclose(normals, n32 / np.linalg.norm(n32, axis=1, keepdims=True), rtol=0, atol=1e-15)
    np.testing.assert_allclose(normals, nrm, rtol=0, atol=1e-6)
    if names[0] != "nx":
        return
    from planner import plan

    sc = load_scenario(_scenario(tmp_path, "pcn.las", cull_backfaces=True))  # needs the normals
    w = build_world(sc)
    np.testing.assert_array_equal(w.landmarks, expected)
    np.testing.assert_allclose(w.landmark_normals, normals, rtol=0, atol=1e-15)
    r = plan(sc, max_iterations=200, seed=0)
    assert r.solved, r.message
    np.testing.assert_allclose(r.positions[0], [1.0, 1.0, 1.2])
    np.testing.assert_allclose(r.positions[-1], [7.0, 1.0, 1.2])


def _corrupt(tmp_path, surface_world):
    """Name -> bytes of a broken LAS file made from a good one."""
    pts, nrm = surface_world
    good = tmp_path / "good.las"
    _write_las(good, pts[:10], nrm[:10])
    raw = good.read_bytes()
    record = 34 + 12  # point format 3 plus three float32 normals
    assert struct.unpack_from("<H", raw, 105)[0] == record
    return {
        "truncated_mid_record": raw[:-20],
        "truncated_whole_record": raw[:-record],  # laspy alone reads 9 of the 10 points here, silently
        "header_only": raw[:150],
        "signature_and_zeros": b"LASF" + b"\0" * 300,
        "not_las": b"this is not a point cloud\n" * 20,
    }


@pytest.mark.parametrize("case", ["truncated_mid_record", "truncated_whole_record", "header_only",
                                  "signature_and_zeros", "not_las"])  # fmt: skip
def test_corrupt_las_is_one_line_naming_landmarks_file(tmp_path, surface_world, case):
    bad = _corrupt(tmp_path, surface_world)[case]
    (tmp_path / "bad.las").write_bytes(bad)
    with pytest.raises(ScenarioError) as info:
        load_scenario(_scenario(tmp_path, "bad.las"))  # the loader reads the file: the key is named
    msg = str(info.value)
    assert info.value.path == "landmarks.file"
    assert msg.startswith(f"landmarks.file: cannot read landmark file {tmp_path / 'bad.las'}: ")
    assert "\n" not in msg
    expected = "truncated LAS file" if case.startswith("truncated") else "not a valid LAS/LAZ file"
    assert expected in msg


@pytest.mark.slow
def test_las_header_declaring_billions_of_points_is_refused_before_reading(tmp_path, surface_world):
    pts, _ = surface_world
    good = tmp_path / "good.las"
    _write_las(good, pts[:10])
    raw = bytearray(good.read_bytes())
    struct.pack_into("<I", raw, 107, 0xFFFFFFF0)  # the legacy point count of a LAS 1.2 header
    (tmp_path / "huge.las").write_bytes(bytes(raw))
    code = f"""
from scenes.cloud_io import load_point_cloud
try:
    load_point_cloud({str(tmp_path / 'huge.las')!r})
except ValueError as exc:
    print("ERR", exc)
"""
    out = run_bounded(code)
    assert out.returncode == 0, out.stderr
    head = f"ERR landmark file {tmp_path / 'huge.las'}: the LAS header declares 4294967280 points, more than "
    assert out.stdout.startswith(head)


def test_laz_without_a_backend_names_the_missing_package(tmp_path, surface_world):
    pts, _ = surface_world
    _write_las(tmp_path / "good.las", pts[:10])
    raw = bytearray((tmp_path / "good.las").read_bytes())
    raw[104] |= 0x80  # the point format's compression bit: a LAZ file
    (tmp_path / "c.laz").write_bytes(bytes(raw))
    with pytest.raises(ScenarioError) as info:
        load_scenario(_scenario(tmp_path, "c.laz"))
    head = f"landmarks.file: landmark file {tmp_path / 'c.laz'}: "
    if laspy.LazBackend.detect_available():  # a backend decompresses (and refuses the uncompressed data)
        assert str(info.value).startswith(f"landmarks.file: cannot read landmark file {tmp_path / 'c.laz'}: ")
    else:
        assert str(info.value) == head + "a compressed LAZ file needs a LAZ backend for laspy (pip install lazrs)"
