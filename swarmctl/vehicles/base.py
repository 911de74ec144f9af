"""The one vehicle interface every backend implements (mock, MAVSDK), and its telemetry snapshot.

A backend knows nothing of formations. The fleet drives vehicles only through :class:`Vehicle`:

- ``await connect(timeout_s)``: open the link and wait until the vehicle is ready to arm (heartbeat seen,
  position estimate good); raises :class:`~swarmctl.errors.ConnectError` naming the vehicle.
- ``await arm()``, ``await takeoff(altitude_m)`` (returns once the climb has ended and the vehicle holds),
  ``await start_offboard()`` (refused unless setpoints are already streaming), ``await stop_offboard()``
  (the vehicle holds), ``await set_velocity_ned(v_ned, yaw_deg)``, ``await hold()``, ``await land()`` (returns
  once the command is accepted; watch ``telemetry.landed``), ``await disconnect()``.
- ``telemetry``: the latest :class:`Telemetry`, always available without awaiting.
- ``take_messages()``: the autopilot's own status texts (:class:`AutopilotMessage`, PX4's STATUSTEXT) received
  since the last call, oldest first; never blocks.

Every awaited call is bounded by a timeout inside the backend and raises a
:class:`~swarmctl.errors.BackendError` subclass on failure. Positions and velocities are in the swarm's common
NED frame (metres, origin = the mission origin), never a vehicle's own local frame.

A backend that reaches many vehicles at once may also offer a :class:`SwarmBatch` (the mock swarm does; MAVSDK,
one link per vehicle, does not): a vehicle's optional ``batch()`` returns ``(batch, row)``, the batch and this
vehicle's row in it, or None. :func:`find_batch` finds the one batch that reaches every vehicle of a fleet; the
fleet then reads telemetry as arrays and sends all setpoints in one call instead of one call per vehicle.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = [
    "SEVERITIES", "WARNING_SEVERITIES", "AutopilotMessage", "FlightMode", "LandedState", "SwarmBatch", "Telemetry",
    "TelemetryArrays", "Vehicle", "find_batch", "latest_warning", "own_methods", "telemetry_arrays", "unreplaced",
]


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


SEVERITIES = ("DEBUG", "INFO", "NOTICE", "WARNING", "ERROR", "CRITICAL", "ALERT", "EMERGENCY")
"""MAVLink's status text severities, least severe first (MAVSDK's StatusTextType names)."""
WARNING_SEVERITIES = frozenset(SEVERITIES[SEVERITIES.index("WARNING"):])
"""The severities an operator is shown (WARNING and worse)."""


@dataclass(frozen=True)
class AutopilotMessage:
    """One status text from a vehicle's autopilot (PX4's STATUSTEXT): when it arrived (the fleet's clock), its
    severity (one of :data:`SEVERITIES`) and the text."""

    time_s: float
    severity: str
    text: str

    @property
    def warning(self) -> bool:
        """WARNING or worse."""
        return self.severity in WARNING_SEVERITIES


def latest_warning(messages: Sequence[AutopilotMessage], since_s: float) -> AutopilotMessage | None:
    """The most recent WARNING-or-worse message that arrived after ``since_s``, or None."""
    for message in reversed(messages):
        if message.time_s <= since_s:
            return None
        if message.warning:
            return message
    return None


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

    def take_messages(self) -> list[AutopilotMessage]:
        """The autopilot's status texts received since the last call, oldest first (never blocks)."""
        ...


@dataclass(frozen=True)
class TelemetryArrays:
    """The latest telemetry of many vehicles as arrays, row k for the k-th vehicle asked for (fresh copies)."""

    timestamp_s: np.ndarray
    """(N,), as :attr:`Telemetry.timestamp_s`."""
    position_ned: np.ndarray
    """(N, 3)."""
    velocity_ned: np.ndarray
    """(N, 3)."""
    connected: np.ndarray
    """(N,) bool."""
    armed: np.ndarray
    """(N,) bool."""
    landed: np.ndarray
    """(N,) bool, as :attr:`Telemetry.landed`."""
    flight_mode: np.ndarray
    """(N,) of :class:`FlightMode` (dtype object)."""


def telemetry_arrays(telemetry: Sequence[Telemetry]) -> TelemetryArrays:
    """The arrays of a list of snapshots (what a backend without a batch gives)."""
    return TelemetryArrays(
        timestamp_s=np.array([t.timestamp_s for t in telemetry], dtype=float),
        position_ned=np.array([t.position_ned for t in telemetry], dtype=float).reshape(-1, 3),
        velocity_ned=np.array([t.velocity_ned for t in telemetry], dtype=float).reshape(-1, 3),
        connected=np.array([t.connected for t in telemetry], dtype=bool),
        armed=np.array([t.armed for t in telemetry], dtype=bool),
        landed=np.array([t.landed for t in telemetry], dtype=bool),
        flight_mode=np.array([t.flight_mode for t in telemetry], dtype=object),
    )


@runtime_checkable
class SwarmBatch(Protocol):
    """Many vehicles of one backend at once; ``rows`` are the vehicles' rows in it (from their ``batch()``).

    The same behaviour as the per-vehicle calls, without one call (or one task) per vehicle:
    ``telemetry_arrays(rows)`` is what each vehicle's ``telemetry`` says now, and never blocks;
    ``set_velocities_ned(rows, velocities_ned, yaw_deg)`` is ``set_velocity_ned`` for each row (a setpoint to a
    vehicle whose link is down is lost, as there), bounded by a timeout like every awaited call."""

    def telemetry_arrays(self, rows: np.ndarray) -> TelemetryArrays: ...

    async def set_velocities_ned(self, rows: np.ndarray, velocities_ned: np.ndarray, yaw_deg: float) -> None: ...


BATCH_STANDS_IN_FOR = ("set_velocity_ned", "telemetry")
"""What a swarm's batch does in a vehicle's place."""


def own_methods(cls: type) -> dict[str, object]:
    """``cls``'s own :data:`BATCH_STANDS_IN_FOR` methods, taken once when it is defined (for :func:`unreplaced`)."""
    return {name: getattr(cls, name) for name in BATCH_STANDS_IN_FOR}


def unreplaced(vehicle: object, own: dict[str, object]) -> bool:
    """True when none of ``own`` has been replaced on the vehicle's class or on the vehicle (as a test does to
    watch or break it): only then may a batch stand in for the vehicle; otherwise the fleet drives it through what
    was put there."""
    cls = type(vehicle)
    return all(getattr(cls, name) is method and name not in vars(vehicle) for name, method in own.items())


def find_batch(vehicles: Sequence[object]) -> tuple[SwarmBatch, np.ndarray] | None:
    """The one batch that reaches every vehicle, and each vehicle's row in it; None when some vehicle offers none
    (no ``batch()``, or it returns None) or they are not all in the same one."""
    found: SwarmBatch | None = None
    rows = []
    for vehicle in vehicles:
        offer = getattr(vehicle, "batch", None)
        answer = offer() if callable(offer) else None
        if answer is None:
            return None
        batch, row = answer
        if found is None:
            found = batch
        elif batch is not found:
            return None
        rows.append(int(row))
    if found is None or len(set(rows)) != len(rows):
        return None
    return found, np.array(rows, dtype=np.intp)
