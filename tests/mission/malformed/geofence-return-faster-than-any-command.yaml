# expect: 5: safety.geofence.return_speed_mps: 20 is out of range
name: corpus
vehicles: 4
safety:
  geofence: {radius_m: 100, return_speed_mps: 20}
steps:
  - takeoff
  - land
