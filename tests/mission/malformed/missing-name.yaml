# expect: 2: missing required key 'name'
vehicles: 4
steps: [takeoff, land]
