"""Named resource limits of the ``field`` package, in one place (bounded work, issue 18).

Every allocation a caller can ask for through a number (voxel size, degree, file header) is
estimated against these before it happens and refused with a ``ValueError`` giving the
estimate. ``FISHER_FIELD_MAX_BYTES`` (environment, bytes) raises or lowers the field budget
for machines with more or less memory.
"""

from __future__ import annotations

import math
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

#: Largest number of voxels of one field object (any kernel; a built field, a field file's header).
#: A scenario's planning box has its own, narrower limit (``scenes.tolerances.MAX_SCENARIO_VOXELS``).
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
#: Blocks a tiled field's block cache must hold at least (``open_tiled(cache_bytes=...)``): the
#: queries in one block read the 27 blocks around it (a trilinear query at a block corner reads 8,
#: and the blocks a pose may read are taken with a one-voxel margin; 64 for one-voxel blocks).
MIN_TILED_CACHE_BLOCKS = 27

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


# --------------------------------------------------------------------------- physical ranges
# Parseable values outside these ranges are refused at the public entry points (the scenario
# schema, ``InformationField.build``, ``PointCloudInformation``) with the key and the value:
# inside them every number the field computes stays finite and normal in float64.

#: Largest coordinate magnitude (m) of a landmark, a bounds corner, a start or goal position, a
#: mesh vertex or a translation: 1000 km, so squared distances (<= 1.2e13 m^2) and their sums
#: over a million landmarks stay far inside float64 (and lose no more than about 1e-10 m).
MAX_COORDINATE = 1e6

#: Half field of view (degrees) for which the quadratic visibility fit is well conditioned.
#: ``QuadraticVisibility.from_fov`` solves ``[[1, -1, 1], [c^2, c, 1], [1, 1, 1]] a = rhs`` with
#: ``c = cos(half_fov)``; its 2-norm condition number is 8.15 at 45 deg, 3.2 at 90 deg,
#: 4.2e3 at 2 and 178 deg, 1.7e4 at 1 and 179 deg, 1.7e12 at 1e-4 deg (it grows as
#: ``1 / (1 - |c|)``), and the coefficients grow alike: ``|a2| = 328 b`` at 2 deg, ``1.3e11 b``
#: at 1e-4 deg, where the field's information is -1e18 (the fit cancels, not the scene).
MIN_HALF_FOV_DEG = 2.0
MAX_HALF_FOV_DEG = 178.0
#: The same range in radians.
MIN_HALF_FOV = math.radians(MIN_HALF_FOV_DEG)
MAX_HALF_FOV = math.radians(MAX_HALF_FOV_DEG)

#: Bearing noise (rad): ``sigma = pixel_noise / focal_length`` must lie in this range, so that
#: the information weight ``1 / sigma^2`` (<= 1e18) is finite and normal and a field of a million
#: landmarks at 1 mm (<= 1e30 per entry) stays finite even in float32. Above pi rad the noise is
#: wider than every bearing.
MIN_SIGMA = 1e-9
MAX_SIGMA = math.pi

#: Smallest ``max_range`` (m): 1 mm; a shorter range sees no landmark a voxel can resolve (and
#: below about 1e-300 the landmark buckets of a build cannot be formed).
MIN_RANGE = 1e-3
#: Largest ``min_range`` / ``max_range`` (m): the diagonal of the coordinate box
#: (``2 sqrt(3) MAX_COORDINATE``, rounded up).
MAX_RANGE = 4e6

#: Smallest voxel edge (m) of a field: 1 mm (the voxel count is bounded separately).
MIN_VOXEL_SIZE = 1e-3

#: Range of a uniform scale (landmark file or COLMAP model, mesh file), dimensionless.
MIN_SCALE = 1e-6
MAX_SCALE = 1e6

#: Range of a focal length (px) of a camera (``focal_length_px``, ``fx``, ``fy``; ``|cx|``,
#: ``|cy|`` <= MAX_FOCAL_PX too): a 1e7 px focal length is a 0.003 deg field of view on a
#: 1000 px image, a 1 px one a 1000 px image seen over 180 deg.
MIN_FOCAL_PX = 1.0
MAX_FOCAL_PX = 1e7

