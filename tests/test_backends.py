"""backends.open_backend: the one place a backend is chosen and opened."""

from __future__ import annotations

import pytest

from swarmctl.backends import BACKENDS, open_backend
from swarmctl.errors import ConfigError
from swarmctl.frames import GeoPoint
from swarmctl.mission import parse_mission
from swarmctl.vehicles.mavsdk import MavsdkSwarm, px4_sitl_urls
from swarmctl.vehicles.mock import MockSwarm

MISSION = "name: two\nvehicles: 2\norigin: {lat: 47.397742, lon: 8.545594, alt: 488.0}\nsteps:\n  - takeoff\n  - land\n"


def test_the_backends_are_mock_and_mavsdk() -> None:
    assert BACKENDS == ("mock", "mavsdk")
    with pytest.raises(ConfigError, match="'px4' is not one of mock, mavsdk"):
        open_backend("px4")


def test_the_mock_backend_is_the_swarm_the_mission_asks_for() -> None:
    swarm = open_backend("mock", (), parse_mission(MISSION, source="<two>"))
    assert isinstance(swarm, MockSwarm) and len(swarm.vehicles) == 2
    assert isinstance(open_backend("mock", vehicles=3), MockSwarm)
    with pytest.raises(ConfigError, match="a mission or a number of vehicles"):
        open_backend("mock")


def test_the_mavsdk_backend_flies_one_vehicle_per_url_about_the_mission_origin() -> None:
    swarm = open_backend("mavsdk", px4_sitl_urls(3), parse_mission(MISSION, source="<two>"))
    assert isinstance(swarm, MavsdkSwarm)
    assert [v.url for v in swarm.vehicles] == px4_sitl_urls(2)
    assert swarm.origin == GeoPoint(47.397742, 8.545594, 488.0)
    assert open_backend("mavsdk", px4_sitl_urls(1)).origin is None


def test_a_large_mavsdk_swarm_asks_for_its_motion_streams_at_least_at_the_loop_rate() -> None:
    def mission(n: int, rate_hz: float) -> str:
        return f"name: big\nvehicles: {n}\nrate_hz: {rate_hz}\nsteps:\n  - takeoff\n  - land\n"

    small = open_backend("mavsdk", px4_sitl_urls(10), parse_mission(mission(10, 50), source="<10>"))
    assert small.stream_rates == {}  # PX4's own rates
    lean = open_backend("mavsdk", px4_sitl_urls(20), parse_mission(mission(20, 20), source="<20>"))
    assert lean.stream_rates["position"] == 20.0  # GLOBAL_POSITION_INT: position and velocity
    assert lean.stream_rates["position_velocity_ned"] == 1.0  # LOCAL_POSITION_NED, not read
    fast = open_backend("mavsdk", px4_sitl_urls(20), parse_mission(mission(20, 50), source="<20>"))
    assert fast.stream_rates["position"] == 50.0
    assert fast.stream_rates["position_velocity_ned"] == 1.0
    assert fast.stream_rates["attitude_euler"] == 1.0
