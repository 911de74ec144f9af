# expect: 3: did you mean 'vehicles'
name: corpus
vehicle: 4
steps: [takeoff, land]
