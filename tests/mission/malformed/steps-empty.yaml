# expect: 4: steps: the list is empty
name: corpus
vehicles: 4
steps: []
