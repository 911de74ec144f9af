# Formation keeping like Fig. 9 of the paper: four quadrotors take off from a grid, fly into a row around the
# virtual leader fixed at (0, 0), and keep it.
name: fig09-row-keeping
description: Row formation keeping around a fixed virtual leader (paper Fig. 9)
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
seed: 9
steps:
  - takeoff
  - formation: {shape: row, spacing_m: 2.5, heading_deg: 0, assignment: fixed}
  - hold: {until: settled, timeout_s: 30}
  - hold: {duration_s: 20}
  - land
