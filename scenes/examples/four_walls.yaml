# Paper Fig. 3, four walls: all walls textured, open top, camera range 3.5 m.
# The diagonal through the room centre (5 m from every wall) is poorly covered; paths along the
# walls are not.
name: four_walls
seed: 0
scene:
  builtin: four_walls
  params:
    size: [10.0, 10.0, 3.0]
landmarks:
  count: 2000
  min_spacing: 0.08
  textured_only: true
camera:
  model: cone
  half_fov_deg: 45.0
  max_range: 3.5
field:
  voxel_size: 0.5
robot:
  shape: sphere
  radius: 0.2
start:
  position: [2.0, 2.0, 1.5]
  yaw_deg: 200.0
goal:
  position: [8.0, 8.0, 1.5]
  yaw_deg: 45.0
planner:
  name: rrtstar
  time_limit: 2.0
