# expect: 7: timeout_s: applies only to until: settled
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {shape: row}
  - hold: {duration_s: 5, timeout_s: 10}
  - land
