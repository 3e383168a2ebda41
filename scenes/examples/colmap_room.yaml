# Planning on a real map: the room example's scene as a PLY mesh and a COLMAP model reconstructed
# from rendered images: `python -m scenes.reconstruction --scenario room --out scenes/examples/colmap_room
# --images 48 --threads 2` renders 48 640x480 views on a loop looking across the room (scenes.render: seeded
# solid texture on the textured walls), and pycolmap 4.2.1 extracts SIFT, matches exhaustively and maps
# incrementally with the pinhole camera fixed: 47 of 48 images registered, 8187 points,
# mean track length 7.78, mean reprojection error 0.233 px. The model is in COLMAP's own gauge;
# landmarks.scale and landmarks.transform are the similarity fitted to the survey's known camera centres
# (residual 13.1 mm rms over 42 images); after it the points lie 7.2 mm (median), 27.9 mm (p90)
# from the true surfaces (colmap_room/reconstruction.json). Points a few cm behind a wall are kept
# (scenes.tolerances.LANDMARK_INSIDE_TOL). Normals come from the tracks (the side each point was seen
# from) and cull back faces; the camera's intrinsics come from the model. colmap_room/descriptors.npz
# holds each point's mean SIFT descriptor.
name: colmap_room
seed: 0
scene:
  mesh: colmap_room/room.ply
  solids:                        # the furniture (a loaded mesh has no solids of its own)
    - [[3.0, 2.6, 0.0], [4.0, 3.4, 1.0]]
    - [[5.5, 4.8, 0.0], [6.5, 5.6, 0.8]]
landmarks:
  source: colmap
  path: colmap_room/sparse
  min_track_length: 10             # the best-tracked 2,630 of the 8,187 points (examples stay under 3,000 landmarks)
  max_reprojection_error: 2.0
  scale: 0.8107518641931978
  transform:
    - [0.324586752742, -0.165449596427, 0.931273252588, 5.022095516995]
    - [-0.945855901916, -0.056537788996, 0.319624922723, 2.959481916816]
    - [-0.00022968382, -0.98459631802, -0.174842894587, 1.304328849241]
    - [0.0, 0.0, 0.0, 1.0]
camera:
  model: pinhole
  colmap_camera_id: 1
  pixel_noise: 1.0
  max_range: 3.5
field:
  voxel_size: 0.25
  lower: [0.0, 0.0, 0.0]
  upper: [10.0, 6.0, 3.0]
  cull_backfaces: true
robot:
  shape: sphere
  radius: 0.2
  margin: 0.05
start:
  position: [1.0, 1.0, 1.2]
  yaw_deg: 150.0
goal:
  position: [9.0, 1.0, 1.2]
  yaw_deg: 30.0
planner:
  name: rrtstar
  space: xyz_yaw
  time_limit: 2.0
objective:
  information_weight: 1.0
  length_weight: 1.0
  metric: position_trace
