# expect: 6: steps[1].formation.shape: a formation needs
name: corpus
vehicles: 1
steps:
  - takeoff
  - formation: {shape: triangle}
  - land
