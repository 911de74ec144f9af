# expect: 4: repulsion.gain: 0 is out of range
name: corpus
vehicles: 4
repulsion: {enabled: true, gain: 0}
steps: [takeoff, land]
