"""Named tolerances and limits of the ``scenes`` package, in one place.

Every comparison against a tolerance in ``scenes/`` and in its tests uses one of these names.
All lengths are in metres.
"""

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

#: Points (landmarks, start, goal) may lie this far outside the bounds and still count as inside.
BOUNDS_TOL = 1e-9

#: Rays per chunk in :class:`scenes.occlusion.Occlusion` (bounds the memory of one cast).
RAY_CHUNK = 500_000

#: Largest ``|R^T R - I|`` entry accepted for a rotation matrix given to the collision checker.
ORTHONORMAL_TOL = 1e-6

#: Candidate oversampling factor of surface landmark sampling (before rejection and spacing).
SAMPLE_OVERSAMPLE = 4

#: Upper limits that keep scenario values (and the fuzz test) from asking for absurd work.
MAX_LANDMARKS = 1_000_000
MAX_BOXES = 2_000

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

#: Largest ``| |q| - 1 |`` accepted for a rotation quaternion of a COLMAP model (images, frames,
#: rig sensors): COLMAP writes unit quaternions; a zero, non-finite or far-from-unit one is a
#: corrupt file, not a rotation.
COLMAP_QUAT_TOL = 1e-3

#: Largest PLY header (bytes, up to and including ``end_header``) the point-cloud reader parses.
PLY_MAX_HEADER_BYTES = 1 * 2**20
