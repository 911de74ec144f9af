# expect: 10: slots[2]: coincides with slots[0]
name: corpus
vehicles: 4
steps:
  - takeoff
  - formation:
      slots:
        - [3, 0]
        - [0, 3]
        - [3.0, 0.0]
        - [0, -3]
  - land
