# reason: one concept (the tiled field: store layout, Dask build, block cache, queries) whose parts share the store format; split when a second store backend arrives.
"""Tiled fields: a voxel grid cut into fixed blocks, stored in a chunked zarr store, built on Dask.

A map bigger than one machine's memory (a campus at 0.25 m voxels: 1.3 billion voxels) is cut
into blocks of ``block_voxels`` voxels per axis. Each block's kernels are computed by the same
numba kernels as :meth:`field.InformationField.build` on the block's own voxel centres, with the
landmarks that can reach it, visited in the dense build's order: the stored numbers are the
dense field's, bit for bit (tested for every kernel, both visibility families, back-face
culling and add/remove). One block is one zarr chunk; blocks no landmark reaches are not
stored and read as zeros.

Store layout (a zarr group, a directory)::

    map.zarr/
      zarr.json              group; attributes["fisher_tiled_field"] = the metadata below
      kernels/               (nx, ny, nz, K) or (nx, ny, nz, K, 21), chunks = one block
      landmarks/             (M, 3) float64
      normals/               (M, 3) float64 (only with back-face culling)

The metadata records the grid, kernel, visibility, ranges, dtype, block size, a SHA-256 per
stored block (``blocks``; a block not listed is empty), one over the landmarks, the world-side
inputs it was built from (``inputs``: landmark count and hash, bounds, voxel size, kernel,
visibility, sigma, ranges, perturbation, occlusion; hashed in ``inputs_sha256``), ``occlusion``
(built with an occluder: each voxel counts only the landmarks visible from its centre; a store
written before the key existed reads as without), a SHA-256 of each array's
metadata document (``arrays``: shape, chunks, codecs, fill value, chunk keys) and ``complete``,
all under one checksum (``meta_sha256``, over the canonical JSON of every other key) that
:func:`open_tiled` verifies first: any edit of a ``zarr.json`` is refused. Every metadata
document is read through :mod:`field.safe_io` (a regular file within
:data:`field.limits.MAX_TILED_META_BYTES`), and every file of the store is ``stat``-ed before
zarr reads any (a FIFO, a device, a symlink to one, or a chunk larger than a block plus slack is
refused, naming the file); a block's chunk file is checked again before it is read. Planning on
a store (``field.path``, :func:`scenes.world.tiled_field_of`) compares its ``inputs`` with the
scenario's (:meth:`TiledField.input_differences`).

A build writes ``map.zarr.tmp`` and renames it onto ``map.zarr`` only after every block was
written and ``complete`` set, so a half-written store is never taken for a whole one; an
incremental update clears ``complete`` first and sets it last. :func:`open_tiled` refuses a
store that is not a field, incomplete, edited, or whose chunks do not match their checksums
(read lazily: a block is verified when it is first read).

Queries (:meth:`TiledField.metric`, ``information``, ``gradient``) are answered from a block
cache: the resident blocks in one pool array, LRU by bytes within ``cache_bytes``
(:class:`_BlockPool`, counters in :attr:`TiledField.cache_stats`). A batch first marks the blocks
its poses read (:func:`field._k_tiled.pose_blocks`), Python reads only the missing ones (read,
verify, copy into a slot, evicting the least recently used), then one numba kernel answers every
pose of the batch (:mod:`field._k_tiled`). A batch reading more blocks than the cache holds is
answered in pieces of whole blocks. Each pose's voxels and trilinear weights are computed from
the global grid, with the dense kernels' arithmetic: the answers are the dense field's, from the
same voxels and weights, equal to the last bits (the kernels are compiled with fast-math
reassociation, so the last bit of a sum depends on the compiled loop: the dense field's own
serial and parallel builds differ there too). ``best_view`` answers each block's poses from a
dense sub-field over the block plus a one-voxel halo, assembled from the cache (equal to
rounding: the sub-field's corner ``lower + i0 * voxel_size`` is another origin).

``dask``, ``distributed`` and ``zarr`` (the ``scale`` extra) are imported only here, when used.
Written against zarr 3 (``zarr.open_group``, ``create_array``); zarr 2 (>= 2.16) works through
its ``create_dataset``.
"""

from __future__ import annotations

import collections
import errno
import hashlib
import json
import logging
import math
import os
import shutil
import time

import numpy as np

from . import _k_tiled as kt
from . import kernels
from ._k_build import NO_MASK
from .field import InformationField, landmark_buckets
from .fileio import _check_meta
from .limits import (
    INFO_NUMBERS,
    MAX_TILED_META_BYTES,
    MAX_TILED_VOXELS,
    MIN_TILED_CACHE_BLOCKS,
    TILED_CHUNK_SLACK_BYTES,
    check_field_size,
    format_bytes,
)
from .metrics import DEFAULT_PERTURBATION, SCALAR_KERNELS
from .pair_blocks import masked_blocks
from .safe_io import check_regular_file, read_bounded
from .tolerances import LANDMARK_MATCH_TOL
from .validation import (
    apply_outside_policy,
    as_normals,
    as_points,
    as_poses,
    check_outside_policy,
)
from .visibility import BASIS_QUADRATIC

__all__ = ["TiledField", "TiledFieldError", "build_tiled", "open_tiled", "field_inputs", "describe_input",
           "DEFAULT_BLOCK_VOXELS", "DEFAULT_CACHE_BYTES", "SCALE_EXTRA_HINT"]

log = logging.getLogger(__name__)

FORMAT = "fisher-tiled-field"
#: 2: the whole metadata under one checksum (``meta_sha256``), the arrays' metadata documents'
#: digests (``arrays``) and the build inputs (``inputs``); version 1 stores are refused (rebuild).
VERSION = 2
ATTR = "fisher_tiled_field"
#: The metadata key holding the SHA-256 of the canonical JSON of all the other metadata keys.
CHECKSUM_KEY = "meta_sha256"
#: Voxels per block edge (a block of a float32 trace field: 32^3 x 10 x 4 B = 1.3 MB).
DEFAULT_BLOCK_VOXELS = 32
#: Default memory budget of a tiled field's block cache (bytes): raw blocks plus the haloed
#: sub-fields built from them. ``FISHER_TILED_CACHE_BYTES`` (environment) changes it.
DEFAULT_CACHE_BYTES = int(float(os.environ.get("FISHER_TILED_CACHE_BYTES", 512 * 2**20)))
#: Seconds to wait for a Dask scheduler given by address.
SCHEDULER_TIMEOUT_S = 10.0
#: The build's progress lines (logger :data:`PROGRESS_LOGGER`, INFO): at most one per this many
#: seconds, and one when the last block is done.
PROGRESS_INTERVAL_S = 2.0
PROGRESS_LOGGER = __name__ + ".progress"
SCALE_EXTRA_HINT = "install the scale extra: pip install 'fisher-field-planner[scale]' (dask[distributed], zarr)"


class TiledFieldError(ValueError):
    """A store that is not a (whole, untampered) tiled field, or a build that could not finish."""


def _zarr():
    try:
        import zarr
    except ImportError as exc:  # pragma: no cover - the extra is installed in tests
        raise ImportError(f"tiled fields need zarr: {SCALE_EXTRA_HINT}") from exc
    return zarr


def _zarr_major():
    return int(_zarr().__version__.split(".")[0])


# ------------------------------------------------------------------------------------------------
# the grid, the blocks and the landmark buckets
# ------------------------------------------------------------------------------------------------


def _block_dims(block_voxels):
    if np.isscalar(block_voxels):
        b = (block_voxels,) * 3
    else:
        b = tuple(block_voxels)
    if len(b) != 3 or not all(isinstance(x, int | np.integer) and not isinstance(x, bool) and 1 <= x <= 1024
                              for x in b):  # fmt: skip
        raise ValueError(f"block_voxels: an int or 3 ints in [1, 1024], got {block_voxels!r}")
    return tuple(int(x) for x in b)


def _axis_centers(lower, voxel_size, a, i0, i1):
    """Voxel centres along axis ``a``, computed exactly as ``InformationField.voxel_centers`` does."""
    return lower[a] + (np.arange(i0, i1) + 0.5) * voxel_size


def _block_centers(lower, voxel_size, lo_idx, hi_idx):
    axes = [_axis_centers(lower, voxel_size, a, lo_idx[a], hi_idx[a]) for a in range(3)]
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    return np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)


class _Buckets:
    """The landmarks bucketed exactly as the dense build buckets them (:func:`landmark_buckets`).

    A block's voxels visit only buckets near the block; :meth:`subset` gives the landmarks of
    those buckets, in the global (sorted) order, with the global bucket grid (origin, cell,
    dims, reach): each voxel then visits the same buckets, holding the same landmarks in the
    same order, as in the dense build, so the float64 sums are the same, bit for bit.
    """

    def __init__(self, points, max_range, normals):
        self.lm, self.pp, (self.bstart, self.dims, self.origin, self.cell, self.reach), self.nrm = landmark_buckets(
            points, max_range, normals)
        self.cull = normals is not None
        self.counts = np.diff(self.bstart)
        self.finite = math.isfinite(self.cell)

    def _coord(self, x, a):
        g = (x - self.origin[a]) / self.cell
        return int(math.floor(min(max(g, -1e9), 1e9)))

    def bucket_box(self, cmin, cmax):
        """Inclusive bucket-index box the voxel centres in ``[cmin, cmax]`` can visit (margin 1)."""
        if not self.finite:
            return np.zeros(3, dtype=np.int64), np.zeros(3, dtype=np.int64)
        lo = np.array([self._coord(cmin[a], a) - self.reach - 1 for a in range(3)])
        hi = np.array([self._coord(cmax[a], a) + self.reach + 1 for a in range(3)])
        return np.maximum(lo, 0), np.minimum(hi, self.dims - 1)

    def bucket_ids(self, cmin, cmax):
        lo, hi = self.bucket_box(cmin, cmax)
        if np.any(hi < lo):
            return np.zeros(0, dtype=np.int64)
        ix, iy, iz = (np.arange(lo[a], hi[a] + 1) for a in range(3))
        ids = ((ix[:, None, None] * self.dims[1] + iy[None, :, None]) * self.dims[2] + iz[None, None, :]).ravel()
        return ids[self.counts[ids] > 0]

    def subset(self, ids):
        """The payload a task gets for the buckets ``ids`` (sorted, non-empty)."""
        ids = np.sort(np.asarray(ids, dtype=np.int64))
        lens = self.counts[ids]
        starts = self.bstart[ids]
        total = int(lens.sum())
        offsets = np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.int64)
        idx = np.repeat(starts - offsets, lens) + np.arange(total, dtype=np.int64)
        return {
            "ids": ids, "lens": lens.astype(np.int64), "lm": np.ascontiguousarray(self.lm[:, idx]),
            "pp": np.ascontiguousarray(self.pp[idx]), "nrm": np.ascontiguousarray(self.nrm[:, idx]),
            "dims": self.dims, "origin": self.origin, "cell": self.cell, "reach": self.reach, "cull": self.cull,
        }  # fmt: skip


def _payload_buckets(payload):
    """``(lm, pp, buckets tuple, nrm, cull)`` from a task payload: the global bucket grid, with only
    the payload's buckets non-empty."""
    dims = payload["dims"]
    counts = np.zeros(int(np.prod(dims)), dtype=np.int64)
    counts[payload["ids"]] = payload["lens"]
    bstart = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    buckets = (bstart, np.asarray(dims, dtype=np.int64), np.asarray(payload["origin"], dtype=np.float64),
               float(payload["cell"]), int(payload["reach"]))  # fmt: skip
    return payload["lm"], payload["pp"], buckets, payload["nrm"], bool(payload["cull"])


