# expect: 3: vehicles: 0 is out of range
name: corpus
vehicles: 0
steps: [takeoff, land]
