# expect: 6: controller.alpha
name: corpus
vehicles: 4
controller:
  kind: adrc
  alpha: 1.5
steps: [takeoff, land]
