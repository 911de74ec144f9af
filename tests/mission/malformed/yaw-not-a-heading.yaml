# expect: 4: yaw: 'north' is not heading or a number of degrees
name: corpus
vehicles: 4
yaw: north
steps:
  - takeoff
  - formation: {shape: row}
  - land
