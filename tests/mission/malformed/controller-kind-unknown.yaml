# expect: 4: 'lqr' is not a controller kind
name: corpus
vehicles: 4
controller: {kind: lqr}
steps: [takeoff, land]
