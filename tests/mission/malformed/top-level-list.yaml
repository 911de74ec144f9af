# expect: 2: expected a mapping
- takeoff
- land
