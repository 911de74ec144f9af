# expect: 6: steps[1].land: unknown key 'altitude_m'; allowed: no keys
name: corpus
vehicles: 4
steps:
  - takeoff
  - land: {altitude_m: 0}
