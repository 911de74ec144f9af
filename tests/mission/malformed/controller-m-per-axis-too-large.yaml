# expect: 5: controller.m[2]
name: corpus
vehicles: 4
controller:
  m: [1, 1, 1e300]
steps:
  - takeoff
  - land
