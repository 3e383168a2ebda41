# Y-shaped corridor (stem along -x, branches at +-60 deg), 4 m wide, textured walls, camera
# range 2.5 m. Start on the stem, goal on the left branch: the straight line crosses the solid
# wedge between them, and the junction's open centre is far from every wall.
name: corridor_y
seed: 0
scene:
  builtin: corridor
  params:
    shape: Y
    width: 4.0
    arm_length: 10.0
    height: 3.0
    branch_angle_deg: 60.0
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
  position: [-8.0, 0.0, 1.5]
  yaw_deg: 150.0
goal:
  position: [4.0, 6.9, 1.5]
  yaw_deg: 60.0
planner:
  name: rrtstar
  time_limit: 3.0
