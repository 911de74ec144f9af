# expect: 4: wind.mean: expected 3 numbers, got 2
name: corpus
vehicles: 4
wind: {mean: [1.0, 0.0]}
steps: [takeoff, land]
