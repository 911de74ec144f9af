# expect: 6: no shape given
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {spacing_m: 3}
  - land
