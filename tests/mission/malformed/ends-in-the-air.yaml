# expect: 7: the mission ends in the air
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {shape: row}
  - move: {to: [5, 0], speed_mps: 1}