def _accumulate(spec, data, centers, lm, pp, buckets, nrm, cull, sign, mask=NO_MASK):
    """``InformationField._accumulate`` on already bucketed landmarks (same kernels, same arguments;
    ``mask``: the kernels' ``(run_start, runs, masked)`` of an occluded build)."""
    sigma = float(spec["sigma"])
    inv_s2 = 1.0 / (sigma * sigma)
    rmin2 = float(spec["min_range"]) ** 2
    rmax2 = math.inf if spec["max_range"] is None else float(spec["max_range"]) ** 2
    args = (*buckets, nrm, cull, *mask)
    kind, degree, kernel = spec["kind"], spec["degree"], spec["kernel"]
    centred = spec["perturbation"] == "centred"
    if kernel in SCALAR_KERNELS:
        if kernel == "position_trace":
            wkind = kernels.TRACE_POSITION
        else:
            wkind = kernels.TRACE_CENTRED if centred else kernels.TRACE_GLOBAL
        if kind == BASIS_QUADRATIC:
            kernels.accumulate_trace_quadratic(data, centers, lm, pp, sign, inv_s2, wkind, rmin2, rmax2, *args)
        else:
            kernels.accumulate_trace_generic(data, centers, lm, pp, sign, inv_s2, wkind, rmin2, rmax2, kind, degree,
                                             *args)  # fmt: skip
    elif kind == BASIS_QUADRATIC:
        kernels.accumulate_info_quadratic(data, centers, lm, sign, inv_s2, centred, rmin2, rmax2, *args)
    else:
        kernels.accumulate_info(data, centers, lm, sign, inv_s2, centred, rmin2, rmax2, kind, degree, *args)


def _accumulate_occluded(spec, data, centers, lm, pp, buckets, nrm, cull, sign, occluder):
    """:func:`_accumulate` with the landmarks ``occluder`` hides from a voxel's centre left out, as
    ``InformationField._accumulate_occluded`` does it (the same sub-blocks of at most
    :data:`field.limits.OCCLUSION_BLOCK_PAIRS` candidate pairs, so a block's memory stays bounded;
    the same pairs, rays and masked sums: the dense occluded build's numbers, bit for bit)."""
    rmin2 = float(spec["min_range"]) ** 2
    rmax2 = math.inf if spec["max_range"] is None else float(spec["max_range"]) ** 2
    for b0, b1, c, masks in masked_blocks(centers, lm, rmin2, rmax2, buckets, nrm, cull, occluder):
        _accumulate(spec, data[b0:b1], c, lm, pp, buckets, nrm, cull, sign, (*masks, True))


def _spec(meta):
    """The small dict a worker needs to compute blocks (picklable, no numpy objects)."""
    vis = _visibility(meta["visibility"])
    return {
        "lower": list(meta["lower"]), "voxel_size": meta["voxel_size"], "shape": list(meta["shape"]),
        "kernel": meta["kernel"], "sigma": meta["sigma"], "min_range": meta["min_range"],
        "max_range": meta["max_range"], "perturbation": meta["perturbation"], "dtype": meta["dtype"],
        "block_voxels": list(meta["block_voxels"]), "kind": int(vis.basis_kind), "degree": int(vis.degree),
        "n_basis": int(vis.n_basis),
    }  # fmt: skip


def _visibility(value):
    if isinstance(value, dict):
        from .visibility import visibility_from_dict

        return visibility_from_dict(value)
    return value


def _block_range(spec, b):
    bv = spec["block_voxels"]
    lo = [b[a] * bv[a] for a in range(3)]
    hi = [min(lo[a] + bv[a], spec["shape"][a]) for a in range(3)]
    return lo, hi


def _block_key(b):
    return f"{b[0]}.{b[1]}.{b[2]}"


def _parse_key(key):
    return tuple(int(x) for x in key.split("."))


def _tail_shape(spec):
    return (spec["n_basis"],) if spec["kernel"] in SCALAR_KERNELS else (spec["n_basis"], INFO_NUMBERS)


def block_checksum(block):
    """SHA-256 hex digest of a block's dtype, shape and C-order bytes."""
    a = np.ascontiguousarray(block)
    h = hashlib.sha256(f"{a.dtype.str}|{a.shape}|".encode())
    h.update(memoryview(a).cast("B"))
    return h.hexdigest()


def _compute_block(spec, b, payload, base=None, sign=1.0, occluder=None):
    """The kernels of block ``b`` as ``(bx, by, bz, K[, 21])`` in the field's dtype.

    ``base`` (the stored block, or None for zeros) is accumulated into in float64 and cast, as
    ``InformationField`` does for ``build`` / ``add_landmarks`` / ``remove_landmarks``;
    ``occluder``: the line of sight of an occluded build (:func:`_accumulate_occluded`).
    """
    lo, hi = _block_range(spec, b)
    centers = _block_centers(np.asarray(spec["lower"], dtype=np.float64), float(spec["voxel_size"]), lo, hi)
    dims = tuple(hi[a] - lo[a] for a in range(3))
    tail = _tail_shape(spec)
    if base is None:
        data = np.zeros((centers.shape[0], *tail), dtype=np.float64)
    else:
        data = np.ascontiguousarray(base, dtype=np.float64).reshape(centers.shape[0], *tail).copy()
    lm, pp, buckets, nrm, cull = _payload_buckets(payload)
    if lm.shape[1] > 0 and occluder is not None:
        _accumulate_occluded(spec, data, centers, lm, pp, buckets, nrm, cull, sign, occluder)
    elif lm.shape[1] > 0:
        _accumulate(spec, data, centers, lm, pp, buckets, nrm, cull, sign)
    return data.astype(np.dtype(spec["dtype"]), copy=False).reshape(*dims, *tail)


def _open_kernels(path, mode):
    zarr = _zarr()
    return zarr.open_array(store=os.path.join(path, "kernels"), mode=mode) if _zarr_major() >= 3 else \
        zarr.open_array(os.path.join(path, "kernels"), mode=mode)  # fmt: skip


def _write_block(arr, spec, b, block):
    """Write one block into its chunk (a hook: tests make it fail like a full disk)."""
    lo, hi = _block_range(spec, b)
    arr[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] = block


def _peak_rss_bytes():
    try:
        import resource

        return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024
    except Exception:  # pragma: no cover
        return 0


def _build_task(path, spec, blocks, payload, numba_threads=None, occluder=None):
    """One Dask task: compute ``blocks`` from ``payload`` (with ``occluder``'s line of sight, if
    given) and write them into the store at ``path``.

    Returns ``{"blocks": {key: sha256 or None (empty)}, "seconds", "peak_rss"}`` (small: the
    kernels never travel back to the client).
    """
    if numba_threads:
        import numba

        numba.set_num_threads(max(1, min(int(numba_threads), numba.config.NUMBA_NUM_THREADS)))
    t0 = time.perf_counter()
    arr = _open_kernels(path, "r+")
    out = {}
    for b in blocks:
        block = _compute_block(spec, tuple(b), payload, occluder=occluder)
        if block.any():
            _write_block(arr, spec, tuple(b), block)
            out[_block_key(b)] = block_checksum(block)
        else:
            out[_block_key(b)] = None
    return {"blocks": out, "seconds": time.perf_counter() - t0, "peak_rss": _peak_rss_bytes(), "pid": os.getpid()}


# ------------------------------------------------------------------------------------------------
# Dask
# ------------------------------------------------------------------------------------------------


class _Inline:
    """Runs the tasks in this process, in order (``client="inline"``): no Dask needed."""

    def run(self, fn, tasks, progress):
        """``fn(*args)`` of each task, in order; ``progress(i)`` (if given) after task ``i``."""
        results = []
        for i, args in enumerate(tasks):
            results.append(fn(*args))
            if progress:
                progress(i)
        return results

    def close(self):
        pass


class _Dask:
    def __init__(self, client, own):
        self.client = client
        self.own = own

    def run(self, fn, tasks, progress):
        from distributed import as_completed

        futures = [self.client.submit(fn, *args, pure=False, key=f"fisher-block-{i}-{os.getpid()}-{time.time_ns()}")
                   for i, args in enumerate(tasks)]  # fmt: skip
        results = [None] * len(futures)
        index = {f.key: i for i, f in enumerate(futures)}
        done = 0
        try:
            for fut in as_completed(futures):
                results[index[fut.key]] = fut.result()
                done += 1
                if progress:
                    progress(index[fut.key])
        except BaseException:
            for f in futures:
                f.cancel()
            raise
        return results

    def close(self):
        if self.own:
            cluster = self.client.cluster
            self.client.close()
            if cluster is not None:
                cluster.close()


class _BlockProgress:
    """Progress lines of a build, counted in blocks (logger :data:`PROGRESS_LOGGER`, INFO):
    ``blocks 120 of 325 (37 %), 12.3 s, about 21 s left``, at most every
    :data:`PROGRESS_INTERVAL_S` and when the last block is done. Called with the index of a
    finished task; ``sizes[i]`` is that task's block count. The estimate of the time left is the
    mean time per block so far times the blocks left."""

    def __init__(self, sizes, interval=PROGRESS_INTERVAL_S):
        self.sizes = [int(n) for n in sizes]
        self.total = sum(self.sizes)
        self.done = 0
        self.interval = float(interval)
        self.t0 = time.perf_counter()
        self.last = -math.inf
        self.log = logging.getLogger(PROGRESS_LOGGER)

    def __call__(self, task):
        self.done += self.sizes[task]
        now = time.perf_counter() - self.t0
        if self.done < self.total and now - self.last < self.interval:
            return
        self.last = now
        left = now * (self.total - self.done) / max(self.done, 1)
        eta = "done" if self.done >= self.total else f"about {_seconds_text(left)} left"
        self.log.info("blocks %d of %d (%.0f %%), %.1f s, %s", self.done, self.total,
                      100.0 * self.done / max(self.total, 1), now, eta)  # fmt: skip


def _seconds_text(s):
    """Seconds for people: ``45 s``, ``3 min 20 s``, ``2 h 05 min``."""
    s = max(0.0, float(s))
    if s < 90:
        return f"{s:.0f} s"
    if s < 3600:
        return f"{int(s // 60)} min {int(s % 60):02d} s"
    return f"{int(s // 3600)} h {int(s % 3600 // 60):02d} min"


def _quiet_dask(spawn=False):
    """Dask's loggers at WARNING unless this module logs at INFO (the CLI's ``-v``): its INFO lines
    (cluster and worker start, ...) stay out of a normal run's output. With ``spawn`` (a local
    cluster is about to start its worker processes, which read ``DASK_LOGGING__DISTRIBUTED`` from
    their environment) the variable is set too; returns what :func:`_restore_env` puts back."""
    if log.isEnabledFor(logging.INFO):
        return {}
    for name in ("distributed", "bokeh", "tornado"):
        logger = logging.getLogger(name)
        if logger.getEffectiveLevel() < logging.WARNING:
            logger.setLevel(logging.WARNING)
    if not spawn:
        return {}
    saved = {"DASK_LOGGING__DISTRIBUTED": os.environ.get("DASK_LOGGING__DISTRIBUTED")}
    os.environ["DASK_LOGGING__DISTRIBUTED"] = "warning"
    return saved


def _restore_env(saved):
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


def _recv_exact(sock, n, deadline):
    buf = bytearray()
    while len(buf) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError("no complete handshake")
        sock.settimeout(left)
        part = sock.recv(min(n - len(buf), 1 << 16))
        if not part:
            raise ConnectionError("the connection was closed during the handshake")
        buf += part
    return bytes(buf)


