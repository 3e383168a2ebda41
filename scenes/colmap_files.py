"""COLMAP model files checked record by record before pycolmap reads them.

pycolmap trusts every count of a model file (``num_cameras``, ``num_points2D`` of an image, the
track length of a point, ...) and allocates from it, so a corrupt or hostile count makes it
allocate gigabytes or run for minutes. :func:`check_model_files` walks the files first, with
``struct`` over their bytes, and allocates nothing from a count it has not checked against the
bytes left in the file:

* every count and length (cameras, the parameters of each camera model, images, the name
  terminator, ``num_points2D``, points, track lengths, rigs and their sensors, frames and their
  data ids) must fit in what is left of the file; a file must end exactly after its last
  record (no truncation, no trailing bytes);
* values: camera parameters finite; image, frame and rig-sensor poses with a finite unit
  quaternion (within :data:`scenes.tolerances.COLMAP_QUAT_TOL`) and a finite translation;
  point coordinates finite; reprojection errors finite and ``>= 0`` (or COLMAP's ``-1``, "not
  computed"); ids unique; an image's camera, a frame's rig and a track's image and 2D point
  index exist.

Text models (``.txt``) get the same checks line by line. Every file is refused before it is
opened when it is not a regular file (:mod:`field.safe_io`). Problems are
:class:`~scenes.colmap.ColmapError` with key ``path`` naming the folder, the file and the record
(``points3D.bin record 17 (point3D_id 18): ...``); no file content is quoted.
"""

from __future__ import annotations

import math
import os
import struct
from functools import lru_cache

import numpy as np

from field.safe_io import check_regular_file, read_bounded

from .tolerances import COLMAP_QUAT_TOL, MAX_LANDMARKS

__all__ = ["check_model_files", "MODEL_FILES"]

#: The files pycolmap reads from a model folder, per format; rigs and frames are optional
#: (the older format has neither).
MODEL_FILES = {
    "bin": ("cameras.bin", "images.bin", "points3D.bin", "rigs.bin", "frames.bin"),
    "txt": ("cameras.txt", "images.txt", "points3D.txt", "rigs.txt", "frames.txt"),
}
_OPTIONAL = ("rigs", "frames")
_NO_ERROR = -1.0  # COLMAP's "reprojection error not computed"
_SENSOR_TYPES = {"INVALID": -1, "CAMERA": 0, "IMU": 1}

_U64 = struct.Struct("<Q")
_CAMERA = struct.Struct("<IiQQ")  # camera_id, model_id, width, height
_IMAGE = struct.Struct("<I4d3dI")  # image_id, qw qx qy qz, tx ty tz, camera_id
_POINT = struct.Struct("<Q3d3BdQ")  # point3D_id, xyz, rgb, error, track length
_RIG = struct.Struct("<II")  # rig_id, num_sensors
_SENSOR = struct.Struct("<iI")  # sensor type, sensor id
_FRAME = struct.Struct("<II4d3dI")  # frame_id, rig_id, qw qx qy qz, tx ty tz, num_data_ids
_POSE = struct.Struct("<4d3d")
_POINT2D_BYTES = 24  # x, y (float64), point3D_id (uint64)
_TRACK_EL_BYTES = 8  # image_id, point2D_idx (uint32)
_DATA_ID_BYTES = 16  # sensor type (int32), sensor id (uint32), data id (uint64)


class _Bad(ValueError):
    """A problem in one file; :func:`check_model_files` adds the folder."""


@lru_cache(maxsize=1)
def camera_param_counts():
    """``{model_id: (model name, number of parameters)}`` of the camera models pycolmap knows."""
    import pycolmap

    out = {}
    for name in dir(pycolmap.CameraModelId):
        member = getattr(pycolmap.CameraModelId, name)
        if not isinstance(member, pycolmap.CameraModelId) or name == "INVALID":
            continue
        cam = pycolmap.Camera.create_from_model_id(1, member, 1.0, 1, 1)
        out[int(member.value)] = (name, len(cam.params))
    return out


