"""Named resource limits of the ``field`` package, in one place (bounded work, issue 18).

Every allocation a caller can ask for through a number (voxel size, degree, file header) is
estimated against these before it happens and refused with a ``ValueError`` giving the
estimate. ``FISHER_FIELD_MAX_BYTES`` (environment, bytes) raises or lowers the field budget
for machines with more or less memory.
"""

from __future__ import annotations

import os


def _env_bytes(name, default):
    value = os.environ.get(name)
    if value is None or not value.strip():
        return default
    try:
        out = int(float(value))
    except ValueError:
        return default
    return out if out > 0 else default


#: Largest kernel storage of one field (bytes, float64 accumulation included): 4 GiB by default.
MAX_FIELD_BYTES = _env_bytes("FISHER_FIELD_MAX_BYTES", 4 * 2**30)

#: Largest number of voxels of one field (any kernel).
MAX_FIELD_VOXELS = 200_000_000
#: Voxels of a tiled field's grid (:mod:`field.tiled`; only reached blocks are stored, and a query
#: or a plan reads a bounded part of it): a 4 km x 4 km x 100 m site at 0.1 m voxels.
MAX_TILED_VOXELS = 2 * 10**12

#: Largest metadata record of a field file (bytes of its JSON, as a numpy unicode string).
MAX_FIELD_META_BYTES = 4 * 2**20
#: Largest metadata file of a tiled field store (``zarr.json``: the grid and one SHA-256 per stored
#: block, ~90 bytes each: about 700,000 stored blocks, 23 billion voxels at 32^3 per block).
MAX_TILED_META_BYTES = 64 * 2**20
#: Bytes a tiled store's chunk file may exceed its uncompressed size by (the compressor's frame
#: headers; an incompressible block grows by at most 1/64 of its size plus this).
TILED_CHUNK_SLACK_BYTES = 4096

#: Numbers per voxel of an info kernel per visibility basis function (the 6x6 upper triangle).
INFO_NUMBERS = 21


def field_bytes(n_voxels, n_basis, kernel, dtype_itemsize=8):
    """Bytes a field build allocates: the float64 accumulator plus a float32 copy if asked for."""
    numbers = int(n_basis) * (INFO_NUMBERS if kernel == "info" else 1)
    total = int(n_voxels) * numbers * 8
    if dtype_itemsize != 8:
        total += int(n_voxels) * numbers * int(dtype_itemsize)
    return total


def check_field_size(n_voxels, n_basis, kernel, dtype_itemsize=8, name="voxel_size"):
    """Refuse a field whose storage exceeds :data:`MAX_FIELD_BYTES` (``ValueError`` naming ``name``)."""
    if n_voxels > MAX_FIELD_VOXELS:
        raise ValueError(f"{name}: gives {n_voxels} voxels, more than {MAX_FIELD_VOXELS}; choose a larger voxel_size")
    nbytes = field_bytes(n_voxels, n_basis, kernel, dtype_itemsize)
    if nbytes > MAX_FIELD_BYTES:
        raise ValueError(
            f"{name}: the {kernel} field needs about {format_bytes(nbytes)} ({n_voxels} voxels x {n_basis} basis "
            f"functions{' x 21' if kernel == 'info' else ''} x {8 if dtype_itemsize == 8 else 8 + dtype_itemsize} "
            f"bytes), more than the limit {format_bytes(MAX_FIELD_BYTES)} (FISHER_FIELD_MAX_BYTES); "
            "choose a larger voxel_size, the trace kernel or a lower visibility degree"
        )
    return nbytes


def format_bytes(n):
    """``n`` bytes as a short human string (``"1.5 GiB"``)."""
    n = float(n)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024.0 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.3g} {unit}"
        n /= 1024.0
    return f"{n:.3g} PiB"  # pragma: no cover


__all__ = ["MAX_FIELD_BYTES", "MAX_FIELD_VOXELS", "MAX_TILED_VOXELS", "MAX_FIELD_META_BYTES", "MAX_TILED_META_BYTES",
           "TILED_CHUNK_SLACK_BYTES", "field_bytes", "check_field_size",
           "format_bytes"]
