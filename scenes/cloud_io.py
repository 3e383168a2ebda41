"""Point-cloud landmark files: PLY (vertices, normals if present) and LAS/LAZ (``laspy``, optional).

:func:`load_point_cloud` returns ``(points (M, 3) float64, normals (M, 3) float64 or None)``;
:func:`scenes.landmark_sources.load_landmark_points` dispatches on the extension to it or to
:func:`scenes.landmarks.load_landmarks` (text, ``.npy``). Errors are ``ValueError`` /
``FileNotFoundError`` naming the file, never quoting its contents; the size limits of
:mod:`scenes.tolerances` apply. A FIFO or a device is refused by ``stat`` before it is opened
(:mod:`field.safe_io`); a PLY file's header counts are checked against its body
(:func:`check_ply_bytes`) before trimesh parses the same bytes.
"""

from __future__ import annotations

import io
import os
import re
import struct

import numpy as np

from field.safe_io import check_regular_file, read_bounded

from .tolerances import LANDMARK_FILE_MAX_BYTES, MAX_LANDMARKS, PLY_MAX_HEADER_BYTES

__all__ = ["POINT_CLOUD_EXTENSIONS", "load_point_cloud", "check_ply_bytes"]

#: Extensions read as point clouds (lower case).
POINT_CLOUD_EXTENSIONS = (".ply", ".las", ".laz")


def _ext(path):
    return os.path.splitext(os.fspath(path))[1].lower()


def _check_file(path):
    """A missing file is FileNotFoundError; a FIFO, a device, a socket or a folder (also behind a
    symlink) or a file over :data:`LANDMARK_FILE_MAX_BYTES` is ValueError, found by ``stat``
    before anything opens the file."""
    if not os.path.lexists(path):
        raise FileNotFoundError(f"landmark file not found: {path}")
    check_regular_file(path, "landmark file", LANDMARK_FILE_MAX_BYTES)


def _finish(path, pts, normals):
    pts = np.asarray(pts, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] == 0:
        raise ValueError(f"landmark file {path}: expected M > 0 points, got shape {pts.shape}")
    if pts.shape[0] > MAX_LANDMARKS:
        raise ValueError(f"landmark file {path}: {pts.shape[0]} landmarks, more than {MAX_LANDMARKS}")
    if not np.all(np.isfinite(pts)):
        raise ValueError(f"landmark file {path}: non-finite values")
    if normals is not None:
        n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
        norm = np.linalg.norm(n, axis=1)
        if len(n) != len(pts) or not np.all(np.isfinite(n)) or np.any(norm < 1e-9):
            raise ValueError(f"landmark file {path}: normals (nx, ny, nz) must be finite and non-zero for every point")
        normals = n / norm[:, None]
    return pts, normals


# PLY scalar types -> struct format characters
_PLY_TYPES = {"char": "b", "int8": "b", "uchar": "B", "uint8": "B", "short": "h", "int16": "h", "ushort": "H",
              "uint16": "H", "int": "i", "int32": "i", "uint": "I", "uint32": "I", "float": "f", "float32": "f",
              "double": "d", "float64": "d"}  # fmt: skip
_PLY_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
_COUNT = re.compile(r"^[0-9]+$")


