# expect: 6: timeouts.land_s: 90 s is too short to land from 120 m
name: corpus
vehicles: 4
altitude_m: 120
timeouts:
  land_s: 90
steps:
  - takeoff
  - land
