# expect: 7: missing required key 'speed_mps'
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {shape: row}
  - move: {to: [5, 0]}
  - land
