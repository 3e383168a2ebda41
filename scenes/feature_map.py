"""A localization map with descriptors: the 3D points of a COLMAP reconstruction in the world
frame, each with the SIFT descriptors of its track.

:func:`feature_map_from_colmap` reads a model folder (``cameras``, ``images``, ``points3D``, read
and checked by :func:`scenes.colmap.load_colmap`, with its filters and its similarity model ->
world: ``x_world = A (scale x_model) + t``) and the COLMAP database of the reconstruction (the
``database.db`` the features were extracted into; opened read-only, never written). A point's
descriptors are those of its track elements ``(image_id, point2D_idx)``: row ``point2D_idx`` of
the database's descriptors of ``image_id`` (128 bytes, COLMAP's SIFT).

A :class:`FeatureMap` is saved as one ``.npz`` (:meth:`FeatureMap.save`, atomic) and read back by
:func:`load_feature_map` (a bounded read of a regular file, every array's shape, dtype and
range checked; no pickles). A model without a database, a database without descriptors, or an
``.npz`` without the ``descriptors`` array is refused with ``map has no descriptors: ...``.

Arrays (world frame, m)
-----------------------
* ``points (M, 3) float64``, ``point_ids (M,) int64`` (COLMAP's point3D ids, ascending);
* ``descriptors (D, 128) uint8`` and ``owners (D,) int64``: descriptor ``d`` belongs to point
  ``owners[d]``; ``owners`` is non-decreasing and every point owns at least one descriptor (so
  ``np.minimum.reduceat(x, starts)`` over ``starts = first descriptor of each point`` reduces
  per point).
"""

from __future__ import annotations

import io
import json
import logging
import math
import os
import zipfile
from dataclasses import dataclass

import numpy as np

from .tolerances import FEATURE_DB_MAX_BYTES, FEATURE_MAP_MAX_BYTES, FEATURE_MAP_MAX_DESCRIPTORS

__all__ = ["FeatureMap", "feature_map_from_colmap", "feature_map_from_reconstruction", "load_feature_map",
           "find_descriptors", "DESCRIPTOR_SIZE", "NO_DESCRIPTORS"]  # fmt: skip

log = logging.getLogger(__name__)

#: Bytes of one SIFT descriptor (COLMAP stores them as uint8).
DESCRIPTOR_SIZE = 128
#: The start of the error for a map (model, database, file) that carries no descriptors.
NO_DESCRIPTORS = "map has no descriptors"
#: The database file names looked for beside a model folder (:func:`find_descriptors`).
DATABASE_NAMES = ("database.db",)
#: The per-point descriptors file of :mod:`scenes.reconstruction` (``point3D_ids (M,) int64``,
#: ``descriptors (M, 128) uint8``: the mean of each track's descriptors).
POINT_DESCRIPTORS_FILE = "descriptors.npz"
#: The report of :mod:`scenes.reconstruction` beside its ``sparse/`` model (its ``alignment``
#: holds ``landmarks.scale`` and ``landmarks.transform``, model -> world).
RECONSTRUCTION_REPORT = "reconstruction.json"

_FORMAT = "fisher-field-planner feature map 1"
_KEYS = ("format", "points", "point_ids", "descriptors", "owners")


@dataclass(frozen=True, eq=False)
class FeatureMap:
    """3D points (world frame, m) with the SIFT descriptors of their tracks (module docstring).

    ``source`` says where the map came from (a model folder, an ``.npz``), for messages.
    """

    points: np.ndarray
    point_ids: np.ndarray
    descriptors: np.ndarray
    owners: np.ndarray
    source: str = ""

    def __post_init__(self):
        _check_arrays(self.points, self.point_ids, self.descriptors, self.owners, self.source or "feature map")

    @property
    def n_points(self):
        return int(len(self.points))

    @property
    def n_descriptors(self):
        return int(len(self.descriptors))

    def starts(self):
        """(M,) int64: index of each point's first descriptor (``owners`` is grouped by point)."""
        return np.searchsorted(self.owners, np.arange(self.n_points), side="left").astype(np.int64)

    def save(self, path):
        """Write the map as one uncompressed ``.npz`` at ``path`` (atomically: all or nothing)."""
        from field.atomic import atomic_write

        buf = io.BytesIO()
        np.savez(buf, format=np.array(_FORMAT), points=self.points, point_ids=self.point_ids,
                 descriptors=self.descriptors, owners=self.owners)  # fmt: skip
        atomic_write(path, buf.getvalue())
        return path


