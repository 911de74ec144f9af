"""What the fleet's parts share: :class:`FleetSettings` and :class:`FleetState`.

The fleet (:mod:`.fleet`), its loop (:mod:`.loop`), its commands (:mod:`.commands`), its recovery
(:mod:`.recovery`) and its avoidance (:mod:`.avoidance`) each hold the one :class:`FleetState` of their fleet:
the vehicles, the law, the log and the monitors, the target flown now, and how the flight stands.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from swarmctl.control.law import FormationLaw
from swarmctl.errors import ConfigError, SafetyAbort
from swarmctl.fleet.messages import AutopilotMessages
from swarmctl.fleet.target import FormationTarget
from swarmctl.report import LoopStats, SeparationTracker, SettleTracker
from swarmctl.report.log import FlightLog
from swarmctl.safety import SafetyMonitor, SafetyPolicy
from swarmctl.settings import check_limits, limited, non_negative, positive
from swarmctl.vehicles.base import SwarmBatch, TelemetryArrays, Vehicle, find_batch, telemetry_arrays

__all__ = ["YAW_RATE_DEG_S", "FleetSettings", "FleetState", "yaw_towards"]


@dataclass(frozen=True)
class FleetSettings:
    rate_hz: float = limited(20.0, 1.0, 50.0, unit="Hz")
    collision_distance_m: float = positive(1.0)
    near_miss_m: float | None = limited(None, 0.0, low_open=True, optional=True, rule="None or a finite number > 0")
    """A pair closer than this is a near miss (None: the collision distance plus NEAR_MISS_MARGIN_M)."""
    settle_tolerance_m: float = positive(0.3)
    settle_dwell_s: float = non_negative(1.0)
    command_retries: int = limited(3, 0, integer=True)
    retry_backoff_s: float = non_negative(0.5)
    offboard_confirm_s: float = positive(3.0)
    send_timeout_s: float = positive(0.5)
    yaw_deg: float | None = limited(0.0, -360.0, 360.0, optional=True, rule="None or degrees from -360 to 360")
    """The yaw every setpoint asks for (0 north, 90 east); None: face the formation's heading, turning to a new
    one at YAW_RATE_DEG_S."""
    command_concurrency: int | None = limited(
        None, 1, integer=True, optional=True, rule="None or an integer >= 1"
    )
    """Commands (arm, land, hold, offboard start ...) in flight at once; None: as the backend says, see
    :meth:`~swarmctl.fleet.commands.FleetCommands.limit_for`. The others wait their turn, and their own timeout
    starts when they are sent."""

    def __post_init__(self) -> None:
        check_limits(self, "")
        if self.near_miss_m is not None and not self.near_miss_m > self.collision_distance_m:
            raise ConfigError(
                f"near_miss_m must be above the collision distance ({self.collision_distance_m:g} m), "
                f"got {self.near_miss_m!r}"
            )


YAW_RATE_DEG_S = 45.0
"""How fast the setpoints turn the vehicles to a new formation heading: PX4's own MPC_YAWRAUTO_MAX. A yaw step in
offboard is flown at up to MC_YAWRATE_MAX (200 deg/s): on real PX4 SITL a 90-degree step turned in about a
second, overshot by 15 degrees, and shook the formation's hold meanwhile."""


def yaw_towards(yaw_deg: float, heading_deg: float, max_turn_deg: float) -> float:
    """``yaw_deg`` turned towards ``heading_deg`` by at most ``max_turn_deg``, the shorter way round; in
    [-180, 180)."""
    to_go = (heading_deg - yaw_deg + 180.0) % 360.0 - 180.0
    turn = min(abs(to_go), max_turn_deg)
    return (yaw_deg + math.copysign(turn, to_go) + 180.0) % 360.0 - 180.0


