"""Hostile user files: every read is bounded before it allocates (COLMAP models, PLY point clouds,
landmark files, meshes, field files, scenario YAML, result folders), and non-regular files
(FIFOs, devices behind a symlink) are refused before they are opened.

The cases that could allocate without bound or hang run in one child interpreter per group
under an address-space limit (:func:`tests.helpers.run_bounded`); the child reports each case's
outcome as JSON and a per-case alarm turns a hang into a recorded outcome, so each test below
asserts one case.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import textwrap

import numpy as np
import pytest

from scenes import EXAMPLES_DIR
from tests.helpers import run_bounded

pycolmap = pytest.importorskip("pycolmap")

MODEL = os.path.join(EXAMPLES_DIR, "colmap_room", "sparse")

# a child that runs named cases and prints {name: [exception type or "ok", message]} as JSON
_CHILD = """
import json, signal, sys, os, types
sys.path.insert(0, os.getcwd())
CASES = json.loads(sys.argv[1]) if len(sys.argv) > 1 else None

def _alarm(signum, frame):
    raise TimeoutError("hung (alarm)")

signal.signal(signal.SIGALRM, _alarm)
OUT = {}

def case(name, fn):
    signal.alarm(10)
    try:
        try:
            out = ["ok", repr(fn())[:200]]
        finally:
            signal.alarm(0)
    except BaseException as exc:
        out = [type(exc).__name__, str(exc)[:2000]]
    OUT[name] = out
