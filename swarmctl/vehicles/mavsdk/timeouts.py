"""Bounds of every awaited MAVSDK step, sized for the number of vehicles on one core, and MAVSDK's own wait per
command send (set on the core)."""

from __future__ import annotations

import ctypes
import dataclasses
import logging
import math
from dataclasses import dataclass
from typing import Any

from swarmctl.settings import check_limits, limited, positive

__all__ = ["MAVSDK_ATTEMPT_S", "MAVSDK_COMMAND_CONCURRENCY", "MAVSDK_SENDS", "MavsdkTimeouts", "set_core_timeout"]

log = logging.getLogger(__name__)

MAVSDK_SENDS = 4
"""MAVSDK sends a command this many times (3 retries), waiting ``command_attempt_s`` after each, before TIMEOUT."""
MAVSDK_ATTEMPT_S = 0.5
"""MAVSDK's own wait for a COMMAND_ACK per send (its ``DEFAULT_TIMEOUT_S``)."""
SMALL_SWARM = 10
"""Up to this many vehicles on one core, MAVSDK's own timing and our 5 s bound hold (measured on PX4 SITL)."""
ATTEMPT_PER_VEHICLE_S = 0.02
"""Beyond SMALL_SWARM, each vehicle on the core adds this to the wait per send (its streams share the core's one
I/O thread and the autopilots' or simulator's CPU with the acknowledgement): 2.3 s per send, 10.2 s per request
at N = 100. A budget, to be calibrated on a full machine at N = 100."""
MAVSDK_COMMAND_CONCURRENCY = 16
"""Requests let into one core at once (see the module's docstring); the rest wait their turn in the swarm."""


@dataclass(frozen=True)
class MavsdkTimeouts:
    """Bounds of every awaited step. PX4 acknowledges in milliseconds; MAVSDK retries a dead link for ~2 s.

    The defaults are for a small swarm; :class:`MavsdkSwarm` sizes them for its own (:meth:`for_swarm`) unless
    it is given timeouts."""

    command_s: float = positive(5.0)
    """One MAVSDK request (arm, takeoff, land, hold, mode change, parameter set) until its answer, from the
    moment it is let into the core (not while it waits its turn)."""
    command_attempt_s: float = positive(MAVSDK_ATTEMPT_S)
    """MAVSDK's wait for an acknowledgement per send, set on the core (it sends MAVSDK_SENDS times)."""
    mode_confirm_s: float = positive(3.0)
    """How long a mode change may take to show in telemetry (PX4 reports the mode at ~1 Hz)."""
    offboard_attempts: int = limited(1, 1, integer=True)
    """How many times one start_offboard call asks (and waits for OFFBOARD) before it gives up. The fleet retries
    a refused start itself, with backoff: that is the one retry layer, so this stays 1 under a fleet (more only
    for a vehicle driven without one)."""
    takeoff_margin_s: float = positive(20.0)
    takeoff_climb_mps: float = positive(0.7)
    """takeoff waits at most ``takeoff_margin_s + altitude / takeoff_climb_mps`` (PX4 climbs at MPC_TKO_SPEED)."""
    takeoff_altitude_tolerance_m: float = positive(0.5)
    disconnect_s: float = positive(3.0)
    poll_s: float = positive(0.1)
    """Polling period while waiting for discovery, health and mode changes."""

    def __post_init__(self) -> None:
        check_limits(self, "MavsdkTimeouts.")

    def for_swarm(self, vehicles: int) -> MavsdkTimeouts:
        """These bounds for ``vehicles`` on one core: beyond SMALL_SWARM, MAVSDK's wait per send grows by
        ATTEMPT_PER_VEHICLE_S a vehicle, and one request may take all of MAVSDK's sends plus a second (so that
        MAVSDK's own TIMEOUT, with its result name, is what a silent vehicle reports). A mode change may take as
        much longer to show in telemetry (at 100 vehicles on ``swarmctl sim``, some OFFBOARDs showed after 3 s)."""
        extra = max(0, vehicles - SMALL_SWARM)
        attempt_s = self.command_attempt_s + ATTEMPT_PER_VEHICLE_S * extra
        command_s = max(self.command_s, MAVSDK_SENDS * attempt_s + 1.0)
        mode_confirm_s = self.mode_confirm_s + (attempt_s - self.command_attempt_s)
        return dataclasses.replace(
            self, command_attempt_s=attempt_s, command_s=command_s, mode_confirm_s=mode_confirm_s
        )


def set_core_timeout(core: Any, attempt_s: float) -> None:
    """Set MAVSDK's wait per command send on the core (``mavsdk_set_timeout_s`` of the C API, which the Python
    binding does not wrap). The one place that reaches into the binding's core: without the handle, MAVSDK keeps its
    0.5 s, said in the log."""
    if math.isclose(attempt_s, MAVSDK_ATTEMPT_S):
        return
    raw = getattr(core, "_mavsdk", None)
    lib, handle = getattr(raw, "_lib", None), getattr(raw, "_handle", None)
    setter = getattr(lib, "mavsdk_set_timeout_s", None)
    if setter is None or not handle:
        log.warning("cannot set MAVSDK's command timeout to %.2f s (binding changed): it stays %.1f s per send",
                    attempt_s, MAVSDK_ATTEMPT_S)
        return
    setter.argtypes = [ctypes.c_void_p, ctypes.c_double]
    setter.restype = None
    setter(handle, float(attempt_s))
    log.info("MAVSDK's wait per command send: %.2f s (%d sends)", attempt_s, MAVSDK_SENDS)