def _check_arrays(points, point_ids, descriptors, owners, where):
    """Shapes, dtypes and ranges of a map's arrays; ``ValueError`` naming ``where`` and the array."""

    def bad(name, msg):
        return ValueError(f"{where}: {name} {msg}")

    if not (isinstance(points, np.ndarray) and points.dtype == np.float64 and points.ndim == 2
            and points.shape[1] == 3):  # fmt: skip
        raise bad("points", f"must be (M, 3) float64, got {getattr(points, 'dtype', None)} {np.shape(points)}")
    M = len(points)
    if M == 0:
        raise bad("points", "is empty (a map needs points)")
    if not np.isfinite(points).all():
        raise bad("points", f"has non-finite values (point {int(np.flatnonzero(~np.isfinite(points).all(1))[0])})")
    if not (isinstance(point_ids, np.ndarray) and point_ids.dtype == np.int64 and point_ids.shape == (M,)):
        raise bad("point_ids", f"must be ({M},) int64, got {getattr(point_ids, 'dtype', None)} {np.shape(point_ids)}")
    if M > 1 and not (np.diff(point_ids) > 0).all():
        raise bad("point_ids", "must be strictly increasing")
    if not (isinstance(descriptors, np.ndarray) and descriptors.dtype == np.uint8 and descriptors.ndim == 2
            and descriptors.shape[1] == DESCRIPTOR_SIZE):  # fmt: skip
        raise bad("descriptors", f"must be (D, {DESCRIPTOR_SIZE}) uint8, got "
                                 f"{getattr(descriptors, 'dtype', None)} {np.shape(descriptors)}")  # fmt: skip
    D = len(descriptors)
    if D > FEATURE_MAP_MAX_DESCRIPTORS:
        raise bad("descriptors", f"has {D} rows, more than {FEATURE_MAP_MAX_DESCRIPTORS}")
    if not (isinstance(owners, np.ndarray) and owners.dtype == np.int64 and owners.shape == (D,)):
        raise bad("owners", f"must be ({D},) int64, got {getattr(owners, 'dtype', None)} {np.shape(owners)}")
    if D and (owners.min() < 0 or owners.max() >= M):
        raise bad("owners", f"must index the {M} points (0..{M - 1}), got {int(owners.min())}..{int(owners.max())}")
    if D > 1 and (np.diff(owners) < 0).any():
        raise bad("owners", "must be non-decreasing (descriptors grouped by point)")
    n_own = np.bincount(owners, minlength=M) if D else np.zeros(M, dtype=np.int64)
    if (n_own == 0).any():
        raise bad("owners", f"point {int(np.flatnonzero(n_own == 0)[0])} owns no descriptor "
                            f"({int((n_own == 0).sum())} of {M} points own none)")  # fmt: skip


# -- from a COLMAP reconstruction ----------------------------------------------------------------


def find_descriptors(model_path):
    """The descriptor source of a model folder, or None: a COLMAP ``database.db`` in the folder,
    its parent or its grandparent (``project/database.db`` with ``project/sparse`` or
    ``project/sparse/0``) or in ``work/`` beside the folder, else a ``descriptors.npz`` (one
    descriptor per point, :mod:`scenes.reconstruction`'s) in the folder or its parent."""
    d = os.path.abspath(os.fspath(model_path))
    up = os.path.dirname(d)
    for p in (*(os.path.join(f, n) for f in (d, up, os.path.dirname(up)) for n in DATABASE_NAMES),
              *(os.path.join(up, "work", n) for n in DATABASE_NAMES),
              *(os.path.join(f, POINT_DESCRIPTORS_FILE) for f in (d, up))):  # fmt: skip
        if os.path.lexists(p):
            return p
    return None


