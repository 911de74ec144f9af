# expect: 10: faults[0].vehicle: 'uav9' is not a vehicle of this mission (4 vehicles)
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation: {shape: row}
  - land
faults:
  - at_s: 5
    vehicle: uav9
    kind: kill
