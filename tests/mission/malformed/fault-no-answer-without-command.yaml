# expect: 8: faults[0]: a no_answer fault needs a command
name: corpus
vehicles: 4
steps:
  - takeoff
  - land
faults:
  - {at_s: 5, vehicle: 2, kind: no_answer, times: 2}
