# expect: 6: spacing applies to named shapes only
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {slots: [[3, 0], [0, 3], [-3, 0], [0, -3]], spacing_m: 2}
  - land
