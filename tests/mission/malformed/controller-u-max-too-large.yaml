# expect: 5: controller.u_max_xy
name: corpus
vehicles: 4
controller:
  u_max_xy: 1e9
steps:
  - takeoff
  - land
