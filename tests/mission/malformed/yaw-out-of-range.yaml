# expect: 4: yaw: 400 is out of range
name: corpus
vehicles: 4
yaw: 400
steps:
  - takeoff
  - formation: {shape: row}
  - land
