# Box room, only the north wall (y = 6) textured, two furniture boxes.
# The straight line start -> goal runs along the bare south wall, out of camera range of the
# textured wall; a detour to y ~ 4 keeps the textured wall in view.
name: room
seed: 0
scene:
  builtin: room
  params:
    size: [8.0, 6.0, 3.0]
    textured_walls: [north]
    furniture_boxes:
      - [[3.0, 2.6, 0.0], [4.0, 3.4, 1.0]]
      - [[5.5, 4.8, 0.0], [6.5, 5.6, 0.8]]
    furniture_textured: false
landmarks:
  source: surface
  count: 1500
  min_spacing: 0.08
  textured_only: true
camera:
  model: cone
  half_fov_deg: 45.0
  pixel_noise: 1.0
  focal_length_px: 300.0
  max_range: 4.0
field:
  voxel_size: 0.25
  kernel: trace
robot:
  shape: sphere
  radius: 0.2
  margin: 0.05
start:
  position: [1.0, 1.0, 1.2]
  yaw_deg: 0.0
goal:
  position: [7.0, 1.0, 1.2]
  yaw_deg: 0.0
planner:
  name: rrtstar
  space: xyz_yaw
  time_limit: 2.0
objective:
  information_weight: 1.0
  length_weight: 1.0
  metric: trace
