# expect: 2: missing required key 'steps'
name: corpus
vehicles: 4
