# expect: 4: altitude_m: -5 is out of range
name: corpus
vehicles: 4
altitude_m: -5
steps: [takeoff, land]
