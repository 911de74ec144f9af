# expect: 5: steps[0].takeoff.altitude_m: 500
name: corpus
vehicles: 4
steps:
  - takeoff: {altitude_m: 500}
  - land
