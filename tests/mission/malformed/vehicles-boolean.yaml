# expect: 3: got the boolean true
name: corpus
vehicles: yes
steps: [takeoff, land]
