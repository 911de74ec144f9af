# Formation transformation like Fig. 12 of the paper: the same wedge -> column as Fig. 11 (fixed assignment),
# now with the virtual repulsion of eq. 17-19. The vehicles push each other apart when closer than
# safe_distance_m: no collision is expected.
name: fig12-wedge-to-column-repulsion
description: Wedge to column with virtual repulsion, no collision (paper Fig. 12)
vehicles: 4
rate_hz: 20
altitude_m: 5.0
leader: [0.0, 0.0]
controller: {kind: adrc}
avoidance: paper        # the paper's method exactly: eq. 17-19, unplanned steps
repulsion: {enabled: true, gain: 3.0, safe_distance_m: 2.2, max_speed_mps: null, horizontal_only: true}
collision_distance_m: 1.0
settle: {tolerance_m: 0.3, dwell_s: 1.0}
spawn: {layout: row, spacing_m: 3.0}   # in slot order: no paths cross on the way to the first formation
seed: 12
steps:
  - takeoff
  - formation: {shape: wedge, spacing_m: 2.5, heading_deg: 0, assignment: fixed}
  - hold: {until: settled, timeout_s: 30}
  - hold: {duration_s: 3}
  - formation: {shape: column, spacing_m: 2.5, heading_deg: 0, assignment: fixed}
  - hold: {until: settled, timeout_s: 40}
  - hold: {duration_s: 5}
  - land