def _ply_header(path, data, label, max_vertices):
    """``(format, elements, body offset)`` of a PLY file's bytes; ``elements`` is a list of
    ``(name, count, props)``, ``props`` a list of ``(name, type)`` or ``(name, count type, item type)``."""

    def bad(msg):
        return ValueError(f"{label} {path}: {msg}")

    if not (data.startswith(b"ply\n") or data.startswith(b"ply\r\n")):
        raise bad("not a PLY file (no 'ply' first line)")
    end = data.find(b"end_header", 0, PLY_MAX_HEADER_BYTES)
    nl = data.find(b"\n", end) if end >= 0 else -1
    if end < 0 or nl < 0:
        raise bad(f"PLY header without an end_header line in its first {PLY_MAX_HEADER_BYTES} bytes")
    try:
        lines = data[:end].decode("ascii").splitlines()
    except UnicodeDecodeError as exc:
        raise bad(f"PLY header is not ASCII text (byte {exc.start})") from None
    if data[end:nl].strip() != b"end_header":
        raise bad(f"PLY header line {len(lines) + 1}: expected end_header")
    fmt, elements = None, []
    for k, line in enumerate(lines[1:], start=2):
        tok = line.split()
        if not tok or tok[0] in ("comment", "obj_info"):
            continue
        if tok[0] == "format":
            if len(tok) != 3 or tok[1] not in _PLY_FORMATS or fmt is not None:
                raise bad(f"PLY header line {k}: expected 'format ascii|binary_little_endian|binary_big_endian 1.0'")
            fmt = tok[1]
        elif tok[0] == "element":
            if len(tok) != 3:
                raise bad(f"PLY header line {k}: expected 'element NAME COUNT'")
            if not _COUNT.match(tok[2]):
                shown = tok[2] if re.match(r"^[+-]?[0-9]+$", tok[2]) else "a non-integer"
                raise bad(f"PLY header line {k}: element {tok[1]!s:.40} count must be a non-negative integer, "
                          f"got {shown}")  # fmt: skip
            elements.append((tok[1], int(tok[2]), []))
        elif tok[0] == "property":
            if not elements:
                raise bad(f"PLY header line {k}: property before any element")
            if len(tok) == 3 and tok[1] in _PLY_TYPES:
                elements[-1][2].append((tok[2], tok[1]))
            elif len(tok) == 5 and tok[1] == "list" and tok[2] in _PLY_TYPES and tok[3] in _PLY_TYPES:
                if _PLY_TYPES[tok[2]] in "fd":
                    raise bad(f"PLY header line {k}: a list count must have an integer type")
                elements[-1][2].append((tok[4], tok[2], tok[3]))
            else:
                raise bad(f"PLY header line {k}: expected 'property TYPE NAME' or 'property list TYPE TYPE NAME' "
                          "with PLY types")  # fmt: skip
        else:
            raise bad(f"PLY header line {k}: unexpected line")
    if fmt is None:
        raise bad("PLY header without a format line")
    vertex = next((e for e in elements if e[0] == "vertex"), None)
    if vertex is None:
        raise bad("PLY file without an element vertex")
    names = {p[0]: p for p in vertex[2]}
    if not all(c in names and len(names[c]) == 2 for c in "xyz"):
        raise bad("PLY element vertex without scalar x, y and z properties")
    if max_vertices is not None and vertex[1] > max_vertices:
        raise bad(f"PLY header declares {vertex[1]} vertices, more than {max_vertices}")
    return fmt, elements, nl + 1


def _ply_binary_rows(path, data, pos, endian, name, count, props, label):
    """Offset after the ``count`` rows of a binary element with list properties."""
    sizes = [(struct.Struct(endian + _PLY_TYPES[p[1]]), struct.calcsize(endian + _PLY_TYPES[p[-1]])) for p in props]
    is_list = [len(p) == 3 for p in props]
    min_row = sum(c.size for c, _ in sizes)
    if count > (len(data) - pos) // min_row:
        raise ValueError(f"{label} {path}: PLY element {name}: {count} rows declared, more than the "
                         f"{len(data) - pos} bytes left can hold")  # fmt: skip
    for i in range(count):
        for (cs, item), lst in zip(sizes, is_list):
            if pos + cs.size > len(data):
                raise ValueError(f"{label} {path}: PLY element {name} row {i}: truncated")
            if lst:
                (n,) = cs.unpack_from(data, pos)
                pos += cs.size
                if n < 0 or n * item > len(data) - pos:
                    raise ValueError(f"{label} {path}: PLY element {name} row {i}: list length {n} does not "
                                     f"fit in the {len(data) - pos} bytes left")  # fmt: skip
                pos += n * item
            else:
                pos += cs.size
    return pos


def _ply_check_binary(path, data, pos, endian, elements, label):
    for name, count, props in elements:
        if any(len(p) == 3 for p in props):
            pos = _ply_binary_rows(path, data, pos, endian, name, count, props, label)
            continue
        row = sum(struct.calcsize(endian + _PLY_TYPES[p[1]]) for p in props)
        left = len(data) - pos
        if count * row > left:
            raise ValueError(f"{label} {path}: PLY element {name}: {count} rows of {row} bytes need "
                             f"{count * row} bytes, the body has {left} left")  # fmt: skip
        pos += count * row
    if pos != len(data):
        raise ValueError(f"{label} {path}: PLY body: {len(data) - pos} bytes after the elements the header "
                         "declares")  # fmt: skip


