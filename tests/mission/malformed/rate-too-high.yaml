# expect: 4: rate_hz: 100 is out of range
name: corpus
vehicles: 4
rate_hz: 100
steps: [takeoff, land]
