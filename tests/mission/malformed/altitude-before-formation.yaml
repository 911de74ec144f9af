# expect: 6: altitude before any formation step
name: corpus
vehicles: 4
steps:
  - takeoff
  - altitude: {altitude_m: 8}
  - land