def _probe_scheduler(address, timeout, key):
    """Refuse, within ``timeout`` s, a ``tcp://`` address that is not a Dask scheduler.

    A Dask comm listener sends its handshake first: an 8-byte length, then the frame count and
    the frames' lengths (``distributed.comm.tcp``). An HTTP server (a dashboard port) sends
    nothing, or answers text whose first bytes read as an absurd length: both are refused here,
    before ``distributed.Client`` would wait on or try to allocate them. Other schemes (tls, ws,
    ucx) are left to ``distributed``'s own timeout.
    """
    import socket
    import struct

    scheme, sep, rest = address.partition("://")
    if not sep:
        scheme, rest = "tcp", address
    if scheme != "tcp":
        return
    host, _, port_text = rest.rstrip("/").rpartition(":")
    host = host.strip("[]")
    try:
        port = int(port_text)
        if not (host and 0 < port < 65536):
            raise ValueError
    except ValueError:
        raise ValueError(f"{key}: a Dask scheduler address tcp://host:port, got {address!r}") from None
    deadline = time.monotonic() + timeout
    not_dask = f"{key}: {address!r} is not a Dask scheduler"
    try:
        with socket.create_connection((host, port), timeout=timeout) as sock:
            (total,) = struct.unpack("Q", _recv_exact(sock, 8, deadline))
            if not 16 <= total <= 1 << 20:
                raise ConnectionError(f"{not_dask} (its first bytes are no Dask handshake: a length of {total} bytes)")
            body = _recv_exact(sock, total, deadline)
            (nframes,) = struct.unpack_from("Q", body)
            if not 1 <= nframes <= 64 or 8 * (1 + nframes) > total:
                raise ConnectionError(f"{not_dask} (its first bytes are no Dask handshake)")
            lengths = struct.unpack_from(f"{nframes}Q", body, 8)
            if total > 8 * (1 + nframes) + sum(lengths):
                raise ConnectionError(f"{not_dask} (its first bytes are no Dask handshake)")
    except TimeoutError:
        raise ConnectionError(f"{not_dask} (no Dask handshake within {timeout:g} s: a dashboard or another "
                              "HTTP port?)") from None  # fmt: skip
    except ConnectionError as exc:
        if str(exc).startswith(key):
            raise
        raise ConnectionError(f"{key}: cannot reach the Dask scheduler at {address!r} within {timeout:g} s "
                              f"({type(exc).__name__}: {str(exc)[:160]})") from None  # fmt: skip
    except OSError as exc:
        raise ConnectionError(f"{key}: cannot reach the Dask scheduler at {address!r} within {timeout:g} s "
                              f"({type(exc).__name__}: {(exc.strerror or str(exc))[:160]})") from None  # fmt: skip


def _executor(client, n_workers=None, key="client", dashboard=False):
    """``client``: None (a LocalCluster here), ``"inline"`` (this process), a scheduler address
    (``"tcp://host:8786"``) or a ``distributed.Client``; ``key`` names it in errors. ``dashboard``:
    the local cluster starts Dask's dashboard (port 8787, or a free one); its address is logged."""
    if isinstance(client, str) and client == "inline":
        if dashboard:
            raise ValueError(f"dashboard: Dask's dashboard needs a Dask cluster, not {key} 'inline'")
        return _Inline()
    try:
        import distributed
    except ImportError as exc:  # pragma: no cover
        raise ImportError(f"building on Dask needs distributed: {SCALE_EXTRA_HINT}") from exc
    if isinstance(client, distributed.Client):
        return _Dask(client, own=False)
    if client is None:
        n = n_workers or max(1, min(os.cpu_count() or 1, 4))
        saved = _quiet_dask(spawn=True)
        try:
            # no dashboard; the scheduler's HTTP server (health routes, started regardless) on an
            # ephemeral loopback port instead of 8787
            if dashboard:
                cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                                   dashboard_address=":8787")  # fmt: skip
            else:
                cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                                   dashboard_address=None,
                                                   scheduler_kwargs={"dashboard": False,
                                                                     "dashboard_address": "127.0.0.1:0"})  # fmt: skip
            out = _Dask(distributed.Client(cluster), own=True)
            if dashboard:
                logging.getLogger(PROGRESS_LOGGER).info("Dask dashboard: %s", out.client.dashboard_link)
            return out
        finally:
            _restore_env(saved)
    if isinstance(client, str):
        _quiet_dask()
        t0 = time.monotonic()
        _probe_scheduler(client, SCHEDULER_TIMEOUT_S, key)
        left = max(1.0, SCHEDULER_TIMEOUT_S - (time.monotonic() - t0))
        try:
            c = distributed.Client(client, timeout=left)
        except Exception as exc:
            raise ConnectionError(f"{key}: cannot reach the Dask scheduler at {client!r} within "
                                  f"{SCHEDULER_TIMEOUT_S:g} s ({type(exc).__name__}: {str(exc)[:200]})") from None
        return _Dask(c, own=True)
    raise ValueError(f"{key}: None, 'inline', a scheduler address or a distributed.Client, got "
                     f"{type(client).__name__}")  # fmt: skip


# ------------------------------------------------------------------------------------------------
# the store
# ------------------------------------------------------------------------------------------------


def _create_array(group, name, shape, chunks, dtype):
    if _zarr_major() >= 3:
        return group.create_array(name, shape=shape, chunks=chunks, dtype=dtype, fill_value=0.0)
    return group.create_dataset(name, shape=shape, chunks=chunks, dtype=dtype, fill_value=0.0)  # pragma: no cover


def _write_points(group, name, pts):
    pts = np.ascontiguousarray(pts, dtype=np.float64).reshape(-1, 3)
    if name in group:
        del group[name]
    arr = _create_array(group, name, pts.shape, (max(1, min(pts.shape[0], 1 << 20)), 3), "float64")
    if pts.shape[0]:
        arr[...] = pts


def _points_checksum(landmarks, normals):
    h = hashlib.sha256()
    for a in (landmarks, normals):
        if a is not None:
            a = np.ascontiguousarray(a, dtype=np.float64)
            h.update(f"{a.shape}|".encode())
            h.update(memoryview(a).cast("B"))
    return h.hexdigest()


