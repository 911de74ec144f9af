# expect: 7: move.to[0]: 1e+06 is out of range
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {shape: row}
  - move: {to: [1000000, 0], speed_mps: 1}
  - land
