# expect: 8: waypoints[1]: expected 2 numbers, got 3
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {shape: row}
  - move: {waypoints: [[5, 0],
      [5, 5, 5]], speed_mps: 1}
  - land