def _ply_check_ascii(path, data, pos, elements, label):
    try:
        lines = data[pos:].decode("ascii").splitlines()
    except UnicodeDecodeError as exc:
        raise ValueError(f"{label} {path}: PLY body is not ASCII text (byte {pos + exc.start})") from None
    at = 0
    for name, count, props in elements:
        for i in range(count):
            while at < len(lines) and not lines[at].strip():
                at += 1
            if at == len(lines):
                raise ValueError(f"{label} {path}: PLY element {name}: the header declares {count} rows, "
                                 f"the body holds {i}")  # fmt: skip
            tok = lines[at].split()
            at += 1
            k = 0
            for p in props:
                if len(p) == 3:
                    n = int(tok[k]) if k < len(tok) and _COUNT.match(tok[k]) else -1
                    if n < 0:
                        k = len(tok) + 1
                        break
                    k += 1 + n
                else:
                    k += 1
            if k != len(tok):
                raise ValueError(f"{label} {path}: PLY element {name} row {i}: the values do not match the "
                                 "properties of the header")  # fmt: skip
    extra = sum(1 for line in lines[at:] if line.strip())
    if extra:
        raise ValueError(f"{label} {path}: PLY body: {extra} row(s) more than the header declares")


def check_ply_bytes(path, data, label="landmark file", max_vertices=MAX_LANDMARKS):
    """Check a PLY file's bytes before a parser sees them: the header (format, elements with
    non-negative integer counts, PLY property types, a vertex element with x, y, z, at most
    ``max_vertices`` vertices or None for no limit) and every element's rows against the body
    (binary: the exact byte count, list lengths within the bytes left; ASCII: one row per line,
    values matching the properties; no row missing, none extra, no trailing bytes).
    ``ValueError`` ``"<label> <path>: ..."``; returns the number of vertices."""
    fmt, elements, pos = _ply_header(path, data, label, max_vertices)
    if fmt == "ascii":
        _ply_check_ascii(path, data, pos, elements, label)
    else:
        _ply_check_binary(path, data, pos, _PLY_FORMATS[fmt], elements, label)
    return next(e[1] for e in elements if e[0] == "vertex")


def _ply(path):
    """Points and normals of a PLY file, after its header counts are checked against its body
    (every element's rows, binary or ASCII: no row missing, none extra, no trailing bytes)."""
    import trimesh

    data = read_bounded(path, "landmark file", LANDMARK_FILE_MAX_BYTES)
    n_vertices = check_ply_bytes(path, data)
    try:
        obj = trimesh.load(io.BytesIO(data), file_type="ply", process=False)
    except Exception as exc:  # trimesh raises many types for malformed files
        raise ValueError(f"cannot read landmark file {path}: not a valid PLY file ({type(exc).__name__})") from None
    if not isinstance(obj, (trimesh.PointCloud, trimesh.Trimesh)):
        raise ValueError(f"landmark file {path}: no vertices")
    pts = np.asarray(obj.vertices)
    if len(pts) != n_vertices:
        raise ValueError(f"landmark file {path}: read {len(pts)} vertices, the PLY header declares {n_vertices}")
    normals = None
    raw = obj.metadata.get("_ply_raw", {}) if isinstance(obj.metadata, dict) else {}
    vertex = raw.get("vertex", {}) if isinstance(raw, dict) else {}
    data = vertex.get("data") if isinstance(vertex, dict) else None
    # binary PLY: a structured array; ASCII PLY: a dict of columns
    names = tuple(data) if isinstance(data, dict) else (getattr(getattr(data, "dtype", None), "names", None) or ())
    if all(k in names for k in ("nx", "ny", "nz")):
        normals = np.column_stack([np.asarray(data[k], dtype=np.float64).reshape(-1) for k in ("nx", "ny", "nz")])
    return pts, normals


#: Names (lower case, ``_`` dropped) of LAS extra dimensions read as the normal's x, y, z.
LAS_NORMAL_NAMES = (("nx", "normalx"), ("ny", "normaly"), ("nz", "normalz"))


