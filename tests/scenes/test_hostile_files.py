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
        r = fn()
        OUT[name] = ["ok", repr(r)[:200]]
    except BaseException as exc:
        OUT[name] = [type(exc).__name__, str(exc)]
    finally:
        signal.alarm(0)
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
                                     transform=None)
        case(name, lambda spec=spec: len(colmap_model(spec).points))
    """
    return cases, _run_cases(body, root)


COLMAP_CASES = ["track_length_2_31", "num_points2D_2_28", "truncated_points3D", "truncated_points3D_header",
                "count_exceeds_file", "trailing_garbage", "nan_quaternion", "zero_quaternion", "inf_translation",
                "nan_frame_quaternion", "negative_error", "nan_error", "nan_point", "track_names_missing_image",
                "unknown_camera_model", "image_name_unterminated", "txt_nan_quaternion", "txt_negative_error"]


@pytest.mark.parametrize("name", COLMAP_CASES)
def test_corrupt_colmap_model_is_refused_naming_file_and_record(colmap_results, name):
    cases, out = colmap_results
    d, expected = cases[name]
    assert out[name] == ["ScenarioError", f"landmarks.path: {expected}"]


def test_unchanged_colmap_copy_still_loads(colmap_results):
    _, out = colmap_results
    assert out["unchanged"] == ["ok", "1368"]
