# expect: 6: not a finite number
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {shape: row, spacing_m: .nan}
  - land
