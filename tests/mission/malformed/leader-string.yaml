# expect: 4: leader: expected a list
name: corpus
vehicles: 4
leader: origin
steps: [takeoff, land]
