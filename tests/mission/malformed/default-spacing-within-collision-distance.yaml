# expect: 8: spacing_m: 3 m (the default) puts neighbouring slots within the collision
name: corpus
vehicles: 4
collision_distance_m: 3.5
spawn: {spacing_m: 4}
steps:
  - takeoff
  - formation: {shape: grid}
  - land
