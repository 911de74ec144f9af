# expect: 6: polar[2]: coincides with polar[0]
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {polar: [[3, 0], [3, 90], [3, 360], [3, 270]]}
  - land
