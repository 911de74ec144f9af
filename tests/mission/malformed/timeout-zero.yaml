# expect: 4: timeouts.connect_s: 0 is out of range
name: corpus
vehicles: 4
timeouts: {connect_s: 0}
steps: [takeoff, land]
