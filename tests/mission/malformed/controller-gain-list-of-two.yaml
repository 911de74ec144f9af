# expect: 4: controller.w0: expected 3 numbers, got 2
name: corpus
vehicles: 4
controller: {w0: [4, 4]}
steps: [takeoff, land]
