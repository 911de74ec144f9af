# expect: 7: 'setled' is not a hold condition (did you mean 'settled'?)
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {shape: row}
  - hold: {until: setled}
  - land
