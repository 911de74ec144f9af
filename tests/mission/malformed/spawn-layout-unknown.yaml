# expect: 4: 'hex' is not a spawn layout
name: corpus
vehicles: 4
spawn: {layout: hex}
steps: [takeoff, land]
