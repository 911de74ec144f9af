"""The one vehicle interface every backend implements (mock, MAVSDK), and its telemetry snapshot.

A backend knows nothing of formations. The fleet drives vehicles only through :class:`Vehicle`:

- ``await connect(timeout_s)``: open the link and wait until the vehicle is ready to arm (heartbeat seen,
  position estimate good); raises :class:`~swarmctl.errors.ConnectError` naming the vehicle.
- ``await arm()``, ``await takeoff(altitude_m)`` (returns once the climb has ended and the vehicle holds),
  ``await start_offboard()`` (refused unless setpoints are already streaming), ``await stop_offboard()``
  (the vehicle holds), ``await set_velocity_ned(v_ned, yaw_deg)``, ``await hold()``, ``await land()`` (returns
  once the command is accepted; watch ``telemetry.landed``), ``await disconnect()``.
- ``telemetry``: the latest :class:`Telemetry`, always available without awaiting.

Every awaited call is bounded by a timeout inside the backend and raises a
:class:`~swarmctl.errors.BackendError` subclass on failure. Positions and velocities are in the swarm's common
NED frame (metres, origin = the mission origin), never a vehicle's own local frame.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

__all__ = ["FlightMode", "LandedState", "Telemetry", "Vehicle"]


class FlightMode(enum.Enum):
    """The PX4 flight modes a ground station distinguishes (MAVSDK's names)."""

    UNKNOWN = "UNKNOWN"
    READY = "READY"
    HOLD = "HOLD"  # AUTO.LOITER
    TAKEOFF = "TAKEOFF"  # AUTO.TAKEOFF
    OFFBOARD = "OFFBOARD"
    LAND = "LAND"  # AUTO.LAND
    RETURN_TO_LAUNCH = "RETURN_TO_LAUNCH"  # AUTO.RTL
    POSCTL = "POSCTL"
    MANUAL = "MANUAL"


class LandedState(enum.Enum):
    """MAV_LANDED_STATE as reported in EXTENDED_SYS_STATE."""

    UNKNOWN = "UNKNOWN"
    ON_GROUND = "ON_GROUND"
    TAKING_OFF = "TAKING_OFF"
    IN_AIR = "IN_AIR"
    LANDING = "LANDING"


@dataclass(frozen=True)
class Telemetry:
    """One snapshot of a vehicle, in the swarm's common NED frame. ``timestamp_s`` is on the fleet's clock."""

    timestamp_s: float
    """When the position and velocity were received (clock time; the older of the two where they come
    separately); ``-inf`` before the first sample."""
    position_ned: tuple[float, float, float]
    velocity_ned: tuple[float, float, float]
    armed: bool
    in_air: bool
    landed_state: LandedState
    flight_mode: FlightMode
    battery_pct: float
    """Remaining battery, 0-100, NaN when unknown."""
    connected: bool
    """Heartbeats are arriving (the link is alive)."""

    @property
    def landed(self) -> bool:
        return self.landed_state is LandedState.ON_GROUND and not self.in_air


EMPTY_TELEMETRY = Telemetry(
    timestamp_s=float("-inf"),
    position_ned=(float("nan"),) * 3,
    velocity_ned=(float("nan"),) * 3,
    armed=False,
    in_air=False,
    landed_state=LandedState.UNKNOWN,
    flight_mode=FlightMode.UNKNOWN,
    battery_pct=float("nan"),
    connected=False,
)


@runtime_checkable
class Vehicle(Protocol):
    """One vehicle of the swarm, whatever flies it."""

    @property
    def name(self) -> str:
        """A short, stable name used in every message about this vehicle (e.g. ``uav1``)."""
        ...

    @property
    def telemetry(self) -> Telemetry:
        """The latest snapshot; never blocks."""
        ...

    async def connect(self, timeout_s: float) -> None: ...

    async def arm(self) -> None: ...

    async def takeoff(self, altitude_m: float) -> None: ...

    async def start_offboard(self) -> None: ...

    async def stop_offboard(self) -> None: ...

    async def set_velocity_ned(self, velocity_ned: tuple[float, float, float], yaw_deg: float) -> None: ...

    async def hold(self) -> None: ...

    async def land(self) -> None: ...

    async def disconnect(self) -> None: ...
