# expect: 4: origin: missing required key 'alt'
name: corpus
vehicles: 4
origin: {lat: 47.4, lon: 8.5}
steps: [takeoff, land]
