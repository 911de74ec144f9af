"""Real PX4 SITL: fig12, the tour and planned-transitions on 4 headless SIH instances, from the missions' own spawn.

Runs only where ``PX4_DIR`` points at a PX4-Autopilot build (``../shared/px4/build/README.md``); CI has none.
Each flight takes about a minute of real time.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from swarmctl.study.fidelity import fly_backend

PX4_DIR = os.environ.get("PX4_DIR")
pytestmark = [
    pytest.mark.slow,
    pytest.mark.timeout(600),
    pytest.mark.skipif(
        not PX4_DIR or not (Path(PX4_DIR) / "build/px4_sitl_default/bin/px4").exists(),
        reason="real PX4 SITL tests need PX4_DIR set to a PX4-Autopilot with build/px4_sitl_default built",
    ),
]


@pytest.mark.parametrize("mission", ["fig12-wedge-to-column-repulsion", "tour", "planned-transitions"])
def test_mission_on_real_px4_keeps_the_papers_verdict(tmp_path: Path, mission: str) -> None:
    figures = fly_backend("px4", mission, tmp_path, 0.0, Path(str(PX4_DIR)))
    assert figures.outcome == "completed"
    assert figures.collisions == 0  # fig12: the repulsion prevents the fig11 collision
    assert all(s is not None for s in figures.settle_s), figures.settle_s
    assert all(r is not None and r <= 0.1 for r in figures.rms_m), figures.rms_m
    if mission != "fig12-wedge-to-column-repulsion":
        assert all(o is not None and o <= 0.3 for o in figures.overshoot_m), figures.overshoot_m
    if mission == "planned-transitions":
        # Planned with every default: every pair stays far outside the collision distance, not just outside it.
        assert figures.min_separation_m is not None and figures.min_separation_m >= 1.5
