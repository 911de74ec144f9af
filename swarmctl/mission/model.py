"""The typed mission: the limits and defaults of the format, the steps (a union of frozen dataclasses, one per
step kind), the faults, and :class:`Mission` itself, everything the fleet needs in SI units.

Reading a mission file into these is :mod:`swarmctl.mission.parser`'s job; the format is documented in
``missions/README.md``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

from swarmctl.control.dynamics import WindParams
from swarmctl.report import NEAR_MISS_MARGIN_M
from swarmctl.safety import SafetyPolicy

if TYPE_CHECKING:
    from swarmctl.control.adrc import AdrcParams
    from swarmctl.control.baselines import PidParams, PParams
    from swarmctl.control.repulsion import RepulsionParams

__all__ = [
    "AVOIDANCE_MODES", "DEFAULT_ALTITUDE_M", "DEFAULT_COLLISION_DISTANCE_M", "DEFAULT_CONNECT_TIMEOUT_S",
    "DEFAULT_HOLD_TIMEOUT_S", "DEFAULT_LAND_TIMEOUT_S", "DEFAULT_RATE_HZ", "DEFAULT_SETTLE_DWELL_S",
    "DEFAULT_SETTLE_TOLERANCE_M", "DEFAULT_SPACING_M", "DEFAULT_SPAWN_SPACING_M", "DEFAULT_TAKEOFF_TIMEOUT_S",
    "DEFAULT_YAW_DEG",
    "FAULT_KINDS", "MAX_ALTITUDE_M", "MAX_DISTANCE_M", "MAX_DURATION_S", "MAX_FILE_BYTES", "MAX_NESTING",
    "MAX_RATE_HZ", "MAX_SPACING_M", "MAX_SPEED_MPS", "MAX_VEHICLES", "MAX_VERTICAL_SPEED_MPS", "MIN_RATE_HZ",
    "PLANNED_SPACING_MARGIN_M", "PX4_LAND_SPEED_MPS", "PX4_TAKEOFF_SPEED_MPS", "SPAWN_LAYOUTS",
    "SPAWN_MARGIN_M", "STEP_KINDS", "AltitudeStep", "FaultSpec", "FormationStep", "GeoOrigin", "HoldStep",
    "LandStep", "Mission", "MoveStep", "Step", "TakeoffStep", "default_timeouts", "planned_spacing_error",
]

# Limits of the format. They bound what a ground station should ever be asked to fly, so that a typo such as
# an extra zero is caught before takeoff rather than in the air.
MAX_VEHICLES = 1000
MIN_RATE_HZ = 1.0
MAX_RATE_HZ = 50.0
DEFAULT_RATE_HZ = 20.0
MAX_ALTITUDE_M = 120.0  # the usual legal ceiling for small unmanned aircraft
DEFAULT_ALTITUDE_M = 5.0
MAX_SPEED_MPS = 12.0  # PX4 MPC_XY_VEL_MAX default: faster setpoints would be clipped anyway
MAX_DISTANCE_M = 10_000.0  # leader positions, waypoints and slot offsets
MAX_SPACING_M = 100.0
DEFAULT_SPACING_M = 3.0
DEFAULT_COLLISION_DISTANCE_M = 1.0
DEFAULT_YAW_DEG = 0.0
"""Every setpoint asks PX4 to face north unless the mission says otherwise (``yaw``): on real PX4 SITL a turn to
a new formation heading shook the formation's hold (the tour's triangle: RMS after settling 0.081 m turning, 0.060 m
facing north)."""
DEFAULT_SETTLE_TOLERANCE_M = 0.3
DEFAULT_SETTLE_DWELL_S = 1.0
DEFAULT_HOLD_TIMEOUT_S = 60.0
MAX_DURATION_S = 3600.0
SPAWN_LAYOUTS = ("grid", "row", "column")
DEFAULT_SPAWN_SPACING_M = 3.0
SPAWN_MARGIN_M = 1.0
"""A spawn closer than the collision distance plus this is flown, with a warning (the takeoff is PX4's own)."""
PLANNED_SPACING_MARGIN_M = NEAR_MISS_MARGIN_M
"""Under ``avoidance: planned`` no two slots of a formation are closer than the collision distance plus this.
A vehicle holds its slot to about 0.1 m RMS on real PX4, and wind gusts push each vehicle its own way: a pair
held within about 0.2 m of the collision distance dips inside it (seen on the random missions), whatever the
plan. At the near-miss distance a formation held in its slots is not a near miss."""


def planned_spacing_error(spacing_m: float, collision_distance_m: float) -> str | None:
    """Why a formation whose closest slots are ``spacing_m`` apart cannot be flown under ``avoidance: planned``
    (None when it can)."""
    least = collision_distance_m + PLANNED_SPACING_MARGIN_M
    if spacing_m >= least - 1e-9:
        return None
    return (
        f"closest slots {spacing_m:g} m apart, within {PLANNED_SPACING_MARGIN_M:g} m of the collision distance "
        f"({collision_distance_m:g} m): avoidance planned does not hold a formation that tight in wind and gusts"
    )


DEFAULT_CONNECT_TIMEOUT_S = 30.0
DEFAULT_TAKEOFF_TIMEOUT_S = 60.0
DEFAULT_LAND_TIMEOUT_S = 90.0
PX4_TAKEOFF_SPEED_MPS = 1.5  # MPC_TKO_SPEED: PX4 climbs this fast in its takeoff mode
PX4_LAND_SPEED_MPS = 0.7  # MPC_LAND_SPEED: and descends this fast in its land mode (the slowest case)


def default_timeouts(altitude_m: float) -> tuple[float, float]:
    """The default takeoff and land timeouts for a flight that reaches ``altitude_m``: the defaults above, or
    twice (takeoff) and one and a half times (land) the time PX4 needs at its own climb and descent speeds, plus
    30 s for arming and mode changes, whichever is longer."""
    takeoff = max(DEFAULT_TAKEOFF_TIMEOUT_S, 30.0 + 2.0 * altitude_m / PX4_TAKEOFF_SPEED_MPS)
    land = max(DEFAULT_LAND_TIMEOUT_S, 30.0 + 1.5 * altitude_m / PX4_LAND_SPEED_MPS)
    return math.ceil(takeoff), math.ceil(land)


MAX_FILE_BYTES = 512 * 1024  # a 1000-vehicle custom formation is about 25 kB; PyYAML reads ~250 kB/s
MAX_NESTING = 32  # the deepest place of the format (a polygon point, a polar slot) is 5 levels down
MAX_VERTICAL_SPEED_MPS = 3.0  # PX4 MPC_Z_VEL_MAX_UP default
AVOIDANCE_MODES = ("planned", "paper")
"""``planned``: every transition planned collision-free plus the reactive safety layer; ``paper``: eq. 17-19."""
STEP_KINDS = ("takeoff", "formation", "hold", "move", "altitude", "land")


# --------------------------------------------------------------------------------------------------- values


@dataclass(frozen=True)
class GeoOrigin:
    """Geodetic origin of the swarm's common NED frame (degrees, metres above mean sea level)."""

    lat: float
    lon: float
    alt: float


@dataclass(frozen=True)
class _StepBase:
    """What every step has: the line of the mission file it was read from, and its kind (the step's name there)."""

    kind: ClassVar[str]
    line: int


@dataclass(frozen=True)
class _AltitudeChange(_StepBase):
    """A step that brings the swarm to ``altitude_m`` (metres above the ground, positive up)."""

    label: ClassVar[str]
    altitude_m: float

    def describe(self) -> str:
        return f"{self.label} {self.altitude_m:g} m"


@dataclass(frozen=True)
class TakeoffStep(_AltitudeChange):
    """Arm every vehicle and climb to ``altitude_m`` (metres above the ground, positive up)."""

    kind: ClassVar[str] = "takeoff"
    label: ClassVar[str] = "takeoff to"


@dataclass(frozen=True)
class FormationStep(_StepBase):
    """Switch to a formation: a named ``shape`` or ``"custom"`` ``offsets`` (north, east) in the formation frame.

    ``heading_deg`` rotates the formation frame (0 = the formation's front points north, 90 = east). For a custom
    formation ``spacing_m`` is the smallest distance between two of its slots (for information only).
    """

    kind: ClassVar[str] = "formation"
    shape: str
    spacing_m: float
    heading_deg: float
    assignment: str
    offsets: tuple[tuple[float, float], ...] | None

    def describe(self) -> str:
        if self.shape == "custom":
            assert self.offsets is not None
            count = len(self.offsets)
            what = f"custom formation of {count} slot{'s' if count != 1 else ''}"
        else:
            what = f"{self.shape} formation, spacing {self.spacing_m:g} m"
        return f"{what}, heading {self.heading_deg:g} deg, {self.assignment} assignment"


@dataclass(frozen=True)
class HoldStep(_StepBase):
    """Keep the formation: for ``duration_s``, or until it has settled (at most ``timeout_s``)."""

    kind: ClassVar[str] = "hold"
    duration_s: float | None
    until_settled: bool
    timeout_s: float | None

    def describe(self) -> str:
        if self.until_settled:
            return f"hold until settled (timeout {self.timeout_s:g} s)"
        return f"hold {self.duration_s:g} s"


@dataclass(frozen=True)
class MoveStep(_StepBase):
    """Move the virtual leader along ``waypoints`` (north, east) at ``speed_mps``; the formation follows it."""

    kind: ClassVar[str] = "move"
    waypoints: tuple[tuple[float, float], ...]
    speed_mps: float

    def describe(self) -> str:
        north, east = self.waypoints[-1]
        along = f" along {len(self.waypoints)} waypoints" if len(self.waypoints) > 1 else ""
        return f"move leader{along} to ({north:g}, {east:g}) at {self.speed_mps:g} m/s"


@dataclass(frozen=True)
class LandStep(_StepBase):
    """Land every vehicle where it is."""

    kind: ClassVar[str] = "land"

    def describe(self) -> str:
        return "land"


@dataclass(frozen=True)
class AltitudeStep(_AltitudeChange):
    """Change the common flight altitude of the formation (metres above the ground, positive up)."""

    kind: ClassVar[str] = "altitude"
    label: ClassVar[str] = "altitude"


Step = TakeoffStep | FormationStep | HoldStep | MoveStep | AltitudeStep | LandStep

FAULT_KINDS = (
    "drop_link", "restore_link", "freeze_telemetry", "unfreeze_telemetry", "refuse", "no_answer", "nan_telemetry",
    "gust", "kill",
)
"""Faults a mission can inject into simulated vehicles (the mock backend), to rehearse a failure."""


@dataclass(frozen=True)
class FaultSpec:
    """Inject ``kind`` into vehicle ``vehicle`` (0-based) ``at_s`` seconds after the mission started."""

    line: int
    at_s: float
    vehicle: int
    kind: str
    duration_s: float | None = None
    """For drop_link, freeze_telemetry, nan_telemetry and gust: undo it after this long (None: for good)."""
    command: str | None = None
    """For refuse and no_answer: arm, takeoff, start_offboard, stop_offboard, hold or land."""
    times: int | None = None
    """For refuse and no_answer: how many times (None: every time)."""
    velocity: tuple[float, float, float] | None = None
    """For gust: the drift velocity (north, east, down), m/s."""

    def describe(self) -> str:
        extra = ""
        if self.command:
            extra = f" {self.command}" + (f" x{self.times}" if self.times else "")
        if self.duration_s is not None:
            extra += f" for {self.duration_s:g} s"
        return f"{self.kind}{extra} on vehicle {self.vehicle + 1} at {self.at_s:g} s"


@dataclass(frozen=True)
class Mission:
    """A validated mission: everything the fleet needs, in SI units, with every default filled in."""

    name: str
    description: str
    source: str
    """Where the mission was read from (the path as given, or ``"<string>"``)."""
    vehicles: int
    rate_hz: float
    altitude_m: float
    """Common flight altitude (positive up) until an altitude step changes it."""
    origin: GeoOrigin | None
    leader: tuple[float, float]
    """Initial virtual-leader position (north, east)."""
    controller_kind: str
    controller_params: AdrcParams | PParams | PidParams
    repulsion: RepulsionParams
    collision_distance_m: float
    near_miss_m: float
    """A pair closer than this is a near miss: ``safety.near_miss_m``, or the default rule (see the format)."""
    settle_tolerance_m: float
    settle_dwell_s: float
    wind: WindParams
    position_noise_std_m: float
    estimator_drift_mps: float
    spawn_layout: str
    spawn_spacing_m: float
    seed: int
    connect_timeout_s: float
    takeoff_timeout_s: float
    land_timeout_s: float
    steps: tuple[Step, ...]
    safety: SafetyPolicy = dataclasses.field(default_factory=SafetyPolicy)
    faults: tuple[FaultSpec, ...] = ()
    avoidance: str = "planned"
    """``planned`` (planned transitions and the safety layer, the default) or ``paper`` (eq. 17-19 only)."""
    yaw_deg: float | None = DEFAULT_YAW_DEG
    """The yaw every setpoint asks for (degrees, 0 north); None (``yaw: heading``): face the formation's heading,
    turning at :data:`~swarmctl.fleet.state.YAW_RATE_DEG_S`."""
    expect_collisions: bool = False
    """The mission is meant to collide (the paper's Fig. 11): a collision does not fail the flight or the
    pre-flight check."""
    warnings: tuple[str, ...] = ()
    """Limits that contradict each other but are still safe to fly (``<file>:<line>: warning: ...``)."""

    @property
    def period_s(self) -> float:
        """The control period, 1 / rate_hz."""
        return 1.0 / self.rate_hz