"""


def _run_cases(body, tmp_path):
    code = _CHILD + textwrap.dedent(body) + "\nprint('RESULT' + json.dumps(OUT))\n"
    proc = run_bounded(code, timeout=120)
    line = next((ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT")), None)
    assert line is not None, f"child failed (rc {proc.returncode}): {proc.stderr[-3000:]}"
    return json.loads(line[len("RESULT"):])


# ----------------------------------------------------------------------------- COLMAP binaries
def _point_offsets(data):
    """Byte offset of every record of a points3D.bin (a reference walk for the tests)."""
    (n,) = struct.unpack_from("<Q", data, 0)
    offs, pos = [], 8
    for _ in range(n):
        offs.append(pos)
        (tl,) = struct.unpack_from("<Q", data, pos + 43)
        pos += 51 + 8 * tl
    assert pos == len(data)
    return offs


def _image0(data):
    """``(image_id, offset of num_points2D)`` of the first record of an images.bin."""
    (image_id,) = struct.unpack_from("<I", data, 8)
    end = data.index(b"\0", 8 + 64)
    return image_id, end + 1


def _patch(data, offset, fmt, *values):
    b = bytearray(data)
    struct.pack_into(fmt, b, offset, *values)
    return bytes(b)


def _colmap_cases(root):
    """``{case: (folder, expected message after "landmarks.path: ")}`` of mutated copies of the
    example model."""
    files = {f: open(os.path.join(MODEL, f), "rb").read() for f in os.listdir(MODEL)}
    pts, imgs = files["points3D.bin"], files["images.bin"]
    offs = _point_offsets(pts)
    (pid0,) = struct.unpack_from("<Q", pts, offs[0])
    (tl0,) = struct.unpack_from("<Q", pts, offs[0] + 43)
    (pid_last,) = struct.unpack_from("<Q", pts, offs[-1])
    (tl_last,) = struct.unpack_from("<Q", pts, offs[-1] + 43)
    n_points = len(offs)
    iid0, np2d_at = _image0(imgs)
    (frame0,) = struct.unpack_from("<I", files["frames.bin"], 8)
    (cam0,) = struct.unpack_from("<I", files["cameras.bin"], 8)
    cases = {}

    def add(name, fname, new_bytes, message):
        d = os.path.join(root, name)
        shutil.copytree(MODEL, d)
        with open(os.path.join(d, fname), "wb") as fh:
            fh.write(new_bytes)
        cases[name] = (d, f"corrupt COLMAP model {d}: {message}")

    p0 = f"points3D.bin record 0 (point3D_id {pid0})"
    left0 = len(pts) - offs[0] - 51
    add("track_length_2_31", "points3D.bin", _patch(pts, offs[0] + 43, "<Q", 2**31),
        f"{p0}: track length 2147483648 needs {8 * 2**31} bytes, only {left0} left")
    add("num_points2D_2_28", "images.bin", _patch(imgs, np2d_at, "<Q", 2**28),
        f"images.bin record 0 (image_id {iid0}): num_points2D 268435456 needs {24 * 2**28} bytes, "
        f"only {len(imgs) - np2d_at - 8} left")
    add("truncated_points3D", "points3D.bin", pts[:-10],
        f"points3D.bin record {n_points - 1} (point3D_id {pid_last}): track length {tl_last} needs "
        f"{8 * tl_last} bytes, only {8 * tl_last - 10} left")
    add("truncated_points3D_header", "points3D.bin", pts[:4], "points3D.bin header: truncated (needs 8 bytes at "
                                                               "byte 0, 4 left)")
    add("count_exceeds_file", "points3D.bin", _patch(pts, 0, "<Q", n_points + 1),
        f"points3D.bin header: declares {n_points + 1} points, more than its {len(pts)} bytes can hold"
        if (n_points + 1) * 51 > len(pts) - 8 else
        f"points3D.bin record {n_points}: truncated (needs 51 bytes at byte {len(pts)}, 0 left)")
    add("trailing_garbage", "points3D.bin", pts + b"\x00\x01\x02\x03\x04",
        f"points3D.bin after record {n_points}: 5 bytes of trailing data after the {n_points} points")
    add("nan_quaternion", "images.bin", _patch(imgs, 12, "<d", float("nan")),
        f"images.bin record 0 (image_id {iid0}): non-finite rotation quaternion")
    add("zero_quaternion", "images.bin", _patch(imgs, 12, "<4d", 0.0, 0.0, 0.0, 0.0),
        f"images.bin record 0 (image_id {iid0}): zero rotation quaternion")
    add("inf_translation", "images.bin", _patch(imgs, 12 + 32, "<d", float("inf")),
        f"images.bin record 0 (image_id {iid0}): non-finite translation")
    add("nan_frame_quaternion", "frames.bin", _patch(files["frames.bin"], 16, "<d", float("nan")),
        f"frames.bin record 0 (frame_id {frame0}): rig_from_world: non-finite rotation quaternion")
    add("negative_error", "points3D.bin", _patch(pts, offs[0] + 35, "<d", -0.5),
        f"{p0}: negative reprojection error -0.5")
    add("nan_error", "points3D.bin", _patch(pts, offs[0] + 35, "<d", float("nan")),
        f"{p0}: non-finite reprojection error")
    add("nan_point", "points3D.bin", _patch(pts, offs[0] + 16, "<d", float("nan")),
        f"{p0}: non-finite point coordinates")
    add("track_names_missing_image", "points3D.bin", _patch(pts, offs[0] + 51, "<I", 999_999),
        f"{p0}: the track names image_id 999999, which is not in the images file")
    add("unknown_camera_model", "cameras.bin", _patch(files["cameras.bin"], 12, "<i", 99),
        f"cameras.bin record 0 (camera_id {cam0}): unknown camera model id 99")
    add("image_name_unterminated", "images.bin", imgs[:72] + imgs[72:].replace(b"\0", b"A"),
        f"images.bin record 0 (image_id {iid0}): image name without its terminating NUL byte (truncated)")
    assert tl0 >= 1
    # text model: the same checks line by line
    txt = os.path.join(root, "txt_nan_quaternion")
    os.makedirs(txt)
    pycolmap.Reconstruction(MODEL).write_text(txt)
    lines = open(os.path.join(txt, "images.txt")).read().split("\n")
    k = next(i for i, ln in enumerate(lines) if ln and not ln.startswith("#"))
    tok = lines[k].split()
    tok[1] = "nan"
    lines[k] = " ".join(tok)
    open(os.path.join(txt, "images.txt"), "w").write("\n".join(lines))
    cases["txt_nan_quaternion"] = (txt, f"corrupt COLMAP model {txt}: images.txt line {k + 1} (image_id {tok[0]}): "
                                        "non-finite rotation quaternion")  # fmt: skip
    txt2 = os.path.join(root, "txt_negative_error")
    os.makedirs(txt2)
    pycolmap.Reconstruction(MODEL).write_text(txt2)
    lines = open(os.path.join(txt2, "points3D.txt")).read().split("\n")
    k = next(i for i, ln in enumerate(lines) if ln and not ln.startswith("#"))
    tok = lines[k].split()
    tok[7] = "-2.5"
    lines[k] = " ".join(tok)
    open(os.path.join(txt2, "points3D.txt"), "w").write("\n".join(lines))
    cases["txt_negative_error"] = (txt2, f"corrupt COLMAP model {txt2}: points3D.txt line {k + 1} (point3D_id "
                                         f"{tok[0]}): negative reprojection error -2.5")  # fmt: skip
    cases["unchanged"] = (os.path.join(root, "unchanged"), None)
    shutil.copytree(MODEL, cases["unchanged"][0])
    return cases


@pytest.fixture(scope="module")
def colmap_results(tmp_path_factory):
    root = str(tmp_path_factory.mktemp("hostile_colmap"))
    cases = _colmap_cases(root)
    body = f"""
    from scenes.landmark_sources import colmap_model
    for name, d in {json.dumps({k: v[0] for k, v in cases.items()})}.items():
        spec = types.SimpleNamespace(path=d, min_track_length=1, max_reprojection_error=None, scale=1.0,
                                     transform=None, align=types.SimpleNamespace(camera_centres=None))
        case(name, lambda spec=spec: len(colmap_model(spec).points))
    """
    return cases, _run_cases(body, root)


COLMAP_CASES = ["track_length_2_31", "num_points2D_2_28", "truncated_points3D", "truncated_points3D_header",
                "count_exceeds_file", "trailing_garbage", "nan_quaternion", "zero_quaternion", "inf_translation",
                "nan_frame_quaternion", "negative_error", "nan_error", "nan_point", "track_names_missing_image",
                "unknown_camera_model", "image_name_unterminated", "txt_nan_quaternion", "txt_negative_error"]


@pytest.mark.parametrize("name", COLMAP_CASES)
@pytest.mark.slow
def test_corrupt_colmap_model_is_refused_naming_file_and_record(colmap_results, name):
    cases, out = colmap_results
    d, expected = cases[name]
    assert out[name] == ["ScenarioError", f"landmarks.path: {expected}"]


def test_unchanged_colmap_copy_still_loads(colmap_results):
    _, out = colmap_results
    assert out["unchanged"] == ["ok", "8187"]


# ----------------------------------------------------------------------------- non-regular files
@pytest.fixture(scope="module")
def special_results(tmp_path_factory):
    root = tmp_path_factory.mktemp("hostile_special")
    paths = {}
    for name in ("lm.txt", "lm.npy", "lm.ply", "lm.las", "mesh.obj", "field.npz", "scenario.yaml", "path.csv"):
        p = root / f"fifo_{name}"
        os.mkfifo(p)
        paths[f"fifo_{name}"] = str(p)
        z = root / f"zero_{name}"
        os.symlink("/dev/zero", z)
        paths[f"zero_{name}"] = str(z)
    for kind in ("fifo", "zero"):
        d = root / f"{kind}_model"
        shutil.copytree(MODEL, d)
        (d / "points3D.bin").unlink()
        os.mkfifo(d / "points3D.bin") if kind == "fifo" else os.symlink("/dev/zero", d / "points3D.bin")
        paths[f"{kind}_model"] = str(d)
    body = f"""
    P = {json.dumps(paths)}
    from scenes import load_landmarks, load_mesh, load_scenario
    from scenes.cloud_io import load_point_cloud
    from scenes.landmark_sources import colmap_model
    from field import InformationField
    from planner.evaluation.evaluate import read_path_csv
    for kind in ("fifo", "zero"):
        for name in ("lm.txt", "lm.npy", "lm.ply"):
            case(f"{{kind}}_landmarks_{{name}}", lambda p=P[f"{{kind}}_{{name}}"]: load_landmarks(p))
        case(f"{{kind}}_point_cloud", lambda p=P[f"{{kind}}_lm.ply"]: load_point_cloud(p))
        case(f"{{kind}}_point_cloud_las", lambda p=P[f"{{kind}}_lm.las"]: load_point_cloud(p))
        case(f"{{kind}}_mesh", lambda p=P[f"{{kind}}_mesh.obj"]: load_mesh(p))
        case(f"{{kind}}_field", lambda p=P[f"{{kind}}_field.npz"]: InformationField.load(p))
        case(f"{{kind}}_scenario", lambda p=P[f"{{kind}}_scenario.yaml"]: load_scenario(p))
        case(f"{{kind}}_result_path_csv", lambda p=P[f"{{kind}}_path.csv"]: read_path_csv(p))
        spec = types.SimpleNamespace(path=P[f"{{kind}}_model"], min_track_length=1, max_reprojection_error=None,
                                     scale=1.0, transform=None, align=types.SimpleNamespace(camera_centres=None))
        case(f"{{kind}}_colmap", lambda spec=spec: colmap_model(spec))
    """
    return paths, _run_cases(body, root)


def _special_expected(paths, case):
    kind = case.split("_", 1)[0]
    what = "a FIFO" if kind == "fifo" else "a character device"
    file = {"landmarks_lm.txt": "lm.txt", "landmarks_lm.npy": "lm.npy", "landmarks_lm.ply": "lm.ply",
            "point_cloud": "lm.ply", "point_cloud_las": "lm.las", "mesh": "mesh.obj", "field": "field.npz", "scenario": "scenario.yaml",
            "result_path_csv": "path.csv"}.get(case.split("_", 1)[1])  # fmt: skip
    if case.endswith("colmap"):
        d = paths[f"{kind}_model"]
        return ["ScenarioError", f"landmarks.path: COLMAP model {d}: {d}/points3D.bin is {what}, not a regular file"]
    p = paths[f"{kind}_{file}"]
    tail = f"{p} is {what}, not a regular file"
    if case.endswith(("landmarks_lm.txt", "landmarks_lm.npy", "landmarks_lm.ply", "point_cloud", "point_cloud_las")):
        return ["ValueError", f"landmark file: {tail}"]
    if case.endswith("mesh"):
        return ["ValueError", f"mesh file: {tail}"]
    if case.endswith("field"):
        return ["ValueError", f"path: field file {p}: {tail}"]
    if case.endswith("scenario"):
        return ["ScenarioError", f"cannot read scenario file {p}: {tail}"]
    return ["ValueError", f"path: {tail}"]


SPECIAL_CASES = [f"{k}_{c}" for k in ("fifo", "zero") for c in (
    "landmarks_lm.txt", "landmarks_lm.npy", "landmarks_lm.ply", "point_cloud", "point_cloud_las", "mesh", "field", "scenario",
    "result_path_csv", "colmap")]  # fmt: skip


@pytest.mark.parametrize("name", SPECIAL_CASES)
@pytest.mark.slow
def test_fifo_and_device_are_refused_before_opening(special_results, name):
    paths, out = special_results
    assert out[name] == _special_expected(paths, name)


# ----------------------------------------------------------------------------- PLY header counts
N_PLY = 1500


def _ply_bytes(encoding):
    import trimesh

    pts = np.random.default_rng(5).uniform(-2.0, 2.0, (N_PLY, 3))
    return trimesh.PointCloud(pts).export(file_type="ply", encoding=encoding)


def _ply_cases(root):
    cases = {}

    def add(name, data, message):
        p = os.path.join(root, f"{name}.ply")
        with open(p, "wb") as fh:
            fh.write(data)
        cases[name] = (p, message)

    count = f"element vertex {N_PLY}".encode()
    for enc in ("binary", "ascii"):
        raw = _ply_bytes(enc)
        add(f"{enc}_vertex_minus_5", raw.replace(count, b"element vertex -5"),
            "PLY header line 4: element vertex count must be a non-negative integer, got -5")
        add(f"{enc}_vertex_not_integer", raw.replace(count, b"element vertex 1.5e3"),
            "PLY header line 4: element vertex count must be a non-negative integer, got a non-integer")
        add(f"{enc}_vertex_huge", raw.replace(count, b"element vertex 1000000000000"),
            "PLY header declares 1000000000000 vertices, more than 1000000")
        add(f"{enc}_vertex_one_more", raw.replace(count, f"element vertex {N_PLY + 1}".encode()),
            f"PLY element vertex: {N_PLY + 1} rows of 12 bytes need {12 * (N_PLY + 1)} bytes, the body has "
            f"{12 * N_PLY} left" if enc == "binary" else
            f"PLY element vertex: the header declares {N_PLY + 1} rows, the body holds {N_PLY}")
        add(f"{enc}_vertex_one_fewer", raw.replace(count, f"element vertex {N_PLY - 1}".encode()),
            "PLY body: 12 bytes after the elements the header declares" if enc == "binary" else
            "PLY body: 1 row(s) more than the header declares")
    raw = _ply_bytes("binary")
    add("binary_truncated", raw[:-7], f"PLY element vertex: {N_PLY} rows of 12 bytes need {12 * N_PLY} bytes, "
                                      f"the body has {12 * N_PLY - 7} left")  # fmt: skip
    add("binary_trailing", raw + b"\x00" * 3, "PLY body: 3 bytes after the elements the header declares")
    add("no_end_header", raw.replace(b"end_header", b"end_headex"),
        "PLY header without an end_header line in its first 1048576 bytes")
    import trimesh

    mesh = trimesh.creation.icosphere().export(file_type="ply")
    n_faces = 1280
    add("mesh_face_count_huge", mesh.replace(f"element face {n_faces}".encode(), b"element face 99999999"),
        f"PLY element face: 99999999 rows declared, more than the {n_faces * 13} bytes left can hold")
    add("mesh_face_one_fewer", mesh.replace(f"element face {n_faces}".encode(), f"element face {n_faces - 1}".encode()),
        "PLY body: 13 bytes after the elements the header declares")
    cases["good_binary"] = (os.path.join(root, "good.ply"), None)
    with open(cases["good_binary"][0], "wb") as fh:
        fh.write(raw)
    return cases


@pytest.fixture(scope="module")
def ply_results(tmp_path_factory):
    root = str(tmp_path_factory.mktemp("hostile_ply"))
    cases = _ply_cases(root)
    yaml_text = textwrap.dedent(_scenario_with_landmark_file(cases["binary_vertex_minus_5"][0]))
    body = f"""
    from scenes.cloud_io import load_point_cloud
    from planner.worlds import parse_scenario
    from scenes import load_mesh
    for name, p in {json.dumps({k: v[0] for k, v in cases.items()})}.items():
        load = load_mesh if name.startswith("mesh_") else (lambda p: load_point_cloud(p)[0].shape)
        case(name, lambda p=p, load=load: load(p))
    case("scenario_landmarks_file", lambda: parse_scenario({yaml_text!r}, check_world=False))
    """
    return cases, _run_cases(body, root)


def _scenario_with_landmark_file(path):
    from tests.helpers import small_two_walls_yaml

    text = small_two_walls_yaml(10, 100)
    return text.replace("landmarks: {count: 10, textured_only: true}", f"landmarks: {{source: file, file: {path}}}")


PLY_CASES = [f"{e}_{c}" for e in ("binary", "ascii") for c in (
    "vertex_minus_5", "vertex_not_integer", "vertex_huge", "vertex_one_more", "vertex_one_fewer")] + [
    "binary_truncated", "binary_trailing", "no_end_header"]  # fmt: skip


@pytest.mark.parametrize("name", PLY_CASES)
def test_ply_header_counts_are_checked_against_the_body(ply_results, name):
    cases, out = ply_results
    p, message = cases[name]
    assert out[name] == ["ValueError", f"landmark file {p}: {message}"]


@pytest.mark.parametrize("name", ["mesh_face_count_huge", "mesh_face_one_fewer"])
def test_ply_mesh_header_counts_are_checked_against_the_body(ply_results, name):
    cases, out = ply_results
    p, message = cases[name]
    assert out[name] == ["ValueError", f"mesh file {p}: {message}"]


def test_ply_error_names_landmarks_file_in_a_scenario(ply_results):
    cases, out = ply_results
    p, message = cases["binary_vertex_minus_5"]
    assert out["scenario_landmarks_file"] == ["ScenarioError", f"landmarks.file: landmark file {p}: {message}"]
    assert out["good_binary"] == ["ok", f"({N_PLY}, 3)"]


# ----------------------------------------------------------------------------- fuzz
_FUZZ = """
import io, shutil, struct, tempfile
import numpy as np
from hypothesis import HealthCheck, given, settings, strategies as st
from scenes.colmap import ColmapError, load_colmap
from scenes.cloud_io import load_point_cloud

