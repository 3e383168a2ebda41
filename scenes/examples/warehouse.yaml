# Warehouse hall 25 x 50 x 6 m, six rows of shelves (three segments each), half of the shelf
# segments textured (seeded), bare walls, camera range 5 m, 1 m field voxels.
# Start and goal lie in the open end aisles; the straight line crosses the shelf rows, and the
# aisles next to textured shelves are better covered than the bare end aisles.
# The field uses the sharper harmonic visibility (degree 6, 49 numbers per voxel): the paper's
# quadratic model credits landmarks beside and behind the camera, which here are the shelves the
# robot passes closely. It also culls back faces (field.cull_backfaces): a landmark on the far
# side of a shelf does not count for a voxel on the near side.
name: warehouse
seed: 0
scene:
  builtin: warehouse
  params:
    size: [25.0, 50.0, 6.0]
    rows: 6
    segments: 3
    textured_fraction: 0.5
    seed: 3
landmarks:
  count: 3000
  min_spacing: 0.1
  textured_only: true
camera:
  model: cone
  half_fov_deg: 45.0
  max_range: 5.0
field:
  voxel_size: 1.0
  cull_backfaces: true
  visibility:
    model: harmonic
    degree: 6
robot:
  shape: sphere
  radius: 0.3
  margin: 0.1
start:
  position: [12.5, 5.0, 1.5]
  yaw_deg: 0.0
goal:
  position: [20.83, 26.0, 1.5]
  yaw_deg: 0.0
planner:
  name: rrtstar
  time_limit: 3.0
objective:
  information_weight: 5.0
trajectory:
  # No yaw-jerk penalty here: between two shelf rows the camera must turn through a blind
  # sector (every yaw between the aisle's two views sees 0-2 landmarks), and the default weight
  # (0.01) spread that turn over metres of the crossing, where localization then failed
  # (benchmarks/trajectory.py, 5 seeds: 23 failing samples pooled vs the RRT* polylines' 17;
  # without the penalty 11 vs 16 on the three seeds that fail). The yaw stays a C2 cubic
  # B-spline; its largest rate is 1.1-1.3 rad/s (0.2-0.4 with the default).
  yaw_smoothness_weight: 0.0