def _canonical(obj):
    """Canonical JSON text of ``obj`` (sorted keys, no spaces, no NaN): what the checksums hash."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _sha256_text(text):
    return hashlib.sha256(text.encode()).hexdigest()


_META_NAMES = ("zarr.json", ".zarray", ".zattrs", ".zgroup")


def _meta_file(path, node=None):
    """The metadata document of the group (``node`` None) or of its array ``node``."""
    base = path if node is None else os.path.join(path, node)
    if _zarr_major() >= 3:
        return os.path.join(base, "zarr.json")
    return os.path.join(base, ".zattrs" if node is None else ".zarray")  # pragma: no cover


def _read_json(file, what):
    """The parsed JSON document ``file`` (a regular file of at most :data:`MAX_TILED_META_BYTES`);
    ``ValueError`` naming ``what`` otherwise."""
    data = read_bounded(file, what, MAX_TILED_META_BYTES)
    try:
        return json.loads(data)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise ValueError(f"{what}: {file} is not valid JSON ({type(exc).__name__}: {str(exc)[:80]})") from None


def _array_nodes(meta):
    return ("kernels", "landmarks", "normals") if meta.get("cull_backfaces") else ("kernels", "landmarks")


def _array_digests(path, meta):
    """``{array: SHA-256 of the canonical JSON of its metadata document}`` (shape, chunks, dtype,
    codecs, fill value, chunk key encoding: an edit of any changes what the chunks read as)."""
    out = {}
    for node in _array_nodes(meta):
        file = _meta_file(path, node)
        out[node] = _sha256_text(_canonical(_read_json(file, f"{path}: the {node} array's metadata")))
    return out


def _meta_digest(meta):
    return _sha256_text(_canonical({k: v for k, v in meta.items() if k != CHECKSUM_KEY}))


def _set_attrs(path, meta):
    """Seal ``meta`` (the arrays' metadata digests, then the checksum over everything) and write it
    as the group's attributes."""
    zarr = _zarr()
    meta.pop(CHECKSUM_KEY, None)
    meta["arrays"] = _array_digests(path, meta)
    sealed = json.loads(json.dumps(meta, allow_nan=False))
    sealed[CHECKSUM_KEY] = _meta_digest(sealed)
    meta[CHECKSUM_KEY] = sealed[CHECKSUM_KEY]
    group = zarr.open_group(path, mode="r+")
    group.attrs[ATTR] = sealed


def _read_meta(path):
    """The store's metadata, read through :func:`field.safe_io.read_bounded` and verified: format,
    version, the checksum over all of it, the arrays' metadata digests, ``complete``."""
    shown = os.fspath(path)
    if not os.path.isdir(shown):
        raise TiledFieldError(f"{shown}: no such tiled field store (a directory written by build_tiled)")
    file = _meta_file(shown)
    if not os.path.lexists(file):
        raise TiledFieldError(f"{shown}: not a tiled field store (no {os.path.basename(file)})")
    try:
        doc = _read_json(file, f"{shown}: the store's metadata")
    except ValueError as exc:
        raise TiledFieldError(f"{shown}: not a tiled field store ({exc})") from None
    attrs = doc.get("attributes") if isinstance(doc, dict) and _zarr_major() >= 3 else doc
    meta = attrs.get(ATTR) if isinstance(attrs, dict) else None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise TiledFieldError(f"{shown}: not a tiled field store (no {ATTR!r} attributes of format {FORMAT!r})")
    if meta.get("version") != VERSION:
        raise TiledFieldError(f"{shown}: tiled field format version {str(meta.get('version'))[:20]!r}, expected "
                              f"{VERSION}; rebuild the store")  # fmt: skip
    try:
        ok = isinstance(meta.get(CHECKSUM_KEY), str) and _meta_digest(meta) == meta[CHECKSUM_KEY]
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise TiledFieldError(f"{shown}: the store's metadata ({file}) does not match its checksum ({CHECKSUM_KEY}): "
                              "edited or corrupt; rebuild the store")  # fmt: skip
    arrays = meta.get("arrays")
    if not isinstance(arrays, dict):
        raise TiledFieldError(f"{shown}: not a valid tiled field store: meta.arrays: missing")
    for node in _array_nodes(meta):
        afile = _meta_file(shown, node)
        try:
            digest = _sha256_text(_canonical(_read_json(afile, f"{shown}: the {node} array's metadata")))
        except ValueError as exc:
            raise TiledFieldError(str(exc)) from None
        if digest != arrays.get(node):
            raise TiledFieldError(f"{shown}: the {node} array's metadata ({afile}) does not match the checksum "
                                  "recorded in the store's metadata: edited or corrupt; rebuild the store")  # fmt: skip
    if meta.get("complete") is not True:
        raise TiledFieldError(f"{shown}: an incomplete tiled field store (a build or update was interrupted); "
                              "rebuild it")  # fmt: skip
    return meta


def _chunk_bound(spec):
    """Largest size (bytes) a kernels chunk file may have: one block uncompressed, plus slack."""
    raw = int(np.prod(spec["block_voxels"])) * int(np.prod(_tail_shape(spec))) * np.dtype(spec["dtype"]).itemsize
    return raw + raw // 64 + TILED_CHUNK_SLACK_BYTES


def _points_chunk_bound(n_landmarks):
    raw = max(1, min(int(n_landmarks), 1 << 20)) * 3 * 8
    return raw + raw // 64 + TILED_CHUNK_SLACK_BYTES


def _check_store_files(path, spec, n_landmarks):
    """Stat every file of the store before zarr reads any (:func:`field.safe_io.check_regular_file`):
    a FIFO, a device (also behind a symlink), a socket or a file over its role's size bound (a
    metadata document, a kernels chunk, a landmarks chunk) is refused, as is a symlink to a folder
    (zarr would read through it). ``ValueError`` naming the file."""
    bounds = {"kernels": _chunk_bound(spec), "landmarks": _points_chunk_bound(n_landmarks),
              "normals": _points_chunk_bound(n_landmarks)}  # fmt: skip
    other = max(bounds.values())
    for root, dirs, files in os.walk(path):
        for d in dirs:
            if os.path.islink(os.path.join(root, d)):
                raise ValueError(f"{path}: store folder {os.path.join(root, d)} is a symbolic link, not a folder")
        top = os.path.relpath(root, path).split(os.sep)[0]
        for f in files:
            bound = MAX_TILED_META_BYTES if f in _META_NAMES else bounds.get(top, other)
            check_regular_file(os.path.join(root, f), f"{path}: store file", bound)


_FIELD_KEYS = ("lower", "voxel_size", "shape", "kernel", "visibility", "sigma", "min_range", "max_range",
               "perturbation")  # fmt: skip


def _validate_meta(path, meta):
    shown = os.fspath(path)
    try:
        sub = {k: meta[k] for k in _FIELD_KEYS if k in meta}
        checked = _check_meta({**sub, "format": "x", "version": 2}, "x", (2,), max_voxels=MAX_TILED_VOXELS)
        bv = _block_dims(tuple(meta.get("block_voxels", ())))
        dtype = meta.get("dtype")
        if dtype not in ("float32", "float64"):
            raise ValueError(f"meta.dtype: float32 or float64, got {str(dtype)[:20]!r}")
        blocks = meta.get("blocks")
        if not isinstance(blocks, dict):
            raise ValueError("meta.blocks: missing")
        nb = [math.ceil(checked["shape"][a] / bv[a]) for a in range(3)]
        for key, digest in blocks.items():
            b = _parse_key(key)
            if len(b) != 3 or not all(0 <= b[a] < nb[a] for a in range(3)):
                raise ValueError(f"meta.blocks: block {key[:30]!r} outside the grid of {nb} blocks")
            if not (isinstance(digest, str) and len(digest) == 64):
                raise ValueError(f"meta.blocks[{key}]: not a SHA-256 digest")
        n = meta.get("n_landmarks")
        if not isinstance(n, int) or isinstance(n, bool) or n < 0:
            raise ValueError("meta.n_landmarks: missing")
        if not isinstance(meta.get("inputs"), dict):
            raise ValueError("meta.inputs: missing")
        if not isinstance(meta.get("occlusion", False), bool):  # stores written before it: without
            raise ValueError(f"meta.occlusion: expected true or false, got {str(meta['occlusion'])[:20]!r}")
    except (ValueError, KeyError, TypeError) as exc:
        raise TiledFieldError(f"{shown}: not a valid tiled field store: {exc}") from None
    checked["block_voxels"] = list(bv)
    checked["dtype"] = dtype
    return checked


# ------------------------------------------------------------------------------------------------
# build
# ------------------------------------------------------------------------------------------------


def _plan_tasks(buckets, spec, block_ids, blocks_per_task):
    """Group the reached blocks into tasks, each with the landmarks of the buckets it needs."""
    lower = np.asarray(spec["lower"], dtype=np.float64)
    vs = float(spec["voxel_size"])
    tasks = []
    for start in range(0, len(block_ids), blocks_per_task):
        group = block_ids[start:start + blocks_per_task]
        ids = []
        for b in group:
            lo, hi = _block_range(spec, b)
            cmin = [_axis_centers(lower, vs, a, lo[a], hi[a])[0] for a in range(3)]
            cmax = [_axis_centers(lower, vs, a, lo[a], hi[a])[-1] for a in range(3)]
            ids.append(buckets.bucket_ids(cmin, cmax))
        ids = np.unique(np.concatenate(ids)) if ids else np.zeros(0, dtype=np.int64)
        tasks.append((group, buckets.subset(ids)))
    return tasks


def _reached_blocks(points, spec):
    """Blocks whose voxel centres some landmark can reach (within ``max_range``): all with no range."""
    bv = spec["block_voxels"]
    shape = spec["shape"]
    nb = [math.ceil(shape[a] / bv[a]) for a in range(3)]
    if spec["max_range"] is None:
        return [(i, j, k) for i in range(nb[0]) for j in range(nb[1]) for k in range(nb[2])]
    lower = np.asarray(spec["lower"], dtype=np.float64)
    vs = float(spec["voxel_size"])
    r = float(spec["max_range"]) * (1 + 1e-9) + 1e-9
    # the voxel-centre span of every block along each axis
    spans = []
    for a in range(3):
        lo = np.arange(nb[a]) * bv[a]
        hi = np.minimum(lo + bv[a], shape[a]) - 1
        spans.append((lower[a] + (lo + 0.5) * vs, lower[a] + (hi + 0.5) * vs))
    reached = set()
    # the block index ranges each landmark's range sphere's bounding box touches, then the exact
    # sphere-box test per candidate block (on small chunks of landmarks)
    first = np.empty((points.shape[0], 3), dtype=np.int64)
    last = np.empty((points.shape[0], 3), dtype=np.int64)
    for a in range(3):
        cmin, cmax = spans[a]
        first[:, a] = np.searchsorted(cmax, points[:, a] - r, side="left")
        last[:, a] = np.searchsorted(cmin, points[:, a] + r, side="right") - 1
    ok = np.all(last >= first, axis=1)
    for p, f, la in zip(points[ok], first[ok], last[ok]):
        ii = np.arange(f[0], la[0] + 1)
        jj = np.arange(f[1], la[1] + 1)
        kk = np.arange(f[2], la[2] + 1)
        gx = np.maximum(np.maximum(spans[0][0][ii] - p[0], p[0] - spans[0][1][ii]), 0.0) ** 2
        gy = np.maximum(np.maximum(spans[1][0][jj] - p[1], p[1] - spans[1][1][jj]), 0.0) ** 2
        gz = np.maximum(np.maximum(spans[2][0][kk] - p[2], p[2] - spans[2][1][kk]), 0.0) ** 2
        d2 = gx[:, None, None] + gy[None, :, None] + gz[None, None, :]
        hit = np.argwhere(d2 <= r * r)
        for h in hit:
            reached.add((int(ii[h[0]]), int(jj[h[1]]), int(kk[h[2]])))
    return sorted(reached)


def _reached_blocks_fast(points, spec):
    """:func:`_reached_blocks` for many landmarks: the landmarks deduplicated to a coarse grid first
    (cells of a quarter range; a cell's landmarks reach at most the blocks its box reaches)."""
    if spec["max_range"] is None or points.shape[0] < 20000:
        return _reached_blocks(points, spec)
    r = float(spec["max_range"])
    cell = r / 4.0
    keys = np.unique(np.floor(points / cell).astype(np.int64), axis=0)
    # the cell's corners are within cell * sqrt(3) of any of its points: grow the range by that
    grown = dict(spec, max_range=r + cell * math.sqrt(3.0))
    return _reached_blocks((keys + 0.5) * cell, grown)


def _inputs(pts, nrm, lo, hi, vs, visibility, kernel, sig, rmin, rmax, perturbation, occlusion=False):
    """The world-side inputs of a build as canonical JSON values (see :func:`field_inputs`)."""
    return json.loads(_canonical({
        "n_landmarks": int(pts.shape[0]), "landmarks_sha256": _points_checksum(pts, nrm), "normals": nrm is not None,
        "lower": np.asarray(lo, dtype=np.float64).tolist(), "upper": np.asarray(hi, dtype=np.float64).tolist(),
        "voxel_size": float(vs), "kernel": kernel, "visibility": visibility.to_dict(), "sigma": float(sig),
        "min_range": float(rmin), "max_range": None if rmax is None or math.isinf(rmax) else float(rmax),
        "perturbation": perturbation, "occlusion": bool(occlusion),
    }))  # fmt: skip


def field_inputs(landmarks, lower, upper, voxel_size, visibility, *, kernel="trace", sigma=1.0, min_range=0.0,
                 max_range=None, normals=None, perturbation=DEFAULT_PERTURBATION, occlusion=False):  # fmt: skip
    """The world-side inputs that determine a tiled field, as :func:`build_tiled` records them in
    the store (``inputs``, hashed in ``inputs_sha256``): the landmark count and a SHA-256 of the
    landmarks (M, 3) and normals, the bounds (m), voxel size (m), kernel, visibility, sigma, ranges
    (m), perturbation and ``occlusion`` (bool: built with an ``occluder``). Same arguments and
    checks as :func:`build_tiled`; compare with :meth:`TiledField.input_differences`."""
    from .field import check_build_args

    if not isinstance(occlusion, bool | np.bool_):
        raise ValueError(f"occlusion: expected true or false, got {occlusion!r}"[:120])
    pts, nrm, lo, hi, vs, sig, rmin, rmax, _, _ = check_build_args(
        landmarks, normals, lower, upper, voxel_size, visibility, kernel, sigma, min_range, max_range, np.float64,
        perturbation,
    )  # fmt: skip
    return _inputs(pts, nrm, lo, hi, vs, visibility, kernel, sig, rmin, rmax, perturbation, bool(occlusion))


#: The inputs :meth:`TiledField.input_differences` compares, in the order it reports them (the
#: bounds are not: a store over a larger box serves any planning box inside it).
_COMPARED_INPUTS = ("n_landmarks", "landmarks_sha256", "normals", "voxel_size", "kernel", "visibility", "sigma",
                    "min_range", "max_range", "perturbation", "occlusion")  # fmt: skip
#: The value of an input a store written before that input existed was built with.
_INPUT_DEFAULTS = {"occlusion": False}


def _same_value(a, b):
    """Equal JSON values, numbers to 1e-12 relative (a visibility fit's last bits may differ between machines)."""
    if isinstance(a, bool) or isinstance(b, bool) or a is None or b is None or isinstance(a, str) or isinstance(b, str):
        return type(a) is type(b) and a == b
    if isinstance(a, int | float) and isinstance(b, int | float):
        return math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-300)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same_value(x, y) for x, y in zip(a, b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same_value(a[k], b[k]) for k in a)
    return False


def describe_input(key, value):
    """A short phrase for an input of :func:`field_inputs` (``"800 landmarks"``, ``"max_range 3.0"``)."""
    if key == "n_landmarks":
        return f"{value} landmarks"
    if key == "landmarks_sha256":
        return f"landmarks at other positions (SHA-256 {str(value)[:12]}...)"
    if key == "normals":
        return "back-face culling (landmark normals)" if value else "no back-face culling"
    if key == "visibility":
        return f"visibility {_canonical(value)[:160]}"
    if key == "occlusion":
        return "occlusion in the build" if value else "no occlusion in the build"
    return f"{key} {value}"


