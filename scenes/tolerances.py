"""Named tolerances and limits of the ``scenes`` package, in one place.

Every comparison against a tolerance in ``scenes/`` and in its tests uses one of these names.
All lengths are in metres. A tolerance that means the same as one of ``field`` (a rotation's
orthonormality, a point on the bounds) is ``field.tolerances``' name, imported here, not a
second definition.
"""

from field.tolerances import BOUNDS_TOL, ORTHONORMAL_TOL

__all__ = ["INSIDE_TOL", "OCCLUSION_ABS_TOL", "OCCLUSION_REL_TOL", "GRID_SAFETY", "GRID_MAX_CELLS", "BOUNDS_TOL",
           "RAY_CHUNK", "ORTHONORMAL_TOL", "SAMPLE_OVERSAMPLE", "MAX_LANDMARKS", "MAX_BOXES", "MAX_SCENARIO_VOXELS",
           "YAML_MAX_NODES", "YAML_MAX_ALIASES", "YAML_MAX_BYTES", "LANDMARK_FILE_MAX_BYTES", "MESH_FILE_MAX_BYTES",
           "COLMAP_QUAT_TOL", "PLY_MAX_HEADER_BYTES", "RAY_PACKET", "OCCLUDER_SCENE_CACHE", "CAMERA_CENTRES_MAX_BYTES",
           "ALIGN_MIN_IMAGES", "ALIGN_WARN_RESIDUAL"]

#: A point counts as *inside* a solid box only if it is at least this far inside every face.
#: Points on a box face (landmarks sampled on a wall, a robot touching a shelf) are not inside.
INSIDE_TOL = 1e-6

#: A landmark is visible if the first ray hit lies no closer to the camera than
#: ``distance - (OCCLUSION_ABS_TOL + OCCLUSION_REL_TOL * distance)``. Embree intersects in
#: float32, so the relative part absorbs its rounding; both are far below any wall thickness.
OCCLUSION_ABS_TOL = 2e-3
OCCLUSION_REL_TOL = 1e-4

#: Safety band (m) of the batched collision pre-pass: a pose is decided without fcl only if the
#: distance-grid bound clears the robot's bounding (or inscribed) radius by this much, so the
#: pre-pass and fcl can never disagree through rounding.
GRID_SAFETY = 1e-3

#: Largest number of cells of the collision distance grid; the pitch grows to stay below it.
GRID_MAX_CELLS = 4_000_000

#: Largest number of cells of the precomputed inside grid of a mesh's closed components
#: (:class:`scenes.mesh_solids.MeshSolids`, one int8 per cell); the pitch grows to stay below it.
#: Cells a surface touches fall back to the exact ray-parity test, so the pitch only sets speed.
MESH_INSIDE_GRID_MAX_CELLS = 1_000_000

#: A closed mesh component is a solid only if it encloses more than this volume (m^3): a
#: double-sided sheet is watertight with zero volume and has no inside.
MESH_SOLID_MIN_VOLUME = 1e-9

#: Rays per chunk in :class:`scenes.occlusion.Occlusion` (bounds the memory of one cast).
RAY_CHUNK = 500_000

#: Rays per Embree packet of the field build's visibility pass (``rtcOccluded8``: 8 rays from one
#: voxel centre traced together; ``scenes.occlusion._pair_clear_packets`` is written for 8).
RAY_PACKET = 8

#: Meshes whose ray-casting scene one process keeps for :class:`scenes.occlusion.RayOccluder`
#: (a Dask worker building a tiled field's blocks reuses its scene across tasks).
OCCLUDER_SCENE_CACHE = 4

#: Candidate oversampling factor of surface landmark sampling (before rejection and spacing).
SAMPLE_OVERSAMPLE = 4

