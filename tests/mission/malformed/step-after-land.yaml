# expect: 7: a step after land (line 6)
name: corpus
vehicles: 4
steps:
  - takeoff
  - land
  - hold: {duration_s: 5}
