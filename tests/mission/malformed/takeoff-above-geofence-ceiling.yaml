# expect: 7: steps[0].takeoff: 30 m is above the geofence ceiling (20 m)
name: corpus
vehicles: 4
safety:
  geofence: {radius_m: 100, ceiling_m: 20}
steps:
  - takeoff: {altitude_m: 30}
  - land
