# expect: 6: did you mean 'spacing_m'
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {shape: wedge, spacing: 3.0}
  - land