def _import_laspy(path):
    try:
        import laspy
    except ImportError:
        raise ValueError(f"landmark file {path}: reading .las/.laz needs the optional package laspy "
                         "(pip install laspy; .laz also needs lazrs)") from None  # fmt: skip
    return laspy


def _las_check_header(path, header, size):
    """Refuse a header whose points cannot be in the file (a truncated file, a forged count) before
    the points are read: laspy reads what is there and drops a partial last record silently."""
    n = int(header.point_count)
    if n > MAX_LANDMARKS:
        raise ValueError(f"landmark file {path}: the LAS header declares {n} points, more than {MAX_LANDMARKS}")
    if header.are_points_compressed:
        return n
    end = int(getattr(header, "start_of_first_evlr", 0) or 0) or size
    room = end - int(header.offset_to_point_data)
    need = n * int(header.point_format.size)
    if room < need:
        raise ValueError(f"cannot read landmark file {path}: truncated LAS file ({n} points of "
                         f"{header.point_format.size} bytes need {need} bytes of point data, "
                         f"the file has {max(room, 0)})")  # fmt: skip
    return n


def _las_normals(las):
    """``(M, 3)`` normals from the extra dimensions named in :data:`LAS_NORMAL_NAMES`, or None."""
    names = {n.lower().replace("_", ""): n for n in las.point_format.extra_dimension_names}
    cols = []
    for options in LAS_NORMAL_NAMES:
        found = next((names[o] for o in options if o in names), None)
        if found is None:
            return None
        cols.append(np.asarray(las[found], dtype=np.float64).reshape(-1))
    return np.column_stack(cols)


def _las(path):
    """Scaled ``x, y, z`` (float64, m) and the normals of a LAS/LAZ file (``laspy``)."""
    from field.safe_io import open_regular

    laspy = _import_laspy(path)
    fh, size = open_regular(path, "landmark file", LANDMARK_FILE_MAX_BYTES)
    with fh:
        try:
            with laspy.open(fh, closefd=False) as reader:
                n = _las_check_header(path, reader.header, size)
                if reader.header.are_points_compressed and not laspy.LazBackend.detect_available():
                    raise ValueError(f"landmark file {path}: a compressed LAZ file needs a LAZ backend for laspy "
                                     "(pip install lazrs)")  # fmt: skip
                las = reader.read()
            if len(las.points) != n:
                raise ValueError(f"cannot read landmark file {path}: truncated LAS file "
                                 f"({len(las.points)} of the {n} points in the header)")  # fmt: skip
            pts = np.column_stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)])
            normals = _las_normals(las)
        except Exception as exc:  # laspy raises many types for malformed files
            if isinstance(exc, ValueError) and str(exc).startswith(("cannot read landmark file", "landmark file")):
                raise  # ours, above
            raise ValueError(f"cannot read landmark file {path}: not a valid LAS/LAZ file "
                             f"({type(exc).__name__})") from None
    return pts, normals


def load_point_cloud(path):
    """Points (and normals) of a ``.ply`` or ``.las`` / ``.laz`` file.

    PLY: the vertices (a mesh's faces are ignored); normals from the vertex properties
    ``nx, ny, nz`` when present (normalized), else None. LAS/LAZ: the scaled ``x, y, z``
    (needs ``laspy``; ``.laz`` also a LAZ backend, ``lazrs``), normals from the extra dimensions
    ``nx, ny, nz`` (or ``normal_x, normal_y, normal_z``) when present; a header whose point count
    the file cannot hold (truncated) is refused.

    Returns
    -------
    points : (M, 3) float64
    normals : (M, 3) float64 or None

    Raises
    ------
    FileNotFoundError, ValueError
    """
    path = os.fspath(path)
    _check_file(path)
    ext = _ext(path)
    if ext == ".ply":
        pts, normals = _ply(path)
    elif ext in (".las", ".laz"):
        pts, normals = _las(path)
    else:
        raise ValueError(f"landmark file {path}: not a point cloud extension ({', '.join(POINT_CLOUD_EXTENSIONS)})")
    return _finish(path, pts, normals)
