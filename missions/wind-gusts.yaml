# Row formation keeping under a steady 1 m/s wind blowing east (along the row) with gusts. The wind is the
# "total disturbance" f(t) of the paper's eq. 3: the extended state observer estimates it and the controller
# cancels it, so the formation stays in place. Wind and noise apply to simulated backends only.
name: wind-gusts
description: Row formation keeping under 1 m/s wind and gusts
vehicles: 4
rate_hz: 20
altitude_m: 5.0
leader: [0.0, 0.0]
controller: {kind: adrc}
repulsion: {enabled: true, gain: 3.0, safe_distance_m: 2.2, max_speed_mps: null, horizontal_only: true}
collision_distance_m: 1.0
settle: {tolerance_m: 0.4, dwell_s: 1.0}
spawn: {layout: row, spacing_m: 3.0}   # in slot order: no paths cross on the way to the first formation
wind: {mean: [0.0, 1.0, 0.0], gust_std: 0.3, gust_tau_s: 2.0}
noise: {position_std_m: 0.02}
seed: 42
steps:
  - takeoff
  - formation: {shape: row, spacing_m: 2.5, heading_deg: 0, assignment: fixed}
  - hold: {until: settled, timeout_s: 40}
  - hold: {duration_s: 30}
  - land
