# expect: 6: a step has exactly one step name, got 2 (formation, hold)
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {shape: row}
    hold: {duration_s: 5}
  - land
