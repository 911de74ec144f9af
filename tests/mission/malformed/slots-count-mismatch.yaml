# expect: 6: 3 slots for 4 vehicles
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {slots: [[3, 0], [0, 3], [-3, 0]]}
  - land
