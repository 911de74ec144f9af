# expect: 7: steps[2]: 'hoover' is not a step
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {shape: row}
  - hoover: {duration_s: 5}
  - land
