# expect: 4: origin.lat: 95 is out of range
name: corpus
vehicles: 4
origin: {lat: 95.0, lon: 8.5, alt: 488}
steps: [takeoff, land]
