# expect: 3: tag
name: corpus
vehicles: !!python/object:os.system 4
steps: [takeoff, land]
