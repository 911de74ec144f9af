# expect: 6: invalid YAML: expected <block end>
name: corpus
vehicles: 4
steps:
  - takeoff
 - land
