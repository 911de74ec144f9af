# expect: 4: duplicate key (first given at line 3)
name: corpus
vehicles: 4
vehicles: 6
steps: [takeoff, land]
