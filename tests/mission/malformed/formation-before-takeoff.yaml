# expect: 5: formation before takeoff
name: corpus
vehicles: 4
steps:
  - formation: {shape: row}
  - takeoff
  - land
