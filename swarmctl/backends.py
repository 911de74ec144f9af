"""The one place a vehicle backend is chosen and opened: the built-in mock swarm or PX4 through MAVSDK.

Each backend module is imported only when it is opened (MAVSDK is heavy and ``swarmctl --help`` should not wait
for it); the swarm returned is an async context manager whose value has ``.vehicles``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from swarmctl.errors import ConfigError

if TYPE_CHECKING:
    from swarmctl.mission import Mission
    from swarmctl.vehicles.mavsdk import MavsdkSwarm
    from swarmctl.vehicles.mock import MockSwarm

__all__ = ["BACKENDS", "open_backend"]

BACKENDS = ("mock", "mavsdk")
"""The vehicle backends, by name."""


def open_backend(
    backend: str, urls: Sequence[str] = (), mission: Mission | None = None, *, vehicles: int | None = None
) -> MockSwarm | MavsdkSwarm:
    """The swarm that flies ``mission`` on ``backend``.

    ``mock``: the mock swarm the mission asks for (its vehicle count, spawn layout, wind, noise and seed), or,
    without a mission, ``vehicles`` mock vehicles with the default settings. ``mavsdk``: one PX4 vehicle per URL
    (up to the mission's vehicle count), in the common NED frame about the mission's origin (without one, the
    first vehicle's position at connect)."""
    if backend not in BACKENDS:
        raise ConfigError(f"backend {backend!r} is not one of {', '.join(BACKENDS)}")
    if backend == "mock":
        if mission is None:
            if vehicles is None:
                raise ConfigError("a mock swarm needs a mission or a number of vehicles")
            from swarmctl.vehicles.mock import MockSwarm

            return MockSwarm(vehicles)
        from swarmctl.vehicles.mock import mock_swarm_for

        return mock_swarm_for(mission)
    from swarmctl.frames import GeoPoint
    from swarmctl.vehicles.mavsdk import MavsdkSwarm
    from swarmctl.vehicles.mavsdk.telemetry import LEAN_ABOVE_VEHICLES, LEAN_MOTION_HZ

    if mission is None:
        return MavsdkSwarm(list(urls))
    origin = None if mission.origin is None else GeoPoint(mission.origin.lat, mission.origin.lon, mission.origin.alt)
    urls = list(urls)[: mission.vehicles]
    # A lean swarm's motion streams still come at least as often as the loop ticks.
    motion_hz = None if len(urls) <= LEAN_ABOVE_VEHICLES else max(LEAN_MOTION_HZ, mission.rate_hz)
    return MavsdkSwarm(urls, origin=origin, telemetry_rate_hz=motion_hz)
