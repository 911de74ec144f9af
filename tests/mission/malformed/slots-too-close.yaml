# expect: 9: slots[1]: 0.5 m from slots[0]
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation:
      slots:
        - [3, 0]
        - [3, 0.5]
        - [0, 3]
        - [0, -3]
  - land