MODEL, PLYS, N_PLY = {model!r}, {plys!r}, {n_ply}
FILES = {{n: open(os.path.join(MODEL, n), "rb").read() for n in sorted(os.listdir(MODEL))}}
COUNTS = {counts!r}  # file -> [(offset, struct format)] of its count and length fields
WORK = tempfile.mkdtemp()
SEEN = {{"ok": 0, "error": 0}}
VALUES = st.one_of(st.sampled_from([0, 1, 2, 3, 2**16, 2**28, 2**31, 2**32 - 1]), st.integers(0, 2**32 - 1))


def mutate(data, b):
    op = data.draw(st.sampled_from(["count", "count", "overwrite", "truncate", "append"]))
    if op == "count" and b["counts"]:
        off, fmt = data.draw(st.sampled_from(b["counts"]))
        v = data.draw(VALUES if fmt != "<Q" else st.one_of(VALUES, st.sampled_from([2**63, 2**64 - 1])))
        struct.pack_into(fmt, b["bytes"], off, v % (256 ** struct.calcsize(fmt)))
    elif op in ("count", "overwrite"):
        at = data.draw(st.integers(0, len(b["bytes"]) - 1))
        k = data.draw(st.integers(1, 8))
        b["bytes"][at:at + k] = data.draw(st.binary(min_size=k, max_size=k))
    elif op == "truncate":
        del b["bytes"][data.draw(st.integers(0, len(b["bytes"]) - 1)):]
    else:
        b["bytes"] += data.draw(st.binary(min_size=1, max_size=64))


