"""Field files (``.npz``) are untrusted: validated completely before any kernel sees them.

:meth:`field.InformationField.load` calls :func:`read_field_file`, which checks, in this
order and before reading an array's data: the file (a regular file, a zip of ``.npy`` members,
only the members a field file has), the metadata (JSON, every key through :data:`META_KEYS`),
each array's header (shape against the metadata, dtype, C order, bytes within
:data:`field.limits.MAX_FIELD_BYTES`), then the data (the checksum, finiteness, unit normals).
Anything wrong is a ``ValueError`` naming the file and what is wrong; the file's content is
never quoted.

The checksum (``meta["checksum"]``) is a SHA-256 over the arrays' dtypes, shapes and bytes
(:func:`arrays_checksum`). It detects corruption and truncation, not a deliberate forgery;
forged arrays still pass through the structural checks, which are what keeps the kernels in
bounds.

Metadata keys are a table, key -> validator: a new key is one entry in :data:`META_KEYS`
(required) or :data:`OPTIONAL_META_KEYS` (with its default); unknown keys are refused.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tokenize
import zipfile

import numpy as np

from .limits import MAX_FIELD_BYTES, MAX_FIELD_META_BYTES, MAX_FIELD_VOXELS
from .safe_io import open_regular
from .tolerances import NORMAL_TOL
from .visibility import visibility_from_dict

__all__ = ["read_field_file", "arrays_checksum", "META_KEYS", "OPTIONAL_META_KEYS", "ARRAY_MEMBERS"]

#: Arrays of a field file: required ones and optional ones.
ARRAY_MEMBERS = {"meta": True, "data": True, "landmarks": True, "normals": False}
_CHECKSUMMED = ("data", "landmarks", "normals")
CHECKSUM_ALGORITHM = "sha256"


class _Bad(ValueError):
    """A problem found in a field file; :func:`read_field_file` prefixes the file name."""


# ----------------------------------------------------------------------------- meta validators
def _str(key, value):
    if not isinstance(value, str) or not value:
        raise _Bad(f"meta.{key}: expected a non-empty string, got {type(value).__name__}")
    return value


def _int(key, value, lo=None):
    if isinstance(value, bool) or not isinstance(value, int):
        raise _Bad(f"meta.{key}: expected an integer, got {type(value).__name__}")
    if lo is not None and value < lo:
        raise _Bad(f"meta.{key}: must be >= {lo}, got {value}")
    return value


def _float(key, value, lo=None, lo_open=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _Bad(f"meta.{key}: expected a number, got {type(value).__name__}")
    v = float(value)
    if not math.isfinite(v):
        raise _Bad(f"meta.{key}: must be finite, got {v}")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise _Bad(f"meta.{key}: must be {'>' if lo_open else '>='} {lo}, got {v}")
    return v


def _lower(key, value):
    if not isinstance(value, list) or len(value) != 3:
        raise _Bad(f"meta.{key}: expected a list of 3 numbers")
    return [_float(f"{key}[{i}]", v) for i, v in enumerate(value)]


def _shape(key, value, max_voxels=MAX_FIELD_VOXELS):
    if not isinstance(value, list) or len(value) != 3:
        raise _Bad(f"meta.{key}: expected a list of 3 integers")
    out = [_int(f"{key}[{i}]", v, lo=1) for i, v in enumerate(value)]
    n = math.prod(out)
    if n > max_voxels:
        raise _Bad(f"meta.{key}: {out} is {n} voxels, more than {max_voxels}")
    return out


def _kernel(key, value):
    from .metrics import KERNELS

    if value not in KERNELS:
        raise _Bad(f"meta.{key}: expected one of {list(KERNELS)}, got {str(value)[:20]!r}")
    return value


def _visibility(key, value):
    if not isinstance(value, dict):
        raise _Bad(f"meta.{key}: expected a mapping")
    if value.get("type") not in ("quadratic", "harmonic"):
        raise _Bad(f"meta.{key}.type: a field's visibility is 'quadratic' or 'harmonic', "
                   f"got {str(value.get('type'))[:20]!r}")  # fmt: skip
    try:
        vis = visibility_from_dict(value)
        params = np.asarray(vis.query_params(), dtype=np.float64)
        n_basis, degree = int(vis.n_basis), int(vis.degree)
    except (KeyError, TypeError, ValueError) as exc:
        raise _Bad(f"meta.{key}: not a valid visibility model ({type(exc).__name__}: {str(exc)[:120]})") from None
    if not np.all(np.isfinite(params)) or n_basis < 1 or degree < 0:
        raise _Bad(f"meta.{key}: the model's parameters are not finite")
    return vis


def _perturbation(key, value):
    from .metrics import PERTURBATIONS

    if value not in PERTURBATIONS:
        raise _Bad(f"meta.{key}: expected one of {list(PERTURBATIONS)}, got {str(value)[:20]!r}")
    return value


def _bool(key, value):
    if not isinstance(value, bool):
        raise _Bad(f"meta.{key}: expected true or false, got {type(value).__name__}")
    return value


def _max_range(key, value):
    if value is None:
        return None
    return _float(key, value, lo=0.0, lo_open=True)


def _checksum(key, value):
    if not isinstance(value, dict) or set(value) != {"algorithm", "arrays"}:
        raise _Bad(f"meta.{key}: expected {{'algorithm', 'arrays'}}")
    if value["algorithm"] != CHECKSUM_ALGORITHM:
        raise _Bad(f"meta.{key}.algorithm: expected {CHECKSUM_ALGORITHM!r}")
    digest = value["arrays"]
    if not isinstance(digest, str) or len(digest) != 64 or any(c not in "0123456789abcdef" for c in digest):
        raise _Bad(f"meta.{key}.arrays: expected a SHA-256 hex digest")
    return value


#: Required metadata keys -> validator ``(key, value) -> normalized value``.
META_KEYS = {
    "format": _str,
    "version": lambda k, v: _int(k, v, lo=1),
    "lower": _lower,
    "voxel_size": lambda k, v: _float(k, v, lo=0.0, lo_open=True),
    "shape": _shape,
    "kernel": _kernel,
    "visibility": _visibility,
    "sigma": lambda k, v: _float(k, v, lo=0.0, lo_open=True),
    "min_range": lambda k, v: _float(k, v, lo=0.0),
    "max_range": _max_range,
}

#: Optional metadata keys -> (validator, default when absent).
OPTIONAL_META_KEYS = {
    "checksum": (_checksum, None),
    # required from format v2 on (a v1 file predates it and holds the global form)
    "perturbation": (_perturbation, None),
    # whether the kernels count only the landmarks visible from each voxel centre (ray casting);
    # files written before it existed were built without occlusion
    "occlusion": (_bool, False),
    # whether each landmark counts only within its matchable window (field.windows); files
    # written before it existed were built without windows
    "matchable": (_bool, False),
}

#: The first format version that records ``perturbation``.
PERTURBATION_SINCE_VERSION = 2


def _check_meta(meta, expected_format, expected_versions, max_voxels=MAX_FIELD_VOXELS):
    if not isinstance(meta, dict):
        raise _Bad("meta: expected a JSON object")
    if meta.get("format") != expected_format:
        raise _Bad(f"is not a saved InformationField (meta.format is not {expected_format!r})")
    version = meta.get("version")
    if isinstance(version, bool) or version not in expected_versions:
        shown = version if isinstance(version, int) else type(version).__name__
        raise _Bad(f"has format version {shown}, expected {' or '.join(map(str, expected_versions))}")
    if (version >= PERTURBATION_SINCE_VERSION) != ("perturbation" in meta):
        raise _Bad(f"meta.perturbation: {'missing' if version >= PERTURBATION_SINCE_VERSION else 'unexpected'} "
                   f"in a v{version} file")
    unknown = sorted(str(k)[:40] for k in meta if k not in META_KEYS and k not in OPTIONAL_META_KEYS)
    if unknown:
        raise _Bad(f"meta: unknown key(s) {unknown}")
    out = {}
    for key, check in META_KEYS.items():
        if key not in meta:
            raise _Bad(f"meta.{key}: missing")
        out[key] = _shape(key, meta[key], max_voxels) if key == "shape" else check(key, meta[key])
    for key, (check, default) in OPTIONAL_META_KEYS.items():
        out[key] = check(key, meta[key]) if key in meta else default
    if out["max_range"] is not None and not out["max_range"] > out["min_range"]:
        raise _Bad(f"meta.max_range: must exceed meta.min_range={out['min_range']}, got {out['max_range']}")
    upper = np.asarray(out["lower"]) + np.asarray(out["shape"]) * out["voxel_size"]
    if not np.all(np.isfinite(upper)):
        raise _Bad("meta: lower + shape * voxel_size is not finite")
    return out


# ----------------------------------------------------------------------------- arrays
def arrays_checksum(arrays):
    """SHA-256 hex digest of ``{name: array}`` (dtype, shape and C-order bytes of each, by name)."""
    h = hashlib.sha256()
    for name in _CHECKSUMMED:
        a = arrays.get(name)
        if a is None:
            continue
        a = np.ascontiguousarray(a)
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(memoryview(a).cast("B"))
    return h.hexdigest()


def _member_header(zf, name):
    """``(shape, fortran_order, dtype)`` of the ``.npy`` member ``name``, reading only its header."""
    try:
        with zf.open(name + ".npy") as fh:
            major, _ = np.lib.format.read_magic(fh)
            if major == 1:
                return np.lib.format.read_array_header_1_0(fh)
            if major in (2, 3):
                return np.lib.format.read_array_header_2_0(fh)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, tokenize.TokenError, SyntaxError) as exc:
        # numpy tokenizes the header's dict: a mangled header raises tokenize's own TokenError
        raise _Bad(f"{name}: not a valid .npy array ({type(exc).__name__})") from None
    raise _Bad(f"{name}: unsupported .npy version {major}")


def _read_member(npz, name):
    try:
        return npz[name]
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, tokenize.TokenError, SyntaxError) as exc:
        raise _Bad(f"{name}: truncated or corrupt ({type(exc).__name__})") from None


def _check_array_header(name, header, shape, dtypes):
    got_shape, fortran, dtype = header
    if tuple(got_shape) != tuple(shape):
        raise _Bad(f"{name}: shape {tuple(got_shape)} does not match the metadata (expected {tuple(shape)})")
    if dtype not in dtypes:
        raise _Bad(f"{name}: dtype {dtype} (expected {' or '.join(str(d) for d in dtypes)})")
    if fortran and len(shape) > 1:
        raise _Bad(f"{name}: Fortran order (expected C order)")


def read_field_file(path, expected_format, expected_versions):
    """Read and validate a field file.

    Parameters
    ----------
    path : str or os.PathLike
    expected_format : str; expected_versions : tuple of int (the format versions the reader takes)

    Returns
    -------
    dict with the validated ``meta`` (values normalized; ``visibility`` the model object),
    ``data``, ``landmarks`` (float64) and ``normals`` (float64 or None).

    Raises
    ------
    ValueError
        ``"path: field file PATH: what is wrong"``; FileNotFoundError if ``path`` does not exist.
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(f"path: field file {path}: not found")
    try:
        return _read(path, expected_format, tuple(expected_versions))
    except _Bad as exc:
        raise ValueError(f"path: field file {path}: {exc}") from None
    except MemoryError:
        raise ValueError(f"path: field file {path}: not enough memory to read it") from None