class FleetState:
    """The vehicles, the law, the log and the monitors of one fleet, and how its flight stands now."""

    def __init__(
        self,
        vehicles: Sequence[Vehicle],
        law: FormationLaw,
        settings: FleetSettings,
        log: FlightLog | None,
        safety: SafetyPolicy | None,
    ) -> None:
        if not vehicles:
            raise ConfigError("a fleet needs at least one vehicle")
        self.vehicles = list(vehicles)
        self.names = [v.name for v in self.vehicles]
        self.law = law
        self.settings = settings
        self.log = log or FlightLog(None, self.names)
        self.messages = AutopilotMessages(self.vehicles, self.log)
        """The autopilots' status texts, collected into the log."""
        self.safety = SafetyMonitor(safety or SafetyPolicy(), self.names)
        self.stats = LoopStats(settings.rate_hz)
        self.separation = SeparationTracker(settings.collision_distance_m, self.names, settings.near_miss_m)
        self.settle = SettleTracker(settings.settle_tolerance_m, settings.settle_dwell_s)
        self.batch: tuple[SwarmBatch, np.ndarray] | None = find_batch(self.vehicles)
        """The backend's plural path to every vehicle (and their rows in it), or None: one sender per vehicle."""
        declared = [getattr(v, "command_timeout_s", None) for v in self.vehicles]
        own = max((float(d) for d in declared if isinstance(d, (int, float)) and math.isfinite(d)), default=0.0)
        self.one_command_s = max(5.0, own + 4.0)
        """The fleet's own bound on one vehicle's command outside a plural operation (a release, a re-admission,
        a geofence landing): above the backend's bound for a busy swarm, plus a mode confirmation."""
        self.t0 = 0.0
        self.target: FormationTarget | None = None
        self.step_index = 0
        self.follow_leader = False
        """The controller is given the moving leader's velocity, so its TD closes on the moving slots without
        the lag of chasing points (``avoidance: planned``); False: the paper's TD, which knows only the slots."""
        self.monitoring = False
        """True once every vehicle has been told to land or hold: the loop logs, but commands nothing."""
        self.in_offboard = False
        """The vehicles fly offboard: lost ones are taken out of it and rejoined ones put back."""
        self.braking = False
        """Every setpoint is zero velocity: the swarm comes to rest before PX4 takes over (see Fleet.land)."""
        self.landing = np.zeros(len(self.vehicles), dtype=bool)
        """Vehicles that accepted a land command in this flight: PX4 flies each down, and nothing holds it again."""
        self.abort: SafetyAbort | None = None
        """The safety policy stopped the mission (waits raise it, see :meth:`check`)."""
        self.climb_abort: SafetyAbort | None = None
        """A separation breach in PX4's climb stopped the mission: raised by the takeoff once the climb is over
        (PX4 flies it; nothing acts on it sooner)."""
        self.failure: BaseException | None = None
        self.failure_source = "control loop"
        self._yaw_deg = 0.0 if settings.yaw_deg is None else yaw_towards(0.0, settings.yaw_deg, 360.0)
        """The yaw every setpoint asks for now (the fixed one, or where the turn to the heading has got to)."""

    def telemetry(self) -> TelemetryArrays:
        """Every vehicle's latest telemetry as arrays (from the backend's batch where it has one)."""
        if self.batch is not None:
            batch, rows = self.batch
            return batch.telemetry_arrays(rows)
        return telemetry_arrays([v.telemetry for v in self.vehicles])

    def snapshot(self) -> tuple[np.ndarray, np.ndarray]:
        tel = self.telemetry()
        return tel.position_ned, tel.velocity_ned

    def fail(self, exc: BaseException, source: str | None = None) -> bool:
        """Record what failed the flight (the first failure only); True if this one was recorded."""
        if self.failure is not None:
            return False
        self.failure = exc
        if source is not None:
            self.failure_source = source
        return True

    def incident(self, t: float, kind: str, indices: list[int], action: str) -> None:
        incident = self.safety.record(t - self.t0, kind, [int(i) for i in indices], action)
        self.log.event(t, kind, f"{kind.replace('_', ' ')}: {action}", incident.vehicles)

    @property
    def setpoint_yaw_deg(self) -> float:
        """The yaw every setpoint asks for (0 north, 90 east): the fleet's fixed ``yaw_deg``, or, if that is
        None, turning towards the formation's heading at :data:`YAW_RATE_DEG_S` (see :meth:`turn_to_heading`)."""
        return self._yaw_deg

    def turn_to_heading(self, dt: float) -> None:
        """Turn the setpoints' yaw ``dt`` further towards the formation's heading, the shorter way round, at
        :data:`YAW_RATE_DEG_S`. A station-keeping target (after takeoff, while securing) keeps the last one, so
        nothing turns on its way down."""
        target = self.target
        if self.settings.yaw_deg is not None or target is None or target.fixed_positions is not None:
            return
        self._yaw_deg = yaw_towards(self._yaw_deg, float(target.heading_deg), YAW_RATE_DEG_S * max(dt, 0.0))
