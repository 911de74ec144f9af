# expect: 6: safety.near_miss_m: 0.8 m is not above the collision distance (1 m); allowed: a distance > collision_distance_m (1 m)
name: corpus
vehicles: 4
collision_distance_m: 1.0
safety:
  near_miss_m: 0.8
steps: [takeoff, land]