def _read_database(db_path):
    """``(names {image_id: name}, descriptors {image_id: (n, 128) uint8})`` of a COLMAP database,
    opened read-only (SQLite ``mode=ro``, ``immutable``); ``ValueError`` naming ``database``."""
    import sqlite3
    import urllib.parse

    from field.safe_io import check_regular_file

    check_regular_file(db_path, "database", FEATURE_DB_MAX_BYTES)
    uri = "file:" + urllib.parse.quote(os.path.abspath(db_path)) + "?mode=ro&immutable=1"
    try:
        con = sqlite3.connect(uri, uri=True)
    except sqlite3.Error as exc:
        raise ValueError(f"database: cannot open {db_path}: {exc}") from None
    try:
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if "images" not in tables:
            raise ValueError(f"database: {db_path} is not a COLMAP database (no images table)")
        if "descriptors" not in tables:
            raise ValueError(f"{NO_DESCRIPTORS}: the database {db_path} has no descriptors table")
        names = {int(i): str(n) for i, n in con.execute("SELECT image_id, name FROM images")}
        out, total = {}, 0
        for iid, rows, cols, blob in con.execute("SELECT image_id, rows, cols, data FROM descriptors"):
            rows, cols = int(rows), int(cols)
            if rows == 0:
                continue
            if cols != DESCRIPTOR_SIZE or blob is None or len(blob) != rows * cols:
                raise ValueError(f"database: {db_path}, image {iid}: descriptors of {rows} x {cols} in "
                                 f"{0 if blob is None else len(blob)} bytes (expected {DESCRIPTOR_SIZE}-byte rows)")
            total += rows
            if total > FEATURE_MAP_MAX_DESCRIPTORS:
                raise ValueError(f"database: {db_path} holds more than {FEATURE_MAP_MAX_DESCRIPTORS} descriptors")
            out[int(iid)] = np.frombuffer(blob, dtype=np.uint8).reshape(rows, cols)
    except sqlite3.DatabaseError as exc:
        raise ValueError(f"database: cannot read {db_path} (not a COLMAP database, or corrupt: {exc})") from None
    finally:
        con.close()
    if not out:
        raise ValueError(f"{NO_DESCRIPTORS}: the database {db_path} holds no descriptors")
    return names, out


def feature_map_from_colmap(model_path, descriptors_path=None, scale=1.0, transform=None, min_track_length=2,
                            max_reprojection_error=None):  # fmt: skip
    """The :class:`FeatureMap` of a COLMAP reconstruction (module docstring).

    Parameters
    ----------
    model_path : the model folder (``cameras``, ``images``, ``points3D`` .bin or .txt)
    descriptors_path : its COLMAP database (the descriptors of every track element), or a
        ``descriptors.npz`` of one descriptor per point (:mod:`scenes.reconstruction`), or None:
        :func:`find_descriptors` beside the model
    scale, transform : the similarity model -> world (``x_world = A (scale x_model) + t``, as
        ``landmarks.scale`` / ``landmarks.transform``)
    min_track_length, max_reprojection_error : the point filters of :func:`scenes.colmap.load_colmap`

    Raises
    ------
    ValueError
        ``map has no descriptors: ...`` (no database or descriptors file, none in it, no point of
        the model with a descriptor), ``database: ...`` (unreadable, not COLMAP's, of another
        model), :class:`scenes.colmap.ColmapError` for the model and the arguments.
    """
    from .colmap import load_colmap

    model = load_colmap(model_path, min_track_length, max_reprojection_error, scale, transform)
    src = os.fspath(descriptors_path) if descriptors_path is not None else find_descriptors(model.path)
    if src is None:
        raise ValueError(f"{NO_DESCRIPTORS}: no COLMAP database ({' or '.join(DATABASE_NAMES)}) or "
                         f"{POINT_DESCRIPTORS_FILE} beside the model {model.path} (a map for the real localizer needs "
                         "the database its features were extracted into)")  # fmt: skip
    if src.endswith(".npz"):
        owners, desc = _point_descriptors(model, src)
    else:
        owners, desc = _track_descriptors(model, src)
    if len(desc) == 0:
        raise ValueError(f"{NO_DESCRIPTORS}: no point of the model {model.path} has a descriptor in {src}")
    has = np.bincount(owners, minlength=len(model.points)) > 0
    keep = np.flatnonzero(has)
    remap = np.cumsum(has) - 1
    log.info("feature map of %s: %d points (%d without a descriptor dropped), %d descriptors from %s",
             model.path, len(keep), int((~has).sum()), len(desc), src)  # fmt: skip
    return FeatureMap(points=np.ascontiguousarray(model.points[keep]), point_ids=model.point_ids[keep].astype(np.int64),
                      descriptors=desc, owners=remap[owners].astype(np.int64), source=str(model.path))  # fmt: skip