def one_line(exc):
    msg = str(exc)
    assert "\\n" not in msg and "MemoryError" not in msg, msg
    SEEN["error"] += 1


@settings(max_examples=70, derandomize=True, database=None, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.data())
def fuzz_colmap(data):
    name = data.draw(st.sampled_from(sorted(FILES)))
    b = {{"bytes": bytearray(FILES[name]), "counts": COUNTS.get(name, [])}}
    mutate(data, b)
    d = os.path.join(WORK, "model")
    shutil.rmtree(d, ignore_errors=True)
    shutil.copytree(MODEL, d)
    with open(os.path.join(d, name), "wb") as fh:
        fh.write(b["bytes"])
    try:
        m = load_colmap(d, min_track_length=1)
        SEEN["ok"] += 1
        assert len(m.points) > 0 and np.isfinite(m.points).all() and np.isfinite(m.normals).all()
        assert np.isfinite(m.camera_centers).all() and not (m.errors < 0).any()
    except ColmapError as exc:
        one_line(exc)


@settings(max_examples=40, derandomize=True, database=None, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.data())
def fuzz_ply(data):
    raw = PLYS[data.draw(st.sampled_from(sorted(PLYS)))]
    op = data.draw(st.sampled_from(["count", "count", "truncate", "append"]))
    if op == "count":
        new = data.draw(st.one_of(st.integers(-10, 2 * N_PLY), st.sampled_from(["1e3", "x", "-0", "99999999999",
                                                                              str(2**64)])))
        raw = raw.replace(f"element vertex {{N_PLY}}".encode(), f"element vertex {{new}}".encode())
    elif op == "truncate":
        raw = raw[:data.draw(st.integers(0, len(raw) - 1))]
    else:
        raw = raw + data.draw(st.binary(min_size=1, max_size=64))
    p = os.path.join(WORK, "cloud.ply")
    with open(p, "wb") as fh:
        fh.write(raw)
    try:
        pts, _ = load_point_cloud(p)
        SEEN["ok"] += 1
        assert len(pts) == N_PLY, len(pts)
    except ValueError as exc:
        one_line(exc)


