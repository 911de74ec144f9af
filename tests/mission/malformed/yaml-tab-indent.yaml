# expect: 5: invalid YAML
name: corpus
vehicles: 4
steps:
	- takeoff
	- land
