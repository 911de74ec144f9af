# A tour of the paper's four formations (row, column, triangle, wedge) while the virtual leader moves around a
# 12 m square. Each transformation uses the optimal vehicle-to-slot assignment, and the virtual repulsion is on.
name: tour
description: Row, column, triangle and wedge with a moving virtual leader
vehicles: 4
rate_hz: 20
altitude_m: 5.0
leader: [0.0, 0.0]
controller: {kind: adrc}
repulsion: {enabled: true, gain: 3.0, safe_distance_m: 2.2, max_speed_mps: null, horizontal_only: true}
collision_distance_m: 1.0
settle: {tolerance_m: 0.3, dwell_s: 1.0}
seed: 1
steps:
  - takeoff
  - formation: {shape: row, spacing_m: 2.5, heading_deg: 0, assignment: optimal}
  - hold: {until: settled, timeout_s: 30}
  - hold: {duration_s: 3}   # hold the formation: the RMS error after settling is measured over this
  - move: {to: [12.0, 0.0], speed_mps: 1.0}
  - hold: {until: settled, timeout_s: 20}
  - formation: {shape: column, spacing_m: 2.5, heading_deg: 90, assignment: optimal}
  - hold: {until: settled, timeout_s: 30}
  - hold: {duration_s: 3}   # hold the formation: the RMS error after settling is measured over this
  - move: {to: [12.0, 12.0], speed_mps: 1.0}
  - hold: {until: settled, timeout_s: 20}
  - formation: {shape: triangle, spacing_m: 2.5, heading_deg: 180, assignment: optimal}
  - hold: {until: settled, timeout_s: 30}
  - hold: {duration_s: 3}   # hold the formation: the RMS error after settling is measured over this
  - move: {waypoints: [[6.0, 12.0], [0.0, 12.0]], speed_mps: 1.0}
  - hold: {until: settled, timeout_s: 20}
  - formation: {shape: wedge, spacing_m: 2.5, heading_deg: 270, assignment: optimal}
  - hold: {until: settled, timeout_s: 30}
  - hold: {duration_s: 3}   # hold the formation: the RMS error after settling is measured over this
  - move: {to: [0.0, 0.0], speed_mps: 1.0}
  - hold: {until: settled, timeout_s: 20}
  - land