def _pose_problem(q, t):
    """Why ``(q, t)`` is not a rotation and a translation, or None."""
    if not all(math.isfinite(v) for v in q):
        return "non-finite rotation quaternion"
    n = math.sqrt(sum(v * v for v in q))
    if n == 0.0:
        return "zero rotation quaternion"
    if abs(n - 1.0) > COLMAP_QUAT_TOL:
        return f"rotation quaternion of norm {n:.6g}, not a unit quaternion"
    if not all(math.isfinite(v) for v in t):
        return "non-finite translation"
    return None


def _error_problem(err):
    if not math.isfinite(err):
        return "non-finite reprojection error"
    if err < 0 and err != _NO_ERROR:
        return f"negative reprojection error {err:.6g}"
    return None


class _Cursor:
    """Reads a binary model file; every read is checked against the bytes left."""

    def __init__(self, name, data):
        self.name, self.data, self.pos = name, data, 0

    def bad(self, record, msg):
        return _Bad(f"{self.name} {record}: {msg}")

    def left(self):
        return len(self.data) - self.pos

    def take(self, st, record):
        if st.size > self.left():
            raise self.bad(record, f"truncated (needs {st.size} bytes at byte {self.pos}, {self.left()} left)")
        v = st.unpack_from(self.data, self.pos)
        self.pos += st.size
        return v

    def skip(self, count, item_bytes, what, record):
        """Skip ``count`` items of ``item_bytes``; the count must fit in what is left."""
        if count > self.left() // item_bytes:
            raise self.bad(record, f"{what} {count} needs {count * item_bytes} bytes, only {self.left()} left")
        start = self.pos
        self.pos += count * item_bytes
        return start

    def count(self, min_record, what):
        (n,) = self.take(_U64, "header")
        if n > self.left() // min_record:
            raise self.bad("header", f"declares {n} {what}, more than its {len(self.data)} bytes can hold")
        return n

    def end(self, n, what):
        if self.left():
            raise self.bad(f"after record {n}", f"{self.left()} bytes of trailing data after the {n} {what}")


def _unique(name, ids, what):
    ids = np.asarray(ids, dtype=np.int64)
    if len(np.unique(ids)) != len(ids):
        u, c = np.unique(ids, return_counts=True)
        raise _Bad(f"{name}: {what} {int(u[c > 1][0])} appears more than once")


# ----------------------------------------------------------------------------- binary files
def _cameras_bin(data):
    cur = _Cursor("cameras.bin", data)
    n = cur.count(_CAMERA.size, "cameras")
    models = camera_param_counts()
    ids = []
    for k in range(n):
        cid, model_id, _w, _h = cur.take(_CAMERA, f"record {k}")
        rec = f"record {k} (camera_id {cid})"
        if model_id not in models:
            raise cur.bad(rec, f"unknown camera model id {model_id}")
        n_params = models[model_id][1]
        params = cur.take(struct.Struct(f"<{n_params}d"), rec)
        if not all(math.isfinite(v) for v in params):
            raise cur.bad(rec, "non-finite camera parameters")
        ids.append(cid)
    cur.end(n, "cameras")
    _unique("cameras.bin", ids, "camera_id")
    return set(ids)


def _images_bin(data, camera_ids):
    cur = _Cursor("images.bin", data)
    n = cur.count(_IMAGE.size + 1 + _U64.size, "images")
    points2d = {}
    for k in range(n):
        image_id, *pose, camera_id = cur.take(_IMAGE, f"record {k}")
        rec = f"record {k} (image_id {image_id})"
        why = _pose_problem(pose[:4], pose[4:])
        if why:
            raise cur.bad(rec, why)
        if camera_ids is not None and camera_id not in camera_ids:
            raise cur.bad(rec, f"camera_id {camera_id} is not in cameras.bin")
        end = data.find(b"\0", cur.pos)
        if end < 0:
            raise cur.bad(rec, "image name without its terminating NUL byte (truncated)")
        cur.pos = end + 1
        (n_points2d,) = cur.take(_U64, rec)
        cur.skip(n_points2d, _POINT2D_BYTES, "num_points2D", rec)
        if image_id in points2d:
            raise cur.bad(rec, f"image_id {image_id} appears more than once")
        points2d[image_id] = n_points2d
    cur.end(n, "images")
    return points2d


