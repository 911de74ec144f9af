"""The simulator process the studies fly against: waited for until it serves, and a failed start says why."""

from __future__ import annotations

import pytest

from swarmctl.errors import BackendError
from swarmctl.study.sim_process import SimProcess


def test_a_started_simulator_is_serving_and_stops() -> None:
    with SimProcess(2, ["--layout", "row", "--spacing", "3"]) as sim:
        assert sim.proc.poll() is None and sim.exit_note() == ""
        assert f"127.0.0.1:{sim.base_port}..{sim.base_port + 1}" in sim.tail()
    assert sim.proc.returncode is not None and not sim.output.exists()


def test_a_simulator_that_cannot_start_says_why() -> None:
    with pytest.raises(BackendError) as caught:
        SimProcess(2, ["--layout", "spiral"])
    message = str(caught.value)
    assert message.startswith("swarmctl sim exited with code 2 before serving: ")
    assert "spiral" in message and "\n" not in message


def test_a_random_mission_with_a_westerly_wind_starts_its_simulator() -> None:
    """A wind whose first component is negative used to read as an option, so the simulator never started."""
    from swarmctl.study.random_missions.fly import _start_sim
    from swarmctl.study.random_missions.generate import MAVSDK_VEHICLES, generate

    draw = generate(1, 12, MAVSDK_VEHICLES)
    assert draw.wind_mean is not None and draw.wind_mean[0] < 0
    with _start_sim(draw) as sim:
        assert sim.exit_note() == ""
