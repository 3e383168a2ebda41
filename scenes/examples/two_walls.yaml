# Paper Fig. 3, two walls: textured walls at y = 0 and y = 8, camera range 4.5 m.
# Every point between the walls has landmarks in range, but only while the camera faces a wall:
# looking down the corridor (along x) from its middle, the camera sees nothing. The straight
# line, turning from the start's heading to the goal's, has such a blind stretch; a path that
# keeps a wall in view does not.
name: two_walls
seed: 0
scene:
  builtin: two_walls
  params:
    length: 12.0
    width: 8.0
    height: 3.0
landmarks:
  count: 2000
  min_spacing: 0.08
  textured_only: true
camera:
  model: cone
  half_fov_deg: 45.0
  max_range: 6.0
field:
  voxel_size: 0.5
robot:
  shape: sphere
  radius: 0.2
start:
  position: [1.0, 2.0, 1.5]
  yaw_deg: -60.0
goal:
  position: [11.0, 6.0, 1.5]
  yaw_deg: 60.0
planner:
  name: rrtstar
  time_limit: 2.0
objective:
  information_weight: 3.0
