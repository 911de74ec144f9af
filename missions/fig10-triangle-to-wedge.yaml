# Formation transformation like Fig. 10 of the paper: triangle -> wedge with the virtual leader fixed at (0, 0),
# without the virtual repulsion. The paths of the vehicles do not cross: no collision is expected.
name: fig10-triangle-to-wedge
description: Triangle to wedge without repulsion, no collision (paper Fig. 10)
vehicles: 4
rate_hz: 20
altitude_m: 5.0
leader: [0.0, 0.0]
controller: {kind: adrc}
avoidance: paper        # the paper's method exactly: eq. 17-19, unplanned steps
repulsion: {enabled: false}
collision_distance_m: 1.0
settle: {tolerance_m: 0.3, dwell_s: 1.0}
spawn: {layout: row, spacing_m: 3.0}   # in slot order: no paths cross on the way to the first formation
seed: 10
steps:
  - takeoff
  - formation: {shape: triangle, spacing_m: 2.5, heading_deg: 0, assignment: fixed}
  - hold: {until: settled, timeout_s: 30}
  - hold: {duration_s: 3}
  - formation: {shape: wedge, spacing_m: 2.5, heading_deg: 0, assignment: fixed}
  - hold: {until: settled, timeout_s: 30}
  - hold: {duration_s: 5}
  - land