#: Upper limits that keep scenario values (and the fuzz test) from asking for absurd work.
MAX_LANDMARKS = 1_000_000
MAX_BOXES = 2_000
#: Largest number of voxels of a scenario's planning box at ``field.voxel_size`` (refused when the
#: scenario is loaded, before any field is built, also for a tiled ``field.path``, whose dense
#: sub-field over the box is read for planning): keeps a typo from eating the RAM. The field
#: object's own limit, ``field.limits.MAX_FIELD_VOXELS``, is wider (any field, e.g. one built
#: through the Python API); the bytes budget ``field.limits.MAX_FIELD_BYTES`` applies to both.
MAX_SCENARIO_VOXELS = 50_000_000

#: YAML budgets of the scenario loader (:func:`scenes.scenario.load_yaml`): the number of
#: nodes of the document with every alias expanded, and the number of aliases. A scenario is a
#: few hundred nodes (a long ``scene.solids`` list a few ten thousand); an "alias bomb" of a
#: few hundred bytes expands to billions and is refused before anything is constructed.
YAML_MAX_NODES = 200_000
YAML_MAX_ALIASES = 1_000
#: Largest scenario file (bytes) the loader reads.
YAML_MAX_BYTES = 16 * 2**20

#: Largest landmark file (bytes) and mesh file (bytes) the loaders read.
LANDMARK_FILE_MAX_BYTES = 128 * 2**20
MESH_FILE_MAX_BYTES = 512 * 2**20
#: Largest camera-centres file (``landmarks.align.camera_centres``, one ``name x y z`` line per
#: image: 16 MiB is some 300,000 images) the loader reads.
CAMERA_CENTRES_MAX_BYTES = 16 * 2**20

#: ``landmarks.align``: the fewest model images with a known centre a similarity is fitted to (a
#: similarity has 7 degrees of freedom; 3 non-collinear centres fix it), and the alignment
#: residual (rms over the fitted images) beyond which a warning is logged, as a fraction of the
#: known centres' rms distance from their mean (a wrong name matching or a misregistered model).
ALIGN_MIN_IMAGES = 3
ALIGN_WARN_RESIDUAL = 0.05

#: Largest ``| |q| - 1 |`` accepted for a rotation quaternion of a COLMAP model (images, frames,
#: rig sensors): COLMAP writes unit quaternions; a zero, non-finite or far-from-unit one is a
#: corrupt file, not a rotation.
COLMAP_QUAT_TOL = 1e-3

#: Largest PLY header (bytes, up to and including ``end_header``) the point-cloud reader parses.
PLY_MAX_HEADER_BYTES = 1 * 2**20

#: Largest image side (px) of :mod:`scenes.render`, and the most pixels one render call returns
#: (N images of W x H px; one byte each, plus float64 temporaries of one image at a time).
RENDER_MAX_SIDE = 16_384
RENDER_MAX_PIXELS = 1 << 30

#: Loaded landmarks (``landmarks.source: file`` or ``colmap``) are rejected as "inside a solid"
#: only when they lie more than this far inside every face of a solid box (m). Points of a real
#: reconstruction scatter a few centimetres to either side of the surface they were seen on
#: (scenes.reconstruction of the room example: 99 % within 5 cm of the true surfaces); a point
#: just behind a wall is that wall's texture, not an outlier. Sampled landmarks lie on the
#: surfaces exactly and keep the strict test (``INSIDE_TOL``).
LANDMARK_INSIDE_TOL = 0.05

#: Largest feature map file (``.npz``, :func:`scenes.feature_map.load_feature_map`; also the most
#: bytes its arrays may expand to) and COLMAP database (:func:`scenes.feature_map.feature_map_from_colmap`)
#: read, in bytes, and the most descriptors one map (or one database) may hold (128 bytes each:
#: 1 GiB; a room's map of 15,000 points holds about 90,000).
FEATURE_MAP_MAX_BYTES = 2**30 + 2**28
FEATURE_DB_MAX_BYTES = 8 * 2**30
FEATURE_MAP_MAX_DESCRIPTORS = 2**23
