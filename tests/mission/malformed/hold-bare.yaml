# expect: 7: steps[2].hold: needs parameters
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {shape: row}
  - hold
  - land
