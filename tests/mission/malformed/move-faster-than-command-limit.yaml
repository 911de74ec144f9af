# expect: 9: faster than the controller's command limit u_max_xy
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {shape: row}
  - move:
      to: [100, 0]
      speed_mps: 12
  - land
