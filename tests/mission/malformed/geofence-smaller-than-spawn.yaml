# expect: 5: safety.geofence: 2 of the 2 spawn points lie outside it
name: corpus
vehicles: 2
spawn: {layout: row, spacing_m: 3}
safety: {geofence: {radius_m: 1, ceiling_m: 30}}
steps: [takeoff, land]