def _read(path, expected_format, expected_versions):
    try:  # a FIFO or a device (also behind a symlink) is refused by stat before it is opened
        fh, _ = open_regular(path, "field file")
    except ValueError as exc:
        raise _Bad(str(exc).split(": ", 1)[-1]) from None
    with fh:  # every read below goes through this one descriptor, checked by fstat
        return _read_open(fh, expected_format, expected_versions)


def _read_open(fh, expected_format, expected_versions):
    try:
        zf = zipfile.ZipFile(fh)
    except (OSError, zipfile.BadZipFile, ValueError) as exc:
        raise _Bad(f"is not a saved InformationField (not an .npz archive: {type(exc).__name__})") from None
    with zf:
        names = zf.namelist()
        members = {n[:-4] for n in names if n.endswith(".npy")}
        extra = sorted(n[:40] for n in names if not n.endswith(".npy") or n[:-4] not in ARRAY_MEMBERS)
        if extra or len(set(names)) != len(names):
            raise _Bad(f"unexpected archive members {extra}" if extra else "duplicate archive members")
        for name, required in ARRAY_MEMBERS.items():
            if required and name not in members:
                raise _Bad(f"is not a saved InformationField (missing array {name!r})")
        # sizes as stored (a compressed member could claim little and inflate a lot)
        for info in zf.infolist():
            if info.file_size > MAX_FIELD_BYTES + MAX_FIELD_META_BYTES:
                raise _Bad(f"{info.filename[:40]}: {info.file_size} bytes, more than the limit {MAX_FIELD_BYTES}")
        meta_header = _member_header(zf, "meta")
        if meta_header[0] != () or meta_header[2].kind != "U" or meta_header[2].itemsize > MAX_FIELD_META_BYTES:
            raise _Bad("meta: expected a JSON string of at most "
                       f"{MAX_FIELD_META_BYTES // 4} characters")  # fmt: skip
        headers = {n: _member_header(zf, n) for n in ("data", "landmarks", "normals") if n in members}
    fh.seek(0)
    with np.load(fh, allow_pickle=False) as npz:
        try:
            meta_raw = json.loads(str(_read_member(npz, "meta")))
        except json.JSONDecodeError as exc:
            raise _Bad(f"meta: not valid JSON (position {exc.pos})") from None
        except RecursionError:
            raise _Bad("meta: nested too deeply to be a field's metadata") from None
        meta = _check_meta(meta_raw, expected_format, expected_versions)
        vis = meta["visibility"]
        n_voxels = math.prod(meta["shape"])
        K = int(vis.n_basis)
        data_shape = (n_voxels, K, 21) if meta["kernel"] == "info" else (n_voxels, K)
        float_types = (np.dtype("<f8"), np.dtype("<f4"))
        _check_array_header("data", headers["data"], data_shape, float_types)
        nbytes = math.prod(data_shape) * headers["data"][2].itemsize
        if nbytes > MAX_FIELD_BYTES:
            raise _Bad(f"data: {nbytes} bytes, more than the limit {MAX_FIELD_BYTES} (field.limits.MAX_FIELD_BYTES)")
        lm_shape = tuple(headers["landmarks"][0])
        if len(lm_shape) != 2 or lm_shape[1] != 3:
            raise _Bad(f"landmarks: expected shape (M, 3), got {lm_shape}")
        _check_array_header("landmarks", headers["landmarks"], lm_shape, (np.dtype("<f8"),))
        if "normals" in headers:
            _check_array_header("normals", headers["normals"], lm_shape, (np.dtype("<f8"),))
        data = _read_member(npz, "data")
        landmarks = _read_member(npz, "landmarks")
        normals = _read_member(npz, "normals") if "normals" in headers else None
    arrays = {"data": data, "landmarks": landmarks, "normals": normals}
    for name, a in arrays.items():  # np.load can hand back a short array from a truncated member
        if a is not None and tuple(a.shape) != tuple(headers[name][0]):
            raise _Bad(f"{name}: truncated (shape {a.shape}, header says {tuple(headers[name][0])})")
    if meta["checksum"] is not None:
        if arrays_checksum(arrays) != meta["checksum"]["arrays"]:
            raise _Bad("checksum mismatch: the arrays were changed or damaged after saving")
    for name, a in arrays.items():
        if a is not None and not np.isfinite(a).all():
            raise _Bad(f"{name}: holds non-finite values")
    if normals is not None and normals.size:
        norm = np.linalg.norm(normals, axis=1)
        if np.any(np.abs(norm - 1.0) > NORMAL_TOL):
            raise _Bad("normals: not unit vectors")
    return {"meta": meta, "data": np.ascontiguousarray(data), "landmarks": np.ascontiguousarray(landmarks),
            "normals": None if normals is None else np.ascontiguousarray(normals)}  # fmt: skip
