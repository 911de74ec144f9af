# expect: 10: faults[0].vehicle: 7 is not a vehicle of this mission (4 vehicles)
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {shape: row}
  - land
faults:
  - at_s: 5
    vehicle: 7
    kind: kill
