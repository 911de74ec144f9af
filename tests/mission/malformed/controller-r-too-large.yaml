# expect: 6: controller.r
name: corpus
vehicles: 4
controller:
  kind: adrc
  r: 1e300
steps:
  - takeoff
  - land
