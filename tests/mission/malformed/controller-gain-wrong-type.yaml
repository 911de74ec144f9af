# expect: 5: controller.m: expected a number
name: corpus
vehicles: 4
controller:
  m: fast
steps: [takeoff, land]
