# expect: 4: repulsion.enabled: expected true or false
name: corpus
vehicles: 4
repulsion: {enabled: 'yes please'}
steps: [takeoff, land]
