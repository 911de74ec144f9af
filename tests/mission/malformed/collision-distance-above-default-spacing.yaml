# expect: 4: collision_distance_m: 5 m is not below the spawn spacing
name: corpus
vehicles: 4
collision_distance_m: 5
spawn: {layout: row}
steps: [takeoff, land]
