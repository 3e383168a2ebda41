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
import logging
import os
import zipfile
from dataclasses import dataclass

import numpy as np

from .tolerances import FEATURE_DB_MAX_BYTES, FEATURE_MAP_MAX_BYTES, FEATURE_MAP_MAX_DESCRIPTORS

__all__ = ["FeatureMap", "feature_map_from_colmap", "load_feature_map", "find_database", "DESCRIPTOR_SIZE",
           "NO_DESCRIPTORS"]  # fmt: skip

log = logging.getLogger(__name__)

#: Bytes of one SIFT descriptor (COLMAP stores them as uint8).
DESCRIPTOR_SIZE = 128
#: The start of the error for a map (model, database, file) that carries no descriptors.
NO_DESCRIPTORS = "map has no descriptors"
#: The database file names looked for beside a model folder (:func:`find_database`).
DATABASE_NAMES = ("database.db",)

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


def find_database(model_path):
    """The COLMAP database of a model folder: ``database.db`` in the folder, its parent or its
    grandparent (``project/database.db`` with ``project/sparse`` or ``project/sparse/0``), or None."""
    d = os.path.abspath(os.fspath(model_path))
    for folder in (d, os.path.dirname(d), os.path.dirname(os.path.dirname(d))):
        for name in DATABASE_NAMES:
            p = os.path.join(folder, name)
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


def feature_map_from_colmap(model_path, database_path=None, scale=1.0, transform=None, min_track_length=2,
                            max_reprojection_error=None):  # fmt: skip
    """The :class:`FeatureMap` of a COLMAP reconstruction (module docstring).

    Parameters
    ----------
    model_path : the model folder (``cameras``, ``images``, ``points3D`` .bin or .txt)
    database_path : its COLMAP database, or None: :func:`find_database` beside the model
    scale, transform : the similarity model -> world (``x_world = A (scale x_model) + t``, as
        ``landmarks.scale`` / ``landmarks.transform``)
    min_track_length, max_reprojection_error : the point filters of :func:`scenes.colmap.load_colmap`

    Raises
    ------
    ValueError
        ``map has no descriptors: ...`` (no database, no descriptors in it, no point of the model
        with a descriptor), ``database: ...`` (unreadable, not COLMAP's, of another model),
        :class:`scenes.colmap.ColmapError` for the model and the arguments.
    """
    from .colmap import load_colmap, read_colmap

    model = load_colmap(model_path, min_track_length, max_reprojection_error, scale, transform)
    db = database_path if database_path is not None else find_database(model.path)
    if db is None:
        raise ValueError(f"{NO_DESCRIPTORS}: no COLMAP database ({' or '.join(DATABASE_NAMES)}) beside the model "
                         f"{model.path} (a map for the real localizer needs the database its features were "
                         "extracted into)")  # fmt: skip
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
    if not rows:
        raise ValueError(f"{NO_DESCRIPTORS}: no point of the model {model.path} has a descriptor in {db}")
    owners = np.asarray(owners, dtype=np.int64)
    desc = np.stack(rows).astype(np.uint8)
    has = np.bincount(owners, minlength=len(model.points)) > 0
    keep = np.flatnonzero(has)
    remap = np.cumsum(has) - 1
    log.info("feature map of %s: %d points (%d without a descriptor dropped), %d descriptors from %s",
             model.path, len(keep), int((~has).sum()), len(desc), db)  # fmt: skip
    return FeatureMap(points=np.ascontiguousarray(model.points[keep]), point_ids=model.point_ids[keep].astype(np.int64),
                      descriptors=desc, owners=remap[owners].astype(np.int64), source=str(model.path))  # fmt: skip


# -- the .npz file -------------------------------------------------------------------------------


def load_feature_map(path):
    """A :class:`FeatureMap` from an ``.npz`` written by :meth:`FeatureMap.save`.

    The file must be a regular file of at most :data:`scenes.tolerances.FEATURE_MAP_MAX_BYTES`
    (refused by ``stat`` before it is opened otherwise); each array's stored size is checked
    against that budget before it is read (a compressed member cannot expand past it); no pickles.
    ``ValueError`` naming ``map`` and the file (``map has no descriptors: ...`` when it lacks them).
    """
    from field.safe_io import read_bounded

    path = os.fspath(path)
    data = read_bounded(path, "map", FEATURE_MAP_MAX_BYTES)
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            members = {i.filename: i for i in zf.infolist()}
            expanded = sum(i.file_size for i in members.values())
            if expanded > FEATURE_MAP_MAX_BYTES:
                raise ValueError(f"map: {path} expands to {expanded} bytes, more than the limit {FEATURE_MAP_MAX_BYTES}")
            if "descriptors.npy" not in members:
                raise ValueError(f"{NO_DESCRIPTORS}: {path} holds no descriptors array")
            arrays = {}
            for key in _KEYS:
                if f"{key}.npy" not in members:
                    raise ValueError(f"map: {path} is not a feature map (no {key!r} array)")
                arrays[key] = _read_member(zf, members[f"{key}.npy"], path, key)
    except zipfile.BadZipFile:
        raise ValueError(f"map: {path} is not a feature map (.npz) file") from None
    except (OSError, EOFError) as exc:
        raise ValueError(f"map: {path} is corrupt ({type(exc).__name__})") from None
    except ValueError as exc:
        if str(exc).startswith(("map:", NO_DESCRIPTORS)):
            raise
        raise ValueError(f"map: {path} is corrupt ({exc})") from None
    if arrays["format"].shape != () or arrays["format"].dtype.kind != "U" or str(arrays["format"]) != _FORMAT:
        raise ValueError(f"map: {path} is not a feature map of this version (format {_FORMAT!r} expected)")
    return FeatureMap(points=arrays["points"], point_ids=arrays["point_ids"], descriptors=arrays["descriptors"],
                      owners=arrays["owners"], source=path)  # fmt: skip


def _read_member(zf, info, path, key):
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
            raise ValueError(f"map: {path}: array {key!r} has an unknown .npy version {version}")
        if dtype.hasobject:
            raise ValueError(f"map: {path}: array {key!r} holds Python objects (refused: no pickles)")
        nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        if nbytes > info.file_size:
            raise ValueError(f"map: {path}: array {key!r} claims {nbytes} bytes in a {info.file_size}-byte member")
        raw = fh.read(nbytes)
    if len(raw) != nbytes:
        raise ValueError(f"map: {path}: array {key!r} is truncated")
    a = np.frombuffer(raw, dtype=dtype)
    a = a.reshape(shape, order="F" if fortran else "C")
    return np.array(a, dtype=dtype.newbyteorder("=")) if dtype.byteorder not in ("=", "|") else a.copy()
