# expect: 6: spacing_m: -3 is out of range
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {shape: wedge, spacing_m: -3}
  - land
