# The warehouse on a real map: the warehouse example's scene with a COLMAP model reconstructed from
# rendered images: `python -m scenes.reconstruction --scenario warehouse --out scenes/examples/colmap_warehouse
# --waypoints "12.5,1.5 12.5,33 16.67,33 16.67,1.5" --spacing 0.75 --matcher sequential --threads 2` flies a
# clockwise loop around the shelf row at x = 14.6 m (aisles x = 12.5 and 16.67 m, 95 640x480 views looking right
# and ahead, at the row's textured faces) and pycolmap 4.2.1 maps it with the pinhole camera fixed:
# 42 of 95 images registered (the first aisle, x = 12.5 m, y = 1.5..33 m: the turn into the cross aisle
# sees the row's end and the bare walls and breaks the chain), 8157 points, mean track length 3.41,
# mean reprojection error 0.326 px. landmarks.scale / transform: the similarity fitted to the
# survey's known camera centres (residual 14.0 mm rms over 42 images); the points lie 11.5 mm
# (median), 27.0 mm (p90) from the true surfaces (colmap_warehouse/reconstruction.json). The map covers the
# west face of the row at x = 14.6 m (and what the views see beyond); the goal's aisle is not mapped.
name: colmap_warehouse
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
  source: colmap
  path: colmap_warehouse/sparse
  min_track_length: 4              # the best-tracked 2,118 of the 8,157 points (examples stay under 3,000 landmarks)
  max_reprojection_error: 2.0
  scale: 2.4785776160975215
  transform:
    - [0.184212065201, 0.111071772157, 0.976590485549, 12.496451979986]
    - [-0.982865992993, 0.014394824071, 0.183758615736, 16.898150490394]
    - [0.00635254687, -0.99370813143, 0.111820367905, 1.303628249195]
    - [0.0, 0.0, 0.0, 1.0]
camera:
  model: pinhole
  colmap_camera_id: 1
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