def _track_descriptors(model, db):
    """``(owners (D,), descriptors (D, 128))``: every track element's descriptor from the database."""
    from .colmap import read_colmap

    names, descs = _read_database(db)
    rec = read_colmap(model.path)
    for iid in model.image_ids:
        name = rec.images[int(iid)].name
        if names.get(int(iid)) != name:
            raise ValueError(f"database: {db} does not belong to the model {model.path} (image {int(iid)} is "
                             f"{name!r} in the model, {names.get(int(iid))!r} in the database)")  # fmt: skip
    owners, rows = [], []
    for k, pid in enumerate(model.point_ids):
        for e in rec.points3D[int(pid)].track.elements:
            d = descs.get(int(e.image_id))
            if d is None or int(e.point2D_idx) >= len(d):
                continue
            owners.append(k)
            rows.append(d[int(e.point2D_idx)])
    desc = np.stack(rows).astype(np.uint8) if rows else np.zeros((0, DESCRIPTOR_SIZE), dtype=np.uint8)
    return np.asarray(owners, dtype=np.int64), desc


def _point_descriptors(model, path):
    """``(owners (D,), descriptors (D, 128))`` from a per-point ``descriptors.npz``."""
    a = _read_npz(path, "descriptors", ("point3D_ids", "descriptors"), "is not a descriptors file")
    ids, desc = a["point3D_ids"], a["descriptors"]
    if ids.ndim != 1 or ids.dtype.kind not in "iu" or desc.dtype != np.uint8 or desc.shape != (len(ids), DESCRIPTOR_SIZE):
        raise ValueError(f"descriptors: {path}: expected point3D_ids (M,) integers and descriptors (M, "
                         f"{DESCRIPTOR_SIZE}) uint8, got {ids.dtype} {ids.shape} and {desc.dtype} {desc.shape}")
    order = np.argsort(ids, kind="stable")
    ids, desc = ids[order].astype(np.int64), desc[order]
    pos = np.searchsorted(ids, model.point_ids)
    pos = np.minimum(pos, max(len(ids) - 1, 0))
    found = np.flatnonzero(ids[pos] == model.point_ids) if len(ids) else np.zeros(0, dtype=np.int64)
    return found.astype(np.int64), np.ascontiguousarray(desc[pos[found]])


def feature_map_from_reconstruction(folder):
    """The :class:`FeatureMap` of a reconstruction folder of :mod:`scenes.reconstruction`
    (``sparse/``, ``descriptors.npz`` or a database, ``reconstruction.json`` whose ``alignment``
    gives ``landmarks.scale`` / ``landmarks.transform``), in the world frame."""
    from field.safe_io import read_bounded

    from .tolerances import YAML_MAX_BYTES

    folder = os.fspath(folder)
    report = os.path.join(folder, RECONSTRUCTION_REPORT)
    try:
        doc = json.loads(read_bounded(report, "reconstruction", YAML_MAX_BYTES).decode("utf-8"))
        align = doc["alignment"]
        scale, transform = float(align["landmarks.scale"]), align["landmarks.transform"]
    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, ValueError) and str(exc).startswith("reconstruction:"):
            raise
        raise ValueError(f"reconstruction: {report} is not a reconstruction report with an alignment "
                         f"({type(exc).__name__})") from None  # fmt: skip
    return feature_map_from_colmap(os.path.join(folder, "sparse"), None, scale, transform, 1)


