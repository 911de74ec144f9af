"""Every shipped mission flown through real MAVSDK against `swarmctl sim` gives the mock backend's verdicts.

The simulator runs as its own process (like PX4 SITL instances would), the flight goes through the CLI with one
`--connect` URL per vehicle, in real time. The verdicts compared: every formation settled, collisions (the
Fig. 11 crash and no other), all landed.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from swarmctl.cli import main
from swarmctl.mission import load_mission
from swarmctl.sim.swarm import free_udp_port_block

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = sorted((ROOT / "missions").glob("*.yaml"))

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]


def start_sim(mission_path: Path, base: int) -> subprocess.Popen[str]:
    mission = load_mission(mission_path)
    wind = ",".join(f"{w:g}" for w in mission.wind.mean)
    cmd = [
        sys.executable, "-m", "swarmctl.sim", "--vehicles", str(mission.vehicles), "--base-port", str(base),
        "--local-base-port", "0", "--layout", mission.spawn_layout, "--spacing", f"{mission.spawn_spacing_m:g}",
        "--wind", wind, "--gust-std", f"{mission.wind.gust_std:g}", "--seed", str(mission.seed),
        "--param", "COM_OBL_RC_ACT=5",
    ]
    return subprocess.Popen(
        cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )


def verdicts(summary: dict) -> dict:
    formations = [s for s in summary["steps"] if s["kind"] == "formation"]
    return {
        "outcome": summary["outcome"],
        "all_settled": all(s["t_settled_s"] is not None for s in formations),
        "collided": summary["collisions"] > 0,
        "all_landed": summary["all_landed"],
    }


@pytest.mark.parametrize("mission", MISSIONS, ids=lambda p: p.stem)
def test_mission_over_mavsdk_matches_the_mock(tmp_path, mission):
    assert main(["fly", str(mission), "--speed", "max", "--quiet", "--summary", str(tmp_path / "mock.json")]) == 0
    expected = verdicts(json.loads((tmp_path / "mock.json").read_text()))

    n = load_mission(mission).vehicles
    base = free_udp_port_block(n, host="0.0.0.0")
    sim = start_sim(mission, base)
    try:
        time.sleep(0.5)
        assert sim.poll() is None, sim.stderr.read() if sim.stderr else ""
        connect = [arg for k in range(n) for arg in ("--connect", f"udpin://0.0.0.0:{base + k}")]
        code = main(["fly", str(mission), *connect, "--quiet", "--summary", str(tmp_path / "px4.json")])
    finally:
        sim.send_signal(signal.SIGTERM)
        sim.communicate(timeout=20)
    summary = json.loads((tmp_path / "px4.json").read_text())
    assert code == 0, summary.get("error")
    assert summary["backend"] == "mavsdk"
    assert verdicts(summary) == expected
    assert summary["loop"]["ticks"] > 100