def build_tiled(landmarks, lower, upper, voxel_size, visibility, store, *, kernel="trace", sigma=1.0,
                min_range=0.0, max_range=None, dtype=np.float64, normals=None, perturbation=DEFAULT_PERTURBATION,
                block_voxels=DEFAULT_BLOCK_VOXELS, client=None, n_workers=None, blocks_per_task=None,
                progress=False, overwrite=False, cache_bytes=None, numba_threads=1,
                stats=None, client_key="client", occluder=None, dashboard=False):  # fmt: skip
    """Build a tiled field into the zarr store ``store`` (a directory) and open it.

    Same parameters and the same numbers as :meth:`InformationField.build` (the grid is
    ``lower`` to ``upper`` rounded up to whole voxels), plus:

    store : path
        The store to write (a directory, conventionally ``*.zarr``). Written to ``store + ".tmp"``
        and renamed at the end. An existing store is refused unless ``overwrite``.
    block_voxels : int or 3 ints
        Voxels per block edge (one zarr chunk, one unit of work).
    client : None, "inline", str or distributed.Client
        None: a ``LocalCluster`` of ``n_workers`` processes (default: the cores, at most 4) on
        this machine, closed afterwards; ``"inline"``: in this process, no Dask; a scheduler
        address (``"tcp://host:8786"``, its workers must see ``store`` on a shared file
        system; anything else there, e.g. an HTTP server or a dashboard port, is refused within
        :data:`SCHEDULER_TIMEOUT_S`); or a connected client. Dask's INFO logging is kept at
        WARNING unless this module logs at INFO; no dashboard is started unless ``dashboard``.
    dashboard : bool
        The local cluster (``client=None``) starts Dask's dashboard (port 8787, or a free port
        when it is taken; needs bokeh) and logs its address; refused with ``"inline"``; a
        scheduler of one's own has its own.
    client_key : str
        How errors about ``client`` name it (the CLI: ``"--scheduler"``).
    occluder : callable or None
        Occlusion in the build, as in :meth:`InformationField.build` (the same sub-blocks of
        voxel-landmark pairs per block, the same numbers). Runs where the blocks run: on Dask it
        must be picklable (``scenes.occlusion.RayOccluder``, which travels as the mesh's vertices
        and faces and rebuilds its scene once per worker process). The store records it
        (``occlusion``, also in ``inputs``) and then refuses ``add_landmarks`` / ``remove_landmarks``.
    blocks_per_task : int or None
        Blocks per Dask task (None: about 4 tasks per worker, at most 64 blocks).
    progress : bool
        Progress lines, counted in blocks, with the time left (logger :data:`PROGRESS_LOGGER`,
        INFO: shown where logging shows them; ``python -m planner build-field`` does unless
        ``--quiet``): one when the build starts, then at most every :data:`PROGRESS_INTERVAL_S`
        as tasks finish, and one at the end.
    numba_threads : int or None
        Numba threads per task (1: one per worker process; None: numba's default).
    stats : dict or None
        Filled with ``seconds``, ``tasks``, ``blocks``, ``stored_blocks``, per-task ``task_seconds``
        and ``peak_rss_per_worker`` ({pid: bytes}).

    Returns
    -------
    TiledField (opened read-write)

    Raises
    ------
    ValueError: bad input (the same checks as ``InformationField.build``).
    ConnectionError: a scheduler address that cannot be reached.
    OSError: writing failed (e.g. a full disk); nothing is left at ``store``.
    """
    t_start = time.perf_counter()
    from .field import check_build_args

    pts, nrm, lo, hi, vs, sig, rmin, rmax, dt, shape = check_build_args(
        landmarks, normals, lower, upper, voxel_size, visibility, kernel, sigma, min_range, max_range, dtype,
        perturbation,
    )  # fmt: skip
    _check_occluder(occluder, client)
    shape = [int(s) for s in shape]
    bv = _block_dims(block_voxels)
    # one block's working memory is bounded like a dense field (float64 accumulator + copy)
    check_field_size(int(np.prod(bv)), visibility.n_basis, kernel, dt.itemsize, name="block_voxels")
    path = os.path.abspath(os.fspath(store))
    tmp = path + ".tmp"
    if os.path.exists(path) and not overwrite:
        raise FileExistsError(f"store: {path} exists (pass overwrite=True to replace it)")
    meta = {
        "format": FORMAT, "version": VERSION, "complete": False,
        "lower": lo.tolist(), "voxel_size": float(vs), "shape": shape, "kernel": kernel,
        "perturbation": perturbation, "visibility": visibility.to_dict(), "sigma": float(sig),
        "min_range": float(rmin), "max_range": None if rmax is None or math.isinf(rmax) else float(rmax),
        "dtype": dt.name, "block_voxels": list(bv), "blocks": {}, "n_landmarks": int(pts.shape[0]),
        "cull_backfaces": nrm is not None, "occlusion": occluder is not None,
        "inputs": _inputs(pts, nrm, lo, hi, vs, visibility, kernel, sig, rmin, rmax, perturbation, occluder is not None),
    }  # fmt: skip
    meta["inputs_sha256"] = _sha256_text(_canonical(meta["inputs"]))
    spec = _spec(meta)
    zarr = _zarr()
    if os.path.exists(tmp):
        shutil.rmtree(tmp)
    executor = None
    try:
        group = zarr.open_group(tmp, mode="w")
        tail = _tail_shape(spec)
        _create_array(group, "kernels", (*shape, *tail), (*bv, *tail), dt.name)
        _write_points(group, "landmarks", pts)
        if nrm is not None:
            _write_points(group, "normals", nrm)
        meta["landmarks_checksum"] = _points_checksum(pts, nrm)
        _set_attrs(tmp, meta)
        reached = _reached_blocks_fast(pts, spec)
        buckets = _Buckets(pts, spec["max_range"], nrm)
        executor = _executor(client, n_workers, client_key, dashboard)
        n_exec = len(executor.client.scheduler_info().get("workers", {})) if isinstance(executor, _Dask) else 1
        bpt = blocks_per_task or max(1, min(64, math.ceil(len(reached) / max(1, 4 * n_exec))))
        tasks = _plan_tasks(buckets, spec, reached, bpt)
        del buckets
        reporter = None
        if progress:
            reporter = _BlockProgress([len(g) for g, _ in tasks])
            reporter.log.info("building %d blocks of %d voxels each (%d tasks, %d %s)", reporter.total,
                              int(np.prod(bv)), len(tasks), n_exec,
                              "worker(s)" if isinstance(executor, _Dask) else "process, inline")  # fmt: skip
        results = executor.run(_build_task, [(tmp, spec, g, p, numba_threads, occluder) for g, p in tasks], reporter)
        blocks = {}
        peak = {}
        for r in results:
            blocks.update({k: v for k, v in r["blocks"].items() if v is not None})
            peak[r["pid"]] = max(peak.get(r["pid"], 0), r["peak_rss"])
        meta["blocks"] = blocks
        meta["complete"] = True
        _set_attrs(tmp, meta)
        if os.path.exists(path):
            old = path + ".old"
            if os.path.exists(old):
                shutil.rmtree(old)
            os.replace(path, old)
            os.replace(tmp, path)
            shutil.rmtree(old)
        else:
            os.replace(tmp, path)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(exc, ConnectionError):
            raise
        what = "the disk is full" if getattr(exc, "errno", None) == errno.ENOSPC else "an I/O error"
        raise OSError(getattr(exc, "errno", None) or errno.EIO,
                      f"store: writing the tiled field to {tmp} failed ({what}: {exc}); the partial store was "
                      f"removed and nothing was written to {path}") from exc  # fmt: skip
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        if executor is not None:
            executor.close()
    if stats is not None:
        stats.update({
            "seconds": time.perf_counter() - t_start, "tasks": len(tasks), "blocks": int(np.prod(
                [math.ceil(shape[a] / bv[a]) for a in range(3)])), "reached_blocks": len(reached),
            "stored_blocks": len(meta["blocks"]), "task_seconds": [r["seconds"] for r in results],
            "peak_rss_per_worker": peak,
        })  # fmt: skip
    return open_tiled(path, mode="r+", cache_bytes=cache_bytes)


def _check_occluder(occluder, client):
    """``occluder`` None or a callable; picklable unless the blocks run in this process."""
    if occluder is None:
        return
    if not callable(occluder):
        raise ValueError(f"occluder: expected a callable or None, got {type(occluder).__name__}")
    if isinstance(client, str) and client == "inline":
        return
    import pickle

    try:
        pickle.dumps(occluder)
    except Exception as exc:  # noqa: BLE001 - any pickling failure means it cannot travel
        raise ValueError(f"occluder: must be picklable to run on Dask workers (e.g. scenes.occlusion.RayOccluder), "
                         f"got {type(occluder).__name__} ({type(exc).__name__}: {str(exc)[:120]})") from None


def open_tiled(store, mode="r", cache_bytes=None):
    """Open a tiled field store written by :func:`build_tiled`.

    ``cache_bytes``: the block cache's memory budget (bytes; see :class:`TiledField`); it must
    hold :data:`field.limits.MIN_TILED_CACHE_BLOCKS` blocks of the store, else ``ValueError``.
    None: :data:`DEFAULT_CACHE_BYTES`, raised to that minimum for a store of larger blocks.

    Checks now: the metadata (format, version, the checksum over all of it, the arrays' metadata
    documents against their recorded digests, ``complete``, the field's keys as
    :meth:`InformationField.load` does), every file of the store by ``stat`` (regular files
    within their size bounds: no FIFO, device or oversize chunk is ever opened) and the
    landmarks' checksum; each block's chunk file is checked again, and its checksum verified,
    when the block is first read. ``mode="r+"`` allows ``add_landmarks`` / ``remove_landmarks``.

    Raises
    ------
    TiledFieldError (a ValueError): not a tiled field, incomplete, or tampered.
    """
    if mode not in ("r", "r+"):
        raise ValueError(f"mode: 'r' or 'r+', got {mode!r}")
    path = os.path.abspath(os.fspath(store))
    raw = _read_meta(path)
    checked = _validate_meta(path, raw)
    spec = _spec({**checked, "visibility": checked["visibility"]})
    try:
        _check_store_files(path, spec, raw["n_landmarks"])
    except ValueError as exc:
        raise TiledFieldError(str(exc)) from None
    zarr = _zarr()
    try:
        group = zarr.open_group(path, mode="r")
        arr = _open_kernels(path, "r" if mode == "r" else "r+")
        lm = np.asarray(group["landmarks"][...], dtype=np.float64)
        nrm = np.asarray(group["normals"][...], dtype=np.float64) if raw.get("cull_backfaces") else None
    except Exception as exc:
        raise TiledFieldError(f"{path}: not a valid tiled field store ({type(exc).__name__}: {str(exc)[:160]})") from None
    expect = (*checked["shape"], *_tail_shape(spec))
    if tuple(arr.shape) != expect or np.dtype(arr.dtype) != np.dtype(checked["dtype"]) or \
            tuple(arr.chunks) != (*checked["block_voxels"], *_tail_shape(spec)):  # fmt: skip
        raise TiledFieldError(f"{path}: kernels array {tuple(arr.shape)} {arr.dtype} chunks {tuple(arr.chunks)} does not "
                              f"match the metadata {expect} {checked['dtype']}")  # fmt: skip
    if lm.shape != (raw["n_landmarks"], 3) or _points_checksum(lm, nrm) != raw.get("landmarks_checksum"):
        raise TiledFieldError(f"{path}: the landmarks do not match their checksum (a tampered or truncated store)")
    return TiledField(path, checked, raw, arr, lm, nrm, mode, cache_bytes)


# ------------------------------------------------------------------------------------------------
# the field
# ------------------------------------------------------------------------------------------------


