# expect: 6: 'wege' is not a formation (did you mean 'wedge'?)
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {shape: wege, spacing_m: 3.0}
  - land
