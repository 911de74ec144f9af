# expect: 6: invalid YAML
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {shape: wedge, spacing_m: 3.0
  - land