class _BlockPool:
    """The block cache: resident blocks in one array (the kernels' pool, :mod:`field._k_tiled`),
    least recently used first out, within ``budget`` bytes.

    Each resident block takes one slot of ``slot_nbytes`` (a full block of voxels; a block at
    the grid's upper edge fills part of its slot); ``nbytes`` is ``entries * slot_nbytes``, and
    the pool array (slots plus one row of zeros for the blocks not stored) never holds more than
    ``budget`` bytes: ``capacity`` slots. The pool grows as blocks arrive (doubling), and an
    eviction reuses the slot it frees. ``slot[b]`` (flat block ``b``, x slowest) is the block's
    slot, ``ZERO_BLOCK`` (not stored) or ``ABSENT`` (stored, not resident).

    ``hits`` / ``misses``: per lookup of a stored block (a query batch, or a piece of one, looks
    each block it reads up once; a block not stored reads as zeros and is not counted).
    """

    def __init__(self, budget, n_blocks, block_voxels, numbers, dtype, stored):
        self.slot_rows = int(np.prod(block_voxels))
        self.row_nbytes = int(numbers) * np.dtype(dtype).itemsize
        self.slot_nbytes = self.slot_rows * self.row_nbytes
        #: The most blocks the poses of one block need resident (:func:`field._k_tiled.blocks_per_group`).
        self.per_group = max(kt.blocks_per_group(block_voxels), MIN_TILED_CACHE_BLOCKS)
        if budget is None:
            budget = max(DEFAULT_CACHE_BYTES, self.per_group * self.slot_nbytes + self.row_nbytes)
            if budget > DEFAULT_CACHE_BYTES:
                log.info("block cache: %s (the default %s holds fewer than %d blocks of %s)", format_bytes(budget),
                         format_bytes(DEFAULT_CACHE_BYTES), self.per_group, format_bytes(self.slot_nbytes))
        self.budget = _check_cache_bytes(budget)
        self.capacity = (self.budget - self.row_nbytes) // self.slot_nbytes
        if self.capacity < self.per_group:
            need = self.per_group * self.slot_nbytes + self.row_nbytes
            raise ValueError(f"cache_bytes: must hold at least {self.per_group} blocks of this store ("
                             f"{format_bytes(need)}, {need} bytes: the queries in one block read the "
                             f"{self.per_group} blocks around it), got {self.budget}")  # fmt: skip
        self.block_voxels = tuple(int(b) for b in block_voxels)
        self.numbers = int(numbers)
        self.dtype = np.dtype(dtype)
        self.n_blocks = tuple(int(n) for n in n_blocks)
        self.hits = 0
        self.misses = 0
        self.evictions = 0
        self.reset(stored)

    def reset(self, stored):
        """Empty the cache (the pool's memory is freed); ``stored (n,) bool``: the stored blocks."""
        self.slot = np.where(np.asarray(stored, dtype=bool), kt.ABSENT, kt.ZERO_BLOCK).astype(np.int64)
        self.pool = np.zeros((1, self.numbers), dtype=self.dtype)
        self.lru = collections.OrderedDict()  # flat block -> slot, least recently used first
        self.free = []

    @property
    def nbytes(self):
        return len(self.lru) * self.slot_nbytes

    @property
    def slots(self):
        return (self.pool.shape[0] - 1) // self.slot_rows

    def _grow(self, want):
        """At least ``want`` slots (at most ``capacity``), doubling."""
        old = self.slots
        new = min(self.capacity, max(want, 2 * old, 1))
        if new <= old:
            return
        pool = np.empty((1 + new * self.slot_rows, self.numbers), dtype=self.dtype)
        pool[: self.pool.shape[0]] = self.pool
        self.pool = pool
        self.free.extend(range(new - 1, old - 1, -1))

    def view(self, s):
        """Slot ``s`` as ``(bx, by, bz, numbers)`` (a view of the pool)."""
        r0 = 1 + s * self.slot_rows
        return self.pool[r0 : r0 + self.slot_rows].reshape(*self.block_voxels, self.numbers)

    def insert(self, b, block):
        """Make block ``b`` (``(ex, ey, ez, ...)``, ``e <= block_voxels``) resident, evicting the least
        recently used block when the pool is full; returns its slot."""
        if not self.free:
            self._grow(len(self.lru) + 1)
        if self.free:
            s = self.free.pop()
        else:
            old, s = self.lru.popitem(last=False)
            self.slot[old] = kt.ABSENT
            self.evictions += 1
        e = block.shape[:3]
        self.view(s)[: e[0], : e[1], : e[2]] = block.reshape(*e, self.numbers)
        self.slot[b] = s
        self.lru[b] = s
        return s

    def touch(self, b):
        """Look block ``b`` up: its slot (a hit, now the most recently used), or None (a miss)."""
        s = int(self.slot[b])
        if s < 0:
            self.misses += 1
            return None
        self.hits += 1
        self.lru.move_to_end(b)
        return s

    def ensure(self, needed, load):
        """Make the stored blocks among ``needed`` (flat ids) resident at once: ``load(b)`` reads a
        missing one. ``ValueError`` if they are more than ``capacity`` (callers split the batch)."""
        needed = np.asarray(needed, dtype=np.int64)
        st = self.slot[needed]
        stored = needed[st != kt.ZERO_BLOCK]
        if stored.size > self.capacity:
            raise ValueError(f"cache: {stored.size} blocks needed at once, the cache holds {self.capacity}")
        resident = stored[self.slot[stored] >= 0]
        missing = stored[self.slot[stored] == kt.ABSENT]
        self.hits += int(resident.size)
        self.misses += int(missing.size)
        for b in resident.tolist():
            self.lru.move_to_end(b)
        if missing.size:
            self._grow(len(self.lru) + int(missing.size))
        for b in missing.tolist():
            self.insert(b, load(b))


def _check_cache_bytes(value):
    if isinstance(value, bool) or not isinstance(value, int | np.integer | float) or not math.isfinite(value) \
            or value <= 0:  # fmt: skip
        raise ValueError(f"cache_bytes: must be a positive number of bytes, got {value!r}")
    return int(value)


