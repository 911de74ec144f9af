# expect: 6: controller.ki
name: corpus
vehicles: 4
controller:
  kind: pid
  ki: 1e300
steps:
  - takeoff
  - land
