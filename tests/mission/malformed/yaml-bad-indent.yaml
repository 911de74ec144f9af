# expect: 4: invalid YAML
name: corpus
vehicles: 4
  rate_hz: 20
steps: [takeoff, land]
