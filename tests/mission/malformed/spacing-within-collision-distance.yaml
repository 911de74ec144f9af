# expect: 7: within the collision distance
name: corpus
vehicles: 4
collision_distance_m: 1.0
steps:
  - takeoff
  - formation: {shape: row, spacing_m: 0.8}
  - land
