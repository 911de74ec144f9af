# expect: 4: steps: expected a list
name: corpus
vehicles: 4
steps: takeoff
