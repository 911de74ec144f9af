# expect: 4: controller at rate_hz 20
name: corpus
vehicles: 4
controller: {kind: adrc, w0: 100}
rate_hz: 20
steps: [takeoff, land]
