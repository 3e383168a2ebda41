# L-shaped corridor, 4 m wide, textured walls, camera range 2.5 m: the centre line is far from
# the walls, paths that hug a wall see more landmarks. The straight line start -> goal crosses
# the solid inside corner: the planner must go round it.
name: corridor_l
seed: 0
scene:
  builtin: corridor
  params:
    shape: L
    width: 4.0
    arm_length: 12.0
    height: 3.0
landmarks:
  count: 2500
  min_spacing: 0.08
  textured_only: true
camera:
  model: cone
  half_fov_deg: 45.0
  max_range: 2.5
field:
  voxel_size: 0.5
robot:
  shape: sphere
  radius: 0.2
start:
  position: [1.0, 2.0, 1.5]
  yaw_deg: 90.0
goal:
  position: [10.0, 11.0, 1.5]
  yaw_deg: 90.0
planner:
  name: rrtstar
  time_limit: 3.0