# -- the .npz file -------------------------------------------------------------------------------


def load_feature_map(path):
    """A :class:`FeatureMap` from an ``.npz`` written by :meth:`FeatureMap.save`.

    The file must be a regular file of at most :data:`scenes.tolerances.FEATURE_MAP_MAX_BYTES`
    (refused by ``stat`` before it is opened otherwise); each array's stored size is checked
    against that budget before it is read (a compressed member cannot expand past it); no pickles.
    ``ValueError`` naming ``map`` and the file (``map has no descriptors: ...`` when it lacks them).
    """
    path = os.fspath(path)
    arrays = _read_npz(path, "map", _KEYS, "is not a feature map")
    if arrays["format"].shape != () or arrays["format"].dtype.kind != "U" or str(arrays["format"]) != _FORMAT:
        raise ValueError(f"map: {path} is not a feature map of this version (format {_FORMAT!r} expected)")
    return FeatureMap(points=arrays["points"], point_ids=arrays["point_ids"], descriptors=arrays["descriptors"],
                      owners=arrays["owners"], source=path)  # fmt: skip


def _read_npz(path, what, keys, not_ours):
    """``{key: array}`` of the ``keys`` of an ``.npz`` (bounded: module docstring of
    :func:`load_feature_map`); ``ValueError`` naming ``what`` and ``path``, ``map has no
    descriptors: ...`` when ``descriptors`` is asked for and missing."""
    from field.safe_io import read_bounded

    data = read_bounded(path, what, FEATURE_MAP_MAX_BYTES)
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            members = {i.filename: i for i in zf.infolist()}
            expanded = sum(i.file_size for i in members.values())
            if expanded > FEATURE_MAP_MAX_BYTES:
                raise ValueError(f"{what}: {path} expands to {expanded} bytes, more than the limit "
                                 f"{FEATURE_MAP_MAX_BYTES}")  # fmt: skip
            if "descriptors" in keys and "descriptors.npy" not in members:
                raise ValueError(f"{NO_DESCRIPTORS}: {path} holds no descriptors array")
            arrays = {}
            for key in keys:
                if f"{key}.npy" not in members:
                    raise ValueError(f"{what}: {path} {not_ours} (no {key!r} array)")
                arrays[key] = _read_member(zf, members[f"{key}.npy"], f"{what}: {path}", key)
    except zipfile.BadZipFile:
        raise ValueError(f"{what}: {path} {not_ours} (not an .npz file)") from None
    except (OSError, EOFError, zipfile.LargeZipFile) as exc:
        raise ValueError(f"{what}: {path} is corrupt ({type(exc).__name__})") from None
    except ValueError as exc:
        if str(exc).startswith((f"{what}:", NO_DESCRIPTORS)):
            raise
        raise ValueError(f"{what}: {path} is corrupt ({exc})") from None
    return arrays


def _read_member(zf, info, where, key):
    """One ``.npy`` member of the zip: its header first (no object dtype; the shape's bytes must
    fit in the member), then the data, so a lying header cannot make the read allocate."""
    fmt = np.lib.format
    with zf.open(info) as fh:
        version = fmt.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = fmt.read_array_header_1_0(fh)
        elif version in ((2, 0), (3, 0)):
            shape, fortran, dtype = fmt.read_array_header_2_0(fh)
        else:
            raise ValueError(f"{where}: array {key!r} has an unknown .npy version {version}")
        if dtype.hasobject:
            raise ValueError(f"{where}: array {key!r} holds Python objects (refused: no pickles)")
        nbytes = math.prod(int(n) for n in shape) * dtype.itemsize
        if nbytes > info.file_size:
            raise ValueError(f"{where}: array {key!r} claims {nbytes} bytes in a {info.file_size}-byte member")
        raw = fh.read(nbytes)
    if len(raw) != nbytes:
        raise ValueError(f"{where}: array {key!r} is truncated")
    a = np.frombuffer(raw, dtype=dtype)
    a = a.reshape(shape, order="F" if fortran else "C")
    return np.array(a, dtype=dtype.newbyteorder("=")) if dtype.byteorder not in ("=", "|") else a.copy()
