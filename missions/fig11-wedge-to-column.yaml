# Formation transformation like Fig. 11 of the paper: wedge -> column with a fixed vehicle-to-slot assignment
# and the virtual repulsion disabled. Two vehicles fly through the same place at the same time: this mission
# is expected to report a collision (that is what it demonstrates).
name: fig11-wedge-to-column
description: Wedge to column without repulsion, collision expected (paper Fig. 11)
vehicles: 4
rate_hz: 20
altitude_m: 5.0
leader: [0.0, 0.0]
controller: {kind: adrc}
avoidance: paper        # the paper's method exactly: eq. 17-19, unplanned steps
expect_collisions: true # the collision is what it demonstrates: it does not fail the flight
repulsion: {enabled: false}
collision_distance_m: 1.0
settle: {tolerance_m: 0.3, dwell_s: 1.0}
spawn: {layout: row, spacing_m: 3.0}   # in slot order: no paths cross on the way to the first formation
seed: 11
steps:
  - takeoff
  - formation: {shape: wedge, spacing_m: 2.5, heading_deg: 0, assignment: fixed}
  - hold: {until: settled, timeout_s: 30}
  - hold: {duration_s: 3}
  - formation: {shape: column, spacing_m: 2.5, heading_deg: 0, assignment: fixed}
  - hold: {until: settled, timeout_s: 30}
  - hold: {duration_s: 5}
  - land
