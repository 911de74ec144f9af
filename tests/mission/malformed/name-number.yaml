# expect: 2: name: expected a string
name: 42
vehicles: 4
steps: [takeoff, land]
