# Paper Fig. 3, two walls: textured walls at y = 0 and y = 8, camera range 6 m.
# Whether the camera sees landmarks depends on where it looks: from 1-2 m off one wall, looking
# at the other (more than 6 m away) it sees nothing. Start and goal face their walls from 1 m;
# a path that keeps a wall in view exists (it turns from one wall to the other midway, where
# both are in range). The harmonic field visibility (degree 6) does not credit the wall behind
# the camera, as the paper's quadratic does; information weight 3.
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
  visibility:
    model: harmonic
    degree: 6
robot:
  shape: sphere
  radius: 0.2
start:
  position: [1.0, 1.0, 1.5]
  yaw_deg: -90.0
goal:
  position: [11.0, 7.0, 1.5]
  yaw_deg: 90.0
planner:
  name: rrtstar
  time_limit: 2.0
objective:
  information_weight: 3.0
