# Planning on a map made elsewhere: the room example's scene as a PLY mesh and a COLMAP model
# of a simulated survey (90 pinhole images on a loop, occlusion by the scene, 0.5 px noise,
# triangulated tracks), both written by `python -m scenes.survey --out scenes/examples/colmap_room`.
# The model is in its own gauge (rotated, scaled by 0.5, translated); landmarks.scale and
# landmarks.transform map it back to the mesh's metric frame. Normals come from the tracks (the
# side each point was seen from) and cull back faces; the camera's intrinsics come from the model.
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
  min_track_length: 3
  max_reprojection_error: 2.0
  scale: 2.0
  transform:
    - [0.782755554325, 0.548798866964, -0.293451096084, -9.048791493712]
    - [-0.481954422141, 0.832888887942, 0.272058882085, 21.322938387967]
    - [0.393717763319, -0.071525547616, 0.916444443971, -16.865695094074]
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
