# expect: 6: heading_deg: expected a number
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {shape: row, heading_deg: north}
  - land
