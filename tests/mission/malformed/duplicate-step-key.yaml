# expect: 7: steps[1].formation.shape: duplicate key (first given at line 6)
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {shape: wedge,
      shape: row}
  - land
