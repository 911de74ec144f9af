# expect: 7: give duration_s or until, not both
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {shape: row}
  - hold: {duration_s: 5, until: settled}
  - land
