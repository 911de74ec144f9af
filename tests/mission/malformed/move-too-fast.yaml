# expect: 7: speed_mps: 50 is out of range
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {shape: row}
  - move: {to: [5, 0], speed_mps: 50}
  - land
