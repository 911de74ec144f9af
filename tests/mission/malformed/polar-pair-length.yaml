# expect: 6: polar[1]: expected 2 numbers, got 1
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {polar: [[3, 0], [3], [3, 180], [3, 270]]}
  - land