def _check_tracks(name, image_ids, point_ids, lengths, elements, points2d):
    """Every track element names an image of the images file and one of its 2D points."""
    if points2d is None or not len(image_ids):
        return
    known = np.array(sorted(points2d), dtype=np.int64)
    n2d = np.array([points2d[i] for i in known], dtype=np.int64)
    if len(known):
        at = np.minimum(np.searchsorted(known, image_ids), len(known) - 1)
        found = known[at] == image_ids
        ok = found & (elements < n2d[at])
    else:
        at = np.zeros(len(image_ids), dtype=np.int64)
        found = ok = np.zeros(len(image_ids), dtype=bool)
    if ok.all():
        return
    j = int(np.argmax(~ok))
    k = int(np.searchsorted(np.cumsum(lengths), j, side="right"))
    if not found[j]:
        what = f"names image_id {int(image_ids[j])}, which is not in the images file"
    else:
        what = f"names 2D point {int(elements[j])} of image_id {int(image_ids[j])}, which has {int(n2d[at[j]])}"
    raise _Bad(f"{name} record {k} (point3D_id {int(point_ids[k])}): the track {what}")


_POINT_DTYPE = np.dtype([("id", "<u8"), ("xyz", "<f8", 3), ("rgb", "u1", 3), ("error", "<f8"), ("tl", "<u8")])


def _points3d_bin(data, points2d):
    cur = _Cursor("points3D.bin", data)
    n = cur.count(_POINT.size, "points")
    if n > MAX_LANDMARKS:
        raise cur.bad("header", f"declares {n} points, more than {MAX_LANDMARKS}")
    # the record chain (each offset depends on the previous track length): one unpack per record,
    # the headers and the tracks gathered as slices; the values are checked vectorized below
    view = memoryview(data)
    heads, tracks = [], []
    size, pos, head = len(data), cur.pos, _POINT.size
    unpack_tl = struct.Struct("<Q").unpack_from
    for k in range(n):
        if pos + head > size:
            cur.pos = pos
            cur.take(_POINT, f"record {k}")  # raises: truncated
        (tl,) = unpack_tl(data, pos + head - 8)
        if tl > (size - pos - head) // _TRACK_EL_BYTES:
            (pid,) = _U64.unpack_from(data, pos)
            cur.pos = pos + head
            cur.skip(tl, _TRACK_EL_BYTES, "track length", f"record {k} (point3D_id {pid})")  # raises
        heads.append(view[pos : pos + head])
        end = pos + head + _TRACK_EL_BYTES * tl
        tracks.append(view[pos + head : end])
        pos = end
    cur.pos = pos
    cur.end(n, "points")
    rec = np.frombuffer(b"".join(heads), dtype=_POINT_DTYPE)
    ids = rec["id"]
    bad_xyz = ~np.isfinite(rec["xyz"]).all(axis=1)
    err = rec["error"]
    bad_err = ~np.isfinite(err) | ((err < 0) & (err != _NO_ERROR))
    bad = bad_xyz | bad_err
    if bad.any():
        k = int(np.argmax(bad))
        why = "non-finite point coordinates" if bad_xyz[k] else _error_problem(float(err[k]))
        raise _Bad(f"points3D.bin record {k} (point3D_id {int(ids[k])}): {why}")
    _unique("points3D.bin", ids.astype(np.int64), "point3D_id")
    el = np.frombuffer(b"".join(tracks), dtype="<u4").reshape(-1, 2).astype(np.int64)
    _check_tracks("points3D.bin", el[:, 0], ids, rec["tl"].astype(np.int64), el[:, 1], points2d)


