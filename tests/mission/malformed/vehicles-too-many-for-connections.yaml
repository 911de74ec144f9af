# expect: 4: needs 4 vehicles but only 2 connections
# connections: 2
name: corpus
vehicles: 4
steps: [takeoff, land]
