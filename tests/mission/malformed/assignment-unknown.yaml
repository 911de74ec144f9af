# expect: 6: 'optimum' is not an assignment (did you mean 'optimal'?)
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {shape: column, assignment: optimum}
  - land