class TiledField:
    """A field stored by blocks in a zarr store, queried like :class:`InformationField`.

    Open with :func:`open_tiled` or :func:`build_tiled`. Attributes as ``InformationField``
    (``lower``, ``upper``, ``voxel_size``, ``shape``, ``kernel``, ``perturbation``,
    ``visibility``, ``sigma``, ``min_range``, ``max_range``, ``dtype``, ``landmarks``,
    ``normals``), plus ``path``, ``block_voxels``, ``stored_blocks`` and the cache
    (``cache_bytes``: its memory budget; :meth:`clear_cache`).
    """

    def __init__(self, path, meta, raw, arr, landmarks, normals, mode, cache_bytes):
        self.path = path
        self._meta = meta
        self._raw = raw
        self._arr = arr
        self._mode = mode
        self.lower = np.asarray(meta["lower"], dtype=np.float64)
        self.voxel_size = float(meta["voxel_size"])
        self.shape = tuple(int(s) for s in meta["shape"])
        self.kernel = meta["kernel"]
        self.perturbation = meta["perturbation"]
        self.visibility = _visibility(meta["visibility"])
        self.sigma = float(meta["sigma"])
        self.min_range = float(meta["min_range"])
        self.max_range = meta["max_range"]
        self.block_voxels = tuple(meta["block_voxels"])
        #: True when built with an occluder (``build_tiled(occluder=...)``); stores written before
        #: the setting existed were built without.
        self.occlusion = bool(raw.get("occlusion", False))
        self._spec = _spec(meta)
        self._landmarks = landmarks
        self._normals = normals
        self._blocks = dict(raw["blocks"])
        self._upper = self.upper
        self.n_blocks = tuple(math.ceil(self.shape[a] / self.block_voxels[a]) for a in range(3))
        self._cache = _BlockPool(cache_bytes, self.n_blocks, self.block_voxels, self.numbers_per_voxel, self.dtype,
                                 self._stored_mask())  # fmt: skip
        #: ``nx, ny, nz, bx, by, bz, nbx, nby, nbz, R``: the grid of the pool kernels (:mod:`field._k_tiled`).
        self._grid = np.array([*self.shape, *self.block_voxels, *self.n_blocks, self._cache.slot_rows], dtype=np.int64)
        self._params = np.ascontiguousarray(self.visibility.query_params(), dtype=np.float64)

    # --------------------------------------------------------------------------------- geometry
    @property
    def upper(self):
        return self.lower + np.array(self.shape) * self.voxel_size

    @property
    def n_voxels(self):
        return int(np.prod(self.shape))

    @property
    def dtype(self):
        return np.dtype(self._meta["dtype"])

    @property
    def landmarks(self):
        return self._landmarks.copy()

    @property
    def normals(self):
        return None if self._normals is None else self._normals.copy()

    @property
    def stored_blocks(self):
        """Keys ``(i, j, k)`` of the blocks held in the store (the others are zeros)."""
        return sorted(_parse_key(k) for k in self._blocks)

    @property
    def numbers_per_voxel(self):
        return int(np.prod(_tail_shape(self._spec)))

    @property
    def dense_nbytes(self):
        """Bytes a dense field of the same grid and dtype would hold."""
        return self.n_voxels * self.numbers_per_voxel * self.dtype.itemsize

    @property
    def stored_nbytes(self):
        """Bytes the kernels take on disk (the chunk files, compressed)."""
        total = 0
        for root, _, files in os.walk(os.path.join(self.path, "kernels")):
            total += sum(os.path.getsize(os.path.join(root, f)) for f in files)
        return total

    @property
    def cache_bytes(self):
        return self._cache.budget

    @property
    def cache_stats(self):
        """The block cache: ``bytes`` (the resident blocks, ``entries * slot_bytes``; never above
        ``budget``), ``budget``, ``entries`` (resident blocks), ``capacity`` (the most it holds),
        ``slot_bytes`` (one block), ``pool_bytes`` (the pool array, slots not yet filled
        included; at most ``budget``), ``hits``, ``misses`` (lookups of stored blocks since the
        field was opened; a block not stored reads as zeros and is not looked up), ``hit_rate``
        (``hits / (hits + misses)``, None before the first lookup) and ``evictions``."""
        c = self._cache
        looked = c.hits + c.misses
        return {"bytes": c.nbytes, "budget": c.budget, "entries": len(c.lru), "capacity": c.capacity,
                "slot_bytes": c.slot_nbytes, "pool_bytes": int(c.pool.nbytes), "hits": c.hits, "misses": c.misses,
                "hit_rate": c.hits / looked if looked else None, "evictions": c.evictions}  # fmt: skip

    @property
    def cached_blocks(self):
        """Keys ``(i, j, k)`` of the resident blocks, least recently used first (the next evicted)."""
        return [self._unflat(f) for f in self._cache.lru]

    def clear_cache(self):
        """Drop every resident block (the counters of :attr:`cache_stats` keep counting)."""
        self._cache.reset(self._stored_mask())

    def _stored_mask(self):
        """(nbx * nby * nbz,) bool: the blocks held in the store, flat (x slowest)."""
        mask = np.zeros(int(np.prod(self.n_blocks)), dtype=bool)
        for key in self._blocks:
            i, j, k = _parse_key(key)
            mask[(i * self.n_blocks[1] + j) * self.n_blocks[2] + k] = True
        return mask

    def _flat(self, b):
        return (b[0] * self.n_blocks[1] + b[1]) * self.n_blocks[2] + b[2]

    def _unflat(self, f):
        nb1, nb2 = self.n_blocks[1], self.n_blocks[2]
        return (int(f // (nb1 * nb2)), int(f // nb2 % nb1), int(f % nb2))

    @property
    def inputs(self):
        """The world-side inputs the store was built from (:func:`field_inputs`), a copy."""
        return json.loads(_canonical(self._raw["inputs"]))

    def input_differences(self, inputs):
        """``[(key, built, given), ...]``: the inputs (a :func:`field_inputs` dict) that differ from
        the ones the store was built from, in a fixed order (count before positions); the bounds are
        not compared (a planning box inside the store's is served on the store's grid)."""
        built = self._raw["inputs"]
        pairs = [(k, built.get(k, _INPUT_DEFAULTS.get(k)), inputs.get(k, _INPUT_DEFAULTS.get(k)))
                 for k in _COMPARED_INPUTS]  # fmt: skip
        return [(k, b, g) for k, b, g in pairs if not _same_value(b, g)]

    def __repr__(self):
        return (f"TiledField({self.path!r}, kernel={self.kernel!r}, shape={self.shape}, voxel_size={self.voxel_size}, "
                f"blocks={len(self._blocks)}/{int(np.prod(self.n_blocks))} stored, landmarks={self._landmarks.shape[0]})")

    # --------------------------------------------------------------------------------- blocks
    def _block_range(self, b):
        return _block_range(self._spec, b)

    def _chunk_file(self, b):
        """The file holding block ``b``'s chunk (zarr's chunk key encoding of ``(i, j, k, 0[, 0])``)."""
        coords = (*b, *(0 for _ in _tail_shape(self._spec)))
        encode = getattr(getattr(self._arr, "metadata", None), "encode_chunk_key", None)
        rel = encode(coords) if encode is not None else ".".join(str(c) for c in coords)  # pragma: no branch
        return os.path.join(self.path, "kernels", *rel.split("/"))

    def read_block(self, b):
        """The kernels of block ``b`` as ``(bx, by, bz, K[, 21])`` (zeros when not stored), verified
        against its checksum. Raises TiledFieldError on a truncated or tampered chunk."""
        b = tuple(int(x) for x in b)
        s = int(self._cache.slot[self._flat(b)])
        if s >= 0:
            lo, hi = self._block_range(b)
            block = self._cache.view(s)[: hi[0] - lo[0], : hi[1] - lo[1], : hi[2] - lo[2]]
            block = block.reshape(*block.shape[:3], *_tail_shape(self._spec)).copy()
            block.flags.writeable = False
            return block
        return self._load_block(b)

    def _load_block(self, b):
        """Block ``b`` from the store (zeros when not stored), verified against its checksum."""
        lo, hi = self._block_range(b)
        tail = _tail_shape(self._spec)
        key = _block_key(b)
        digest = self._blocks.get(key)
        if digest is None:
            block = np.zeros((*(hi[a] - lo[a] for a in range(3)), *tail), dtype=self.dtype)
        else:
            try:
                check_regular_file(self._chunk_file(b), f"{self.path}: block {key}", _chunk_bound(self._spec))
            except ValueError as exc:
                raise TiledFieldError(f"{exc} (the chunk cannot be read); rebuild the store") from None
            try:
                block = np.ascontiguousarray(self._arr[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]])
            except Exception as exc:
                raise TiledFieldError(f"{self.path}: block {key} cannot be read, a truncated or corrupt chunk "
                                      f"({type(exc).__name__}: {str(exc)[:160]})") from None  # fmt: skip
            if block_checksum(block) != digest:
                raise TiledFieldError(f"{self.path}: block {key} does not match its checksum (a truncated, tampered "
                                      "or missing chunk); rebuild the store")  # fmt: skip
        block.flags.writeable = False
        return block

    def _cached_block(self, b):
        """Block ``b`` through the cache: a view of its slot when resident, else read (and made
        resident, the least recently used block evicted when full)."""
        f = self._flat(b)
        s = self._cache.touch(f)
        if s is None:
            block = self._load_block(b)
            self._cache.insert(f, block)
            return block
        lo, hi = self._block_range(b)
        view = self._cache.view(s)[: hi[0] - lo[0], : hi[1] - lo[1], : hi[2] - lo[2]]
        return view.reshape(*view.shape[:3], *_tail_shape(self._spec))

    def _assemble(self, lo, hi, cache=True):
        """Dense kernels ``(V, K[, 21])`` of the voxel box ``[lo, hi)`` from the blocks (through the
        block cache; ``cache=False``: the resident ones from it, the others read and not kept)."""
        bv = self.block_voxels
        tail = _tail_shape(self._spec)
        out = np.zeros((*(hi[a] - lo[a] for a in range(3)), *tail), dtype=self.dtype)
        b0 = [lo[a] // bv[a] for a in range(3)]
        b1 = [(hi[a] - 1) // bv[a] for a in range(3)]
        for i in range(b0[0], b1[0] + 1):
            for j in range(b0[1], b1[1] + 1):
                for k in range(b0[2], b1[2] + 1):
                    if _block_key((i, j, k)) not in self._blocks:
                        continue
                    block = self._cached_block((i, j, k)) if cache else self.read_block((i, j, k))
                    blo, bhi = self._block_range((i, j, k))
                    s = [slice(max(lo[a], blo[a]), min(hi[a], bhi[a])) for a in range(3)]
                    src = tuple(slice(s[a].start - blo[a], s[a].stop - blo[a]) for a in range(3))
                    dst = tuple(slice(s[a].start - lo[a], s[a].stop - lo[a]) for a in range(3))
                    out[dst] = block[src]
        return out.reshape(-1, *tail)

    def _dense(self, lo, hi, landmarks=None, normals=None, cache=True):
        data = self._assemble(lo, hi, cache)
        lower = np.array([self.lower[a] + lo[a] * self.voxel_size for a in range(3)])
        shape = tuple(hi[a] - lo[a] for a in range(3))
        lm = np.empty((0, 3)) if landmarks is None else landmarks
        nrm = (np.empty((0, 3)) if self._normals is not None else None) if normals is None else normals
        return InformationField(lower, self.voxel_size, shape, self.kernel, self.visibility, self.sigma,
                                self.min_range, math.inf if self.max_range is None else self.max_range, data, lm,
                                nrm, self.perturbation, self.occlusion)  # fmt: skip

    def _haloed(self, b):
        """A dense field over block ``b`` plus one voxel on every side, assembled from the block
        cache (for :meth:`best_view`)."""
        lo, hi = self._block_range(b)
        lo = [max(lo[a] - 1, 0) for a in range(3)]
        hi = [min(hi[a] + 1, self.shape[a]) for a in range(3)]
        return self._dense(lo, hi)

    def subfield(self, lower=None, upper=None, name="field.lower/upper"):
        """A dense :class:`InformationField` over the voxels covering ``[lower, upper]`` (default:
        everything), assembled from the store, with the landmarks within ``max_range`` of it.

        Refused with a ``ValueError`` naming ``name`` when it exceeds the dense field budget
        (:data:`field.limits.MAX_FIELD_BYTES`). Its kernels are the stored ones, bit for bit.
        """
        lo_w = self.lower if lower is None else np.asarray(lower, dtype=np.float64)
        hi_w = self._upper if upper is None else np.asarray(upper, dtype=np.float64)
        lo = [int(min(max(math.floor((lo_w[a] - self.lower[a]) / self.voxel_size), 0), self.shape[a] - 1))
              for a in range(3)]  # fmt: skip
        hi = [int(min(max(math.ceil((hi_w[a] - self.lower[a]) / self.voxel_size - 1e-9), lo[a] + 1), self.shape[a]))
              for a in range(3)]  # fmt: skip
        n = int(np.prod([hi[a] - lo[a] for a in range(3)]))
        try:
            check_field_size(n, self.visibility.n_basis, self.kernel, self.dtype.itemsize, name=name)
        except ValueError as exc:
            raise ValueError(f"{exc}. A tiled field is planned on by materializing the dense field over the planning "
                             f"box ({n} voxels of the tiled field's {self.n_voxels}); shrink {name} to the region "
                             "the plan crosses") from None  # fmt: skip
        box_lo = self.lower + np.array(lo) * self.voxel_size
        box_hi = self.lower + np.array(hi) * self.voxel_size
        r = math.inf if self.max_range is None else self.max_range
        gap = np.maximum(np.maximum(box_lo - self._landmarks, self._landmarks - box_hi), 0.0)
        keep = np.einsum("ij,ij->i", gap, gap) <= r * r * (1 + 1e-12) + 1e-12 if math.isfinite(r) else \
            np.ones(self._landmarks.shape[0], dtype=bool)  # fmt: skip
        # not through the cache: a planning box's blocks would evict the queries' working set
        return self._dense(lo, hi, self._landmarks[keep], None if self._normals is None else self._normals[keep],
                           cache=False)  # fmt: skip

    # --------------------------------------------------------------------------------- queries
    def _by_block(self, positions, rotations, interpolation, outside, fn):
        """Group the poses by the block of their nearest voxel and answer each group from that
        block's haloed sub-field (``fn(sub, t, R)``); the results in the input order."""
        from .field import INTERPOLATIONS

        if interpolation not in INTERPOLATIONS:
            raise ValueError(f"interpolation: must be one of {tuple(INTERPOLATIONS)}, got {interpolation!r}")
        check_outside_policy(outside)
        t, R, single, mask = as_poses(positions, rotations, box=(self.lower, self._upper))
        t, nan_mask = apply_outside_policy(t, single, mask, outside, self.lower, self._upper)
        n = t.shape[0]
        idx = np.empty((n, 3), dtype=np.int64)
        for a in range(3):
            i = np.floor((t[:, a] - self.lower[a]) / self.voxel_size)
            idx[:, a] = np.clip(np.nan_to_num(i, nan=0.0), 0, self.shape[a] - 1).astype(np.int64) // self.block_voxels[a]
        flat = (idx[:, 0] * self.n_blocks[1] + idx[:, 1]) * self.n_blocks[2] + idx[:, 2]
        order = np.argsort(flat, kind="stable")
        keys, starts = np.unique(flat[order], return_index=True)
        bounds = np.append(starts, n)
        result = None
        for g, key in enumerate(keys):
            sel = order[bounds[g]:bounds[g + 1]]
            b = (int(key // (self.n_blocks[1] * self.n_blocks[2])), int(key // self.n_blocks[2] % self.n_blocks[1]),
                 int(key % self.n_blocks[2]))  # fmt: skip
            sub = self._haloed(b)
            part = fn(sub, t[sel], R[sel])
            if result is None:
                result = _alloc(part, n)
            _assign(result, sel, part)
        if result is None:
            result = _alloc(fn(self._haloed((0, 0, 0)), t[:0], R[:0]), 0)
        result = _apply_nan(result, nan_mask)
        return _unbatch(result, single)

    def _prepare(self, positions, rotations, interpolation, outside):
        """Validated ``(t (N, 3) in the box, R (N, 3, 3), single, nan_mask, trilinear)``, as
        :meth:`InformationField.metric` validates them."""
        from .field import INTERPOLATIONS

        if interpolation not in INTERPOLATIONS:
            raise ValueError(f"interpolation: must be one of {tuple(INTERPOLATIONS)}, got {interpolation!r}")
        check_outside_policy(outside)
        t, R, single, mask = as_poses(positions, rotations, box=(self.lower, self._upper))
        t, nan_mask = apply_outside_policy(t, single, mask, outside, self.lower, self._upper)
        return np.ascontiguousarray(t), np.ascontiguousarray(R), single, nan_mask, INTERPOLATIONS[interpolation]

    def _pooled(self, t, trilinear, truncate, run):
        """Answer the poses ``t`` from the block pool: ``run(idx)`` calls a :mod:`field._k_tiled`
        kernel on the poses ``idx`` once the blocks they read are resident.

        When every block the batch reads fits in the cache, one call answers the whole batch and
        only the missing blocks are read. Otherwise the poses are taken block by block (sorted by
        the block of their first voxel), ``capacity // per_group`` blocks' poses a call (the poses
        of one block read at most ``per_group`` blocks: the 27 around it, taken with a one-voxel
        margin), so each call's blocks fit."""
        c = self._cache
        n = t.shape[0]
        home = np.empty(n, dtype=np.int64)
        mark = np.zeros(c.slot.shape[0], dtype=bool)
        kt.pose_blocks(t, self.lower, self.voxel_size, self._grid, trilinear, truncate, home, mark)
        needed = np.flatnonzero(mark)
        if int(np.count_nonzero(c.slot[needed] != kt.ZERO_BLOCK)) <= c.capacity:
            c.ensure(needed, self._load_flat)
            run(np.arange(n, dtype=np.int64))
            return
        order = np.argsort(home, kind="stable")
        _, starts = np.unique(home[order], return_index=True)
        per = c.capacity // c.per_group
        bounds = np.append(starts[::per], n)
        for g in range(bounds.size - 1):
            idx = np.ascontiguousarray(order[bounds[g]:bounds[g + 1]])
            mark[:] = False
            kt.mark_blocks(t, idx, self.lower, self.voxel_size, self._grid, trilinear, truncate, mark)
            c.ensure(np.flatnonzero(mark), self._load_flat)
            run(idx)

    def _load_flat(self, f):
        return self._load_block(self._unflat(f))

    def metric(self, positions, rotations, metric=None, interpolation="nearest", outside="raise"):
        """As :meth:`InformationField.metric`, bit for bit: every pose answered in one kernel call
        from the resident blocks (:mod:`field._k_tiled`), only the missing blocks read."""
        from .metrics import metric_for_kernel

        m = metric_for_kernel(metric, self.kernel)
        t, R, single, nan_mask, tri = self._prepare(positions, rotations, interpolation, outside)
        n = t.shape[0]
        out = np.empty(n)
        c, lo, vs, grid, params = self._cache, self.lower, self.voxel_size, self._grid, self._params
        kind, degree = int(self.visibility.basis_kind), int(self.visibility.degree)
        quadratic = self.kernel in SCALAR_KERNELS and kind == BASIS_QUADRATIC
        if quadratic:
            k = kt.for_batch(kt.tiled_trace_quadratic, n)

            def run(idx):
                k(c.pool, c.slot, lo, vs, grid, params, t, R, tri, idx, out)
        elif self.kernel in SCALAR_KERNELS:
            k = kt.for_batch(kt.tiled_trace, n)

            def run(idx):
                k(c.pool, c.slot, lo, vs, grid, kind, degree, params, t, R, tri, idx, out)
        else:
            k = kt.for_batch(kt.tiled_info_metric, n)

            def run(idx):
                k(c.pool, c.slot, lo, vs, grid, kind, degree, params, t, R, tri, m.code, idx, out)
        self._pooled(t, tri, quadratic, run)
        if nan_mask is not None:
            out[nan_mask] = np.nan
        return float(out[0]) if single else out

    def information(self, positions, rotations, interpolation="nearest", outside="raise"):
        """As :meth:`InformationField.information` (info kernel only), bit for bit (as :meth:`metric`)."""
        if self.kernel != "info":
            raise ValueError(f"kernel: information() needs an 'info' field; this field stores only {self.kernel!r}")
        t, R, single, nan_mask, tri = self._prepare(positions, rotations, interpolation, outside)
        n = t.shape[0]
        out = np.empty((n, 6, 6))
        c, lo, vs, grid, params = self._cache, self.lower, self.voxel_size, self._grid, self._params
        kind, degree = int(self.visibility.basis_kind), int(self.visibility.degree)
        k = kt.for_batch(kt.tiled_info, n)

        def run(idx):
            k(c.pool, c.slot, lo, vs, grid, kind, degree, params, t, R, tri, idx, out)

        self._pooled(t, tri, False, run)
        if nan_mask is not None:
            out[nan_mask] = np.nan
        return out[0] if single else out

    def gradient(self, positions, rotations, metric=None, interpolation="trilinear", outside="raise"):
        """As :func:`field.field_gradient` on the dense field: a :class:`field.Gradient` (the same
        arithmetic, from the resident blocks, as :meth:`metric`)."""
        from ._k_bases import harmonic_scale
        from .gradients import Gradient, metric_code

        code = metric_code(self, metric)
        t, R, single, nan_mask, tri = self._prepare(positions, rotations, interpolation, outside)
        n = t.shape[0]
        value, d_position, d_rotation = np.empty(n), np.empty((n, 3)), np.empty((n, 3))
        c, lo, vs, grid, params = self._cache, self.lower, self.voxel_size, self._grid, self._params
        kind, degree = int(self.visibility.basis_kind), int(self.visibility.degree)
        J = 1 if self.kernel in SCALAR_KERNELS else INFO_NUMBERS
        K = self.numbers_per_voxel // J
        scale = np.ones(K) if kind == BASIS_QUADRATIC else harmonic_scale(params, degree)
        k = kt.for_batch(kt.tiled_gradient, n)

        def run(idx):
            k(c.pool, c.slot, lo, vs, grid, J, kind, degree, params, scale, t, R, tri, code, idx, value, d_position,
              d_rotation)  # fmt: skip

        self._pooled(t, tri, False, run)
        if nan_mask is not None:
            value[nan_mask] = np.nan
            d_position[nan_mask] = np.nan
            d_rotation[nan_mask] = np.nan
        if single:
            return Gradient(float(value[0]), d_position[0], d_rotation[0])
        return Gradient(value, d_position, d_rotation)

    def best_view(self, positions, metric=None, interpolation="trilinear", outside="raise", **kwargs):
        """As :func:`field.best_view` on the dense field: a :class:`field.BestView`."""
        from .bestview import BestView, best_view

        def fn(f, t, R):
            bv = best_view(f, t, metric=metric, interpolation=interpolation, outside="clip", **kwargs)
            return {k: np.asarray(getattr(bv, k)) for k in bv.__dataclass_fields__}

        t = np.asarray(positions, dtype=np.float64)
        eye = np.broadcast_to(np.eye(3), (*t.shape[:-1], 3, 3)) if t.ndim in (1, 2) and t.shape[-1:] == (3,) else None
        return BestView(**self._by_block(t, eye, interpolation, outside, fn))

    # --------------------------------------------------------------------------------- updates
    def _require_writable(self, what):
        if self._mode != "r+":
            raise ValueError("mode: this tiled field was opened read-only; open_tiled(store, mode='r+') to update it")
        if self.occlusion:
            raise ValueError(f"{what}: this field was built with occlusion (each voxel counts only the landmarks "
                             "visible from its centre); rebuild it with build_tiled(..., occluder=...)")

    def _update(self, points, normals, sign, client=None, progress=False):
        """Accumulate ``sign`` x the terms of ``points`` into the blocks they reach, then record."""
        spec = self._spec
        reached = _reached_blocks_fast(points, spec)
        buckets = _Buckets(points, spec["max_range"], normals)  # as the dense add/remove buckets them
        tasks = _plan_tasks(buckets, spec, reached, 64)
        self._raw["complete"] = False
        _set_attrs(self.path, self._raw)  # an interrupted update leaves a store open_tiled refuses
        for group, payload in tasks:
            for b in group:
                b = tuple(b)
                base = self.read_block(b)
                block = _compute_block(spec, b, payload, base=base, sign=sign)
                _write_block(self._arr, spec, b, block)
                key = _block_key(b)
                if block.any():
                    self._blocks[key] = block_checksum(block)
                else:
                    self._blocks.pop(key, None)
        self.clear_cache()

    def _commit(self):
        zarr = _zarr()
        group = zarr.open_group(self.path, mode="r+")
        _write_points(group, "landmarks", self._landmarks)
        if self._normals is not None:
            _write_points(group, "normals", self._normals)
        digest = _points_checksum(self._landmarks, self._normals)
        n = int(self._landmarks.shape[0])
        inputs = dict(self._raw["inputs"], n_landmarks=n, landmarks_sha256=digest)
        self._raw.update({"blocks": dict(self._blocks), "n_landmarks": n, "landmarks_checksum": digest,
                          "inputs": inputs, "inputs_sha256": _sha256_text(_canonical(inputs)), "complete": True})
        _set_attrs(self.path, self._raw)

    def add_landmarks(self, points, normals=None):
        """As :meth:`InformationField.add_landmarks`: only the blocks the new landmarks reach are
        read and rewritten (store opened with ``mode="r+"``)."""
        self._require_writable("add_landmarks")
        pts = as_points(points, "points")
        nrm = as_normals(normals, pts.shape[0])
        if (nrm is None) != (self._normals is None):
            raise ValueError("normals: " + ("this field culls back faces; give the new landmarks' normals"
                                            if nrm is None else "this field was built without normals"))  # fmt: skip
        self._update(pts, nrm, +1.0)
        self._landmarks = np.concatenate([self._landmarks, pts], axis=0)
        if nrm is not None:
            self._normals = np.concatenate([self._normals, nrm], axis=0)
        self._commit()

    def remove_landmarks(self, points):
        """As :meth:`InformationField.remove_landmarks` (the same matching): only the blocks the
        removed landmarks reach are rewritten."""
        from scipy.spatial import cKDTree

        self._require_writable("remove_landmarks")
        pts = as_points(points, "points")
        tree = cKDTree(self._landmarks)
        dist, idx = tree.query(pts, k=1, distance_upper_bound=LANDMARK_MATCH_TOL)
        missing = ~np.isfinite(dist)
        if missing.any():
            i = int(np.argmax(missing))
            raise ValueError(f"points[{i}]: {pts[i].tolist()} is not a landmark of this field")
        order = np.argsort(idx, kind="stable")
        chosen = idx.copy()
        if np.unique(idx).size != idx.size:
            groups = tree.query_ball_point(pts, r=LANDMARK_MATCH_TOL)
            used = set()
            for j in order:
                free = [g for g in sorted(groups[j]) if g not in used]
                if not free:
                    raise ValueError(f"points[{int(j)}]: {pts[j].tolist()} is removed more often than it was added")
                chosen[j] = free[0]
                used.add(free[0])
        self._update(self._landmarks[chosen], None if self._normals is None else self._normals[chosen], -1.0)
        keep = np.ones(self._landmarks.shape[0], dtype=bool)
        keep[chosen] = False
        self._landmarks = self._landmarks[keep]
        if self._normals is not None:
            self._normals = self._normals[keep]
        self._commit()


def _alloc(part, n):
    if isinstance(part, dict):
        return {k: np.empty((n, *np.shape(v)[1:]), dtype=np.asarray(v).dtype) for k, v in part.items()}
    part = np.asarray(part)
    return np.empty((n, *part.shape[1:]), dtype=part.dtype)


def _assign(result, sel, part):
    if isinstance(result, dict):
        for k in result:
            result[k][sel] = part[k]
    else:
        result[sel] = part


def _apply_nan(result, nan_mask):
    if nan_mask is None:
        return result
    if isinstance(result, dict):
        for v in result.values():
            if np.issubdtype(v.dtype, np.floating):
                v[nan_mask] = np.nan
        return result
    result[nan_mask] = np.nan
    return result


def _unbatch(result, single):
    if not single:
        return result
    if isinstance(result, dict):
        return {k: v[0] for k, v in result.items()}
    return result[0]


def describe_store(path):
    """A one-line summary of a store (for the CLI)."""
    f = open_tiled(path)
    return (f"{f.path}: {f.kernel} field {f.shape} at {f.voxel_size} m, {len(f.stored_blocks)} of "
            f"{int(np.prod(f.n_blocks))} blocks stored, {format_bytes(f.stored_nbytes)} on disk "
            f"(dense: {format_bytes(f.dense_nbytes)})")  # fmt: skip
