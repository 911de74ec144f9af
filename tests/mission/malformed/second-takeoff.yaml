# expect: 7: already airborne (takeoff at line 5)
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {shape: row}
  - takeoff
  - land
