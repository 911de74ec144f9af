# Formation changes with every default: planned transitions and the safety layer (avoidance: planned).
# From a grid spawn to a grid, a row, a wedge turned east and a column: with the paper's method
# (avoidance: paper) the first change alone brings two vehicles 0.86 m apart on the mock (the pre-flight
# check refuses it); planned, every pair stays more than 2 m apart.
name: planned-transitions
description: Grid, row, wedge and column with every default (planned avoidance)
vehicles: 4
origin: {lat: 47.397971, lon: 8.546164, alt: 488.0}
seed: 3
steps:
  - takeoff
  - formation: {shape: grid}
  - hold: {until: settled, timeout_s: 30}
  - formation: {shape: row}
  - hold: {until: settled, timeout_s: 30}
  - hold: {duration_s: 3}
  - formation: {shape: wedge, heading_deg: 90}
  - hold: {until: settled, timeout_s: 30}
  - hold: {duration_s: 3}
  - formation: {shape: column}
  - hold: {until: settled, timeout_s: 30}
  - hold: {duration_s: 3}
  - land
