# expect: 6: move before any formation step
name: corpus
vehicles: 4
steps:
  - takeoff
  - move: {to: [5, 0], speed_mps: 1}
  - land