def _sensor_pose(cur, rec):
    (has_pose,) = cur.take(struct.Struct("<B"), rec)
    if has_pose > 1:
        raise cur.bad(rec, f"sensor has_pose flag {has_pose}, expected 0 or 1")
    if has_pose:
        v = cur.take(_POSE, rec)
        why = _pose_problem(v[:4], v[4:])
        if why:
            raise cur.bad(rec, f"sensor_from_rig: {why}")


def _rigs_bin(data):
    cur = _Cursor("rigs.bin", data)
    n = cur.count(_RIG.size, "rigs")
    ids = []
    for k in range(n):
        rig_id, n_sensors = cur.take(_RIG, f"record {k}")
        rec = f"record {k} (rig_id {rig_id})"
        if n_sensors:
            cur.take(_SENSOR, rec)  # the reference sensor
            if n_sensors - 1 > cur.left() // (_SENSOR.size + 1):
                raise cur.bad(rec, f"num_sensors {n_sensors} does not fit in the {cur.left()} bytes left")
            for _ in range(n_sensors - 1):
                cur.take(_SENSOR, rec)
                _sensor_pose(cur, rec)
        ids.append(rig_id)
    cur.end(n, "rigs")
    _unique("rigs.bin", ids, "rig_id")
    return set(ids)


def _frames_bin(data, rig_ids):
    cur = _Cursor("frames.bin", data)
    n = cur.count(_FRAME.size, "frames")
    ids = []
    for k in range(n):
        frame_id, rig_id, *pose, n_data = cur.take(_FRAME, f"record {k}")
        rec = f"record {k} (frame_id {frame_id})"
        why = _pose_problem(pose[:4], pose[4:])
        if why:
            raise cur.bad(rec, f"rig_from_world: {why}")
        if rig_ids is not None and rig_id not in rig_ids:
            raise cur.bad(rec, f"rig_id {rig_id} is not in rigs.bin")
        cur.skip(n_data, _DATA_ID_BYTES, "num_data_ids", rec)
        ids.append(frame_id)
    cur.end(n, "frames")
    _unique("frames.bin", ids, "frame_id")


# ----------------------------------------------------------------------------- text files
def _text_lines(name, data):
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise _Bad(f"{name}: not UTF-8 text (byte {exc.start})") from None
    return text.split("\n")


def _records(lines):
    """``(line number, tokens)`` of the data lines (comments and blank lines skipped)."""
    for k, line in enumerate(lines):
        s = line.strip()
        if s and not s.startswith("#"):
            yield k + 1, s.split()


def _nums(name, line, tokens, kind=float):
    try:
        return [kind(v) for v in tokens]
    except ValueError:
        raise _Bad(f"{name} line {line}: expected numbers, got something else") from None


def _cameras_txt(data):
    name = "cameras.txt"
    by_name = {m: n for m, n in camera_param_counts().values()}
    ids = []
    for line, tok in _records(_text_lines(name, data)):
        if len(tok) < 4:
            raise _Bad(f"{name} line {line}: expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS[], got {len(tok)} fields")
        cid, w, h = _nums(name, line, [tok[0], tok[2], tok[3]], int)
        if tok[1] not in by_name:
            raise _Bad(f"{name} line {line} (camera_id {cid}): unknown camera model")
        if len(tok) - 4 != by_name[tok[1]]:
            raise _Bad(f"{name} line {line} (camera_id {cid}): {tok[1]} has {by_name[tok[1]]} parameters, "
                       f"got {len(tok) - 4}")  # fmt: skip
        if not all(math.isfinite(v) for v in _nums(name, line, tok[4:])):
            raise _Bad(f"{name} line {line} (camera_id {cid}): non-finite camera parameters")
        ids.append(cid)
    _unique(name, ids, "camera_id")
    return set(ids)


