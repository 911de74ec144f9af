# expect: 7: give to or waypoints, not both
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {shape: row}
  - move: {to: [5, 0], waypoints: [[5, 5]], speed_mps: 1}
  - land
