# expect: 4: seed: -1 is out of range
name: corpus
vehicles: 4
seed: -1
steps: [takeoff, land]
