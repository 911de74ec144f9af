"""Before PX4 lands the swarm, every offboard vehicle is sent zero velocity for LAND_BRAKE_S: PX4 starts its
Land trajectory from the last offboard setpoint, and from a formation command of about 1 m/s real PX4 SITL flew
a vehicle 6 m sideways. Mock, simulated time."""

from __future__ import annotations

import numpy as np

from swarmctl.fleet.fleet import LAND_BRAKE_S
from tests.fleet.test_fleet_batch import fly

GUSTY = """\
name: brake
vehicles: 4
spawn: {layout: row, spacing_m: 3}
wind: {gust_std: 0.5}
noise: {position_std_m: 0.05}
seed: 5
steps: [takeoff, {formation: {shape: wedge, spacing_m: 3}}, {hold: {duration_s: 8}}, land]
"""


def test_the_last_setpoints_before_land_are_zero_and_the_formation_commands_before_them_were_not(tmp_path):
    code, summary, rows = fly(tmp_path, "brake", GUSTY)
    assert code == 0, summary["error"]
    events = {e["kind"]: e["t_s"] for e in summary["events"]}
    assert events["land"] - events["brake"] >= LAND_BRAKE_S - 1e-6

    def commands(start: float, end: float) -> np.ndarray:  # ticks.csv and the events share one clock
        return np.array([[float(r[f"cmd_{a}"]) for a in "xyz"] for r in rows if start < float(r["t_s"]) <= end])

    braking = commands(events["brake"], events["land"])
    assert len(braking) >= 4 * 8 and np.all(braking == 0.0)
    # ... while just before the brake the formation was still being flown against gusts and noise
    flying = commands(events["brake"] - 2.0, events["brake"] - 0.1)
    assert np.abs(flying).max() > 0.05
    assert summary["all_landed"] and summary["collisions"] == 0
