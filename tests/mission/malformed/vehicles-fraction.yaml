# expect: 3: vehicles: expected an integer
name: corpus
vehicles: 2.5
steps: [takeoff, land]