def _images_txt(data, camera_ids):
    name = "images.txt"
    lines = _text_lines(name, data)
    points2d = {}
    k = 0
    while k < len(lines):
        s = lines[k].strip()
        k += 1
        if not s or s.startswith("#"):
            continue
        tok = s.split()
        if len(tok) < 10:
            raise _Bad(f"{name} line {k}: expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME, got {len(tok)} fields")
        image_id, camera_id = _nums(name, k, [tok[0], tok[8]], int)
        pose = _nums(name, k, tok[1:8])
        why = _pose_problem(pose[:4], pose[4:])
        if why:
            raise _Bad(f"{name} line {k} (image_id {image_id}): {why}")
        if camera_ids is not None and camera_id not in camera_ids:
            raise _Bad(f"{name} line {k} (image_id {image_id}): camera_id {camera_id} is not in cameras.txt")
        if k >= len(lines):
            raise _Bad(f"{name} line {k} (image_id {image_id}): the POINTS2D line is missing (truncated)")
        pts = lines[k].split()
        k += 1
        if len(pts) % 3:
            raise _Bad(f"{name} line {k} (image_id {image_id}): POINTS2D is not (X, Y, POINT3D_ID) triples")
        if image_id in points2d:
            raise _Bad(f"{name} line {k - 1}: image_id {image_id} appears more than once")
        points2d[image_id] = len(pts) // 3
    return points2d


