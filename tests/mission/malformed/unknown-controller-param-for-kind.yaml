# expect: 5: controller: unknown key 'w0'
name: corpus
vehicles: 4
controller: {kind: p,
  w0: 10}
steps: [takeoff, land]