fuzz_colmap()
fuzz_ply()
print("FUZZ", json.dumps(SEEN))
"""


def _count_fields(model):
    """``{file: [(offset, format)]}`` of the count and length fields of a binary model."""
    out = {}
    pts = open(os.path.join(model, "points3D.bin"), "rb").read()
    out["points3D.bin"] = [(0, "<Q")] + [(o + 43, "<Q") for o in _point_offsets(pts)] + [
        (o + 51, "<I") for o in _point_offsets(pts)]  # fmt: skip
    imgs = open(os.path.join(model, "images.bin"), "rb").read()
    fields, pos = [(0, "<Q")], 8
    for _ in range(struct.unpack_from("<Q", imgs, 0)[0]):
        fields.append((pos + 60, "<I"))  # camera_id
        end = imgs.index(b"\0", pos + 64)
        fields.append((end + 1, "<Q"))
        pos = end + 9 + 24 * struct.unpack_from("<Q", imgs, end + 1)[0]
    out["images.bin"] = fields
    out["cameras.bin"] = [(0, "<Q"), (12, "<I")]
    out["frames.bin"] = [(0, "<Q"), (12, "<I"), (8 + 64, "<I")]
    out["rigs.bin"] = [(0, "<Q"), (12, "<I")]
    return out


@pytest.mark.slow
def test_fuzz_mutated_colmap_and_ply_files_load_or_raise_one_line(tmp_path):
    pycolmap.set_random_seed(7)
    o = pycolmap.SyntheticDatasetOptions()
    o.num_points3D = 25
    o.num_frames_per_rig = 3
    o.num_cameras_per_rig = 2
    model = tmp_path / "model"
    model.mkdir()
    pycolmap.synthesize_dataset(o).write_binary(str(model))
    plys = {enc: _ply_bytes(enc) for enc in ("binary", "ascii")}
    code = _FUZZ.format(model=str(model), plys=plys, n_ply=N_PLY, counts=_count_fields(str(model)))
    proc = run_bounded("import json, os\n" + code, timeout=120)
    assert proc.returncode == 0, proc.stderr[-4000:]
    seen = json.loads(proc.stdout.split("FUZZ", 1)[1])
    print(seen)
    assert seen["error"] >= 50 and seen["ok"] >= 1, seen  # both outcomes are exercised


def test_pycolmap_reads_the_checked_bytes_not_a_file_swapped_after_the_check(tmp_path):
    d = tmp_path / "model"
    shutil.copytree(MODEL, d)
    body = f"""
    import scenes.colmap as colmap
    from scenes import colmap_files
    check = colmap_files.check_model_files

    def check_then_swap(folder, *args, **kwargs):  # points3D.bin becomes a FIFO once it is checked
        out = check(folder, *args, **kwargs)
        os.remove(os.path.join(folder, "points3D.bin"))
        os.mkfifo(os.path.join(folder, "points3D.bin"))
        return out

    colmap.check_model_files = check_then_swap
    case("swapped", lambda: len(colmap.load_colmap({str(d)!r}, min_track_length=1).points))
    """
    out = _run_cases(body, tmp_path)
    assert out["swapped"] == ["ok", "8187"]
    assert os.path.exists(d / "points3D.bin") and not os.path.isfile(d / "points3D.bin")  # the swap happened