def _points3d_txt(data, points2d):
    name = "points3D.txt"
    ids, lengths, tracks = [], [], []
    for line, tok in _records(_text_lines(name, data)):
        if len(tok) < 8 or (len(tok) - 8) % 2:
            raise _Bad(f"{name} line {line}: expected POINT3D_ID X Y Z R G B ERROR TRACK[] as (IMAGE_ID, POINT2D_IDX)")
        pid = _nums(name, line, tok[:1], int)[0]
        vals = _nums(name, line, tok[1:8])
        if not all(math.isfinite(v) for v in vals[:3]):
            raise _Bad(f"{name} line {line} (point3D_id {pid}): non-finite point coordinates")
        why = _error_problem(vals[6])
        if why:
            raise _Bad(f"{name} line {line} (point3D_id {pid}): {why}")
        ids.append(pid)
        if len(ids) > MAX_LANDMARKS:
            raise _Bad(f"{name}: more than {MAX_LANDMARKS} points")
        tracks.append(_nums(name, line, tok[8:], int))
        lengths.append((len(tok) - 8) // 2)
    _unique(name, ids, "point3D_id")
    el = np.array([v for t in tracks for v in t], dtype=np.int64).reshape(-1, 2)
    _check_tracks(name, el[:, 0], np.asarray(ids), np.asarray(lengths, dtype=np.int64), el[:, 1], points2d)


def _pose_tokens(name, line, rec, tok):
    pose = _nums(name, line, tok)
    why = _pose_problem(pose[:4], pose[4:])
    if why:
        raise _Bad(f"{name} line {line} ({rec}): {why}")


def _rigs_txt(data):
    name = "rigs.txt"
    ids = []
    for line, tok in _records(_text_lines(name, data)):
        if len(tok) < 2:
            raise _Bad(f"{name} line {line}: expected RIG_ID NUM_SENSORS ...")
        rig_id, n_sensors = _nums(name, line, tok[:2], int)
        rec = f"rig_id {rig_id}"
        pos = 2 + (2 if n_sensors > 0 else 0)
        for _ in range(max(n_sensors - 1, 0)):
            if pos + 3 > len(tok) or tok[pos + 2] not in ("0", "1"):
                raise _Bad(f"{name} line {line} ({rec}): NUM_SENSORS {n_sensors} does not match the sensors given")
            has_pose = tok[pos + 2] == "1"
            pos += 3
            if has_pose:
                if pos + 7 > len(tok):
                    raise _Bad(f"{name} line {line} ({rec}): a sensor pose is cut short")
                _pose_tokens(name, line, rec, tok[pos : pos + 7])
                pos += 7
        if pos != len(tok):
            raise _Bad(f"{name} line {line} ({rec}): NUM_SENSORS {n_sensors} does not match the sensors given")
        ids.append(rig_id)
    _unique(name, ids, "rig_id")
    return set(ids)


def _frames_txt(data, rig_ids):
    name = "frames.txt"
    ids = []
    for line, tok in _records(_text_lines(name, data)):
        if len(tok) < 10:
            raise _Bad(f"{name} line {line}: expected FRAME_ID RIG_ID QW QX QY QZ TX TY TZ NUM_DATA_IDS ...")
        frame_id, rig_id = _nums(name, line, tok[:2], int)
        rec = f"frame_id {frame_id}"
        _pose_tokens(name, line, rec, tok[2:9])
        n_data = _nums(name, line, tok[9:10], int)[0]
        if len(tok) != 10 + 3 * n_data:
            raise _Bad(f"{name} line {line} ({rec}): NUM_DATA_IDS {n_data} does not match the {len(tok) - 10} "
                       "values after it")  # fmt: skip
        if rig_ids is not None and rig_id not in rig_ids:
            raise _Bad(f"{name} line {line} ({rec}): rig_id {rig_id} is not in rigs.txt")
        ids.append(frame_id)
    _unique(name, ids, "frame_id")


_WALKERS = {
    "bin": (_cameras_bin, _images_bin, _points3d_bin, _rigs_bin, _frames_bin),
    "txt": (_cameras_txt, _images_txt, _points3d_txt, _rigs_txt, _frames_txt),
}


def check_model_files(folder, fmt, max_bytes, error, copy_to=None):
    """Check the ``fmt`` (``"bin"`` / ``"txt"``) model files of ``folder`` record by record.

    Every file pycolmap reads is refused first when it is not a regular file (FIFO, device,
    socket, folder, also behind a symlink) or when the files together exceed ``max_bytes``;
    then each is read (bounded by its ``fstat`` size) and walked. ``error(message)`` builds the
    exception raised (a :class:`~scenes.colmap.ColmapError` with key ``path``); the message
    names the folder, the file and the record. With ``copy_to`` (a private folder) the checked
    bytes are written there, so that pycolmap reads exactly what was checked (a file swapped
    for a FIFO or a larger file after the check never reaches it).
    """
    names = MODEL_FILES[fmt]
    paths = {n: os.path.join(folder, n) for n in names}
    present = [n for n in names if not n.startswith(_OPTIONAL) or os.path.lexists(paths[n])]
    total = 0
    try:
        for n in present:
            total += check_regular_file(paths[n], f"COLMAP model {folder}")
    except ValueError as exc:
        raise error(str(exc)) from None
    if total > max_bytes:
        raise error(f"COLMAP model {folder}: {total} bytes, more than the limit of {max_bytes}")
    cams, images, points, rigs, frames = _WALKERS[fmt]

    def read(n):
        try:
            data = read_bounded(paths[n], f"COLMAP model {folder}", max_bytes)
        except ValueError as exc:
            raise error(str(exc)) from None
        if copy_to is not None:
            with open(os.path.join(copy_to, n), "wb") as fh:
                fh.write(data)
        return data

    try:
        camera_ids = cams(read(names[0]))
        points2d = images(read(names[1]), camera_ids)
        points(read(names[2]), points2d)
        rig_ids = rigs(read(names[3])) if names[3] in present else None
        if names[4] in present:
            frames(read(names[4]), rig_ids)
    except _Bad as exc:
        raise error(f"corrupt COLMAP model {folder}: {exc}") from None
