# expect: 5: spawn.spacing_m: 0.5 m would start vehicles within the collision distance
name: corpus
vehicles: 4
collision_distance_m: 1.0
spawn: {layout: row, spacing_m: 0.5}
steps: [takeoff, land]
