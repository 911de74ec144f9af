# expect: 3: vehicles: expected an integer, got the string 'four'
name: corpus
vehicles: four
steps: [takeoff, land]