#: Range of the pixel noise (px, standard deviation of an image measurement). With the focal
#: length range above, one of the two at its default and the other anywhere in its range gives a
#: bearing noise inside [MIN_SIGMA, MAX_SIGMA]; the ratio itself is checked too.
MIN_PIXEL_NOISE = 1e-6
MAX_PIXEL_NOISE = 100.0

#: Largest ``|yaw_deg|`` of a start or goal pose (ten turns; beyond it degrees lose precision).
MAX_YAW_DEG = 3600.0

#: Smallest trajectory speed limit (m/s) and acceleration limit (m/s^2): with them a 1000 km
#: path lasts at most 1e9 s and its time grid stays finite (smaller limits overflow the timing).
MIN_SPEED = 1e-3
MIN_ACCELERATION = 1e-3
#: Smallest distance-field pitch (m, ``trajectory.distance_pitch``): the grid's node count grows
#: with the cube of its inverse.
MIN_SPACING = 1e-3
#: Smallest trajectory spacing (m: ``trajectory.control_spacing``, ``sample_spacing``,
#: ``check_spacing``): keeps ``length / spacing`` an exact integer count for any path within
#: :data:`MAX_COORDINATE`; the counts themselves are bounded by the trajectory budget
#: (``planner/limits.py``: control points, samples, checked poses, bytes), which names the key.
MIN_TRAJECTORY_SPACING = 1e-6

#: Largest ``|objective.threshold|`` (in the metric's unit). Within the ranges above no metric
#: of a field exceeds about 1e216 (``det`` of entries <= 1e36); larger thresholds are never
#: reached. A threshold inside the bound that no sampled pose's metric crosses is refused by
#: the planner (``planner.sampling.core.check_threshold_informative``).
MAX_THRESHOLD = 1e250


#: Voxel-landmark pairs per block of an occluded build (``InformationField.build(occluder=...)``):
#: the candidate pairs, their line of sight and the ray-casting temporaries (about 100 bytes a
#: pair) stay within a few hundred MB whatever the field's size. A voxel alone with more pairs
#: (more landmarks in range) is its own block.
OCCLUSION_BLOCK_PAIRS = 2_000_000

#: Matchable windows (:mod:`field.windows`): the scale ratio ``k`` a landmark stays matchable over
#: beyond the image scales the map observed it at (``[d_min / k, d_max k]``). 1 is the observed
#: range itself; beyond 100 (more than six octaves) no descriptor matches and the window is no
#: longer a model of matching.
MIN_MATCH_SCALE_RATIO = 1.0
MAX_MATCH_SCALE_RATIO = 100.0
#: The viewing-angle margin beyond the observed directions, degrees: 0 (only the observed
#: cone) to 180 (every direction).
MAX_MATCH_ANGLE_DEG = 180.0

__all__ = ["MAX_FIELD_BYTES", "MAX_FIELD_VOXELS", "MAX_TILED_VOXELS", "MAX_FIELD_META_BYTES", "field_bytes", "check_field_size",
           "format_bytes", "MAX_COORDINATE", "MIN_HALF_FOV_DEG", "MAX_HALF_FOV_DEG", "MIN_HALF_FOV", "MAX_HALF_FOV",
           "MIN_SIGMA", "MAX_SIGMA", "MIN_RANGE", "MAX_RANGE", "MIN_VOXEL_SIZE", "MIN_SCALE", "MAX_SCALE",
           "MAX_FOCAL_PX",
           "MIN_FOCAL_PX", "MIN_PIXEL_NOISE", "MAX_PIXEL_NOISE", "MAX_YAW_DEG",
           "MIN_SPEED", "MIN_ACCELERATION", "MIN_SPACING", "MIN_TRAJECTORY_SPACING",
           "MAX_THRESHOLD", "MIN_MATCH_SCALE_RATIO", "MAX_MATCH_SCALE_RATIO", "MAX_MATCH_ANGLE_DEG"]

__all__ = ["MAX_FIELD_BYTES", "MAX_FIELD_VOXELS", "MAX_TILED_VOXELS", "MAX_FIELD_META_BYTES", "MAX_TILED_META_BYTES",
           "TILED_CHUNK_SLACK_BYTES", "MIN_TILED_CACHE_BLOCKS", "field_bytes", "check_field_size",
           "format_bytes"]
