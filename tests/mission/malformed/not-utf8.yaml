# expect: 3: not valid UTF-8
name: corpus
description: café
vehicles: 4
steps: [takeoff, land]
