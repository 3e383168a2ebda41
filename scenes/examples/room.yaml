# Box room, north (y = 6), west and east walls textured, two furniture boxes.
# Start and goal face the textured west / east walls; the straight line start -> goal runs along
# the bare south wall, out of camera range (3.5 m) of the north wall; a detour to y ~ 3-4 keeps it
# in view.
name: room
seed: 0
scene:
  builtin: room
  params:
    size: [10.0, 6.0, 3.0]
    textured_walls: [north, west, east]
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
  max_range: 3.5
field:
  voxel_size: 0.25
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
