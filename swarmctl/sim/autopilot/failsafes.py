"""PX4's failsafe choices and land detector for one simulated vehicle.

- Losing the offboard stream for longer than COM_OF_LOSS_T is a failsafe: RTL (COM_OBL_RC_ACT 0-3: without RC
  PX4 falls back to Return), LAND (4, 6, 7) or HOLD (5). When setpoints resume for 0.5 s the vehicle re-enters
  OFFBOARD by itself. NAV_DLL_ACT acts on the loss of the ground station's heartbeat.
- The land detector reports "Takeoff detected" above LIFTOFF_HEIGHT_M and "Landing detected" after LAND_DETECT_S
  at rest on the ground.
"""

from __future__ import annotations

from collections.abc import Mapping

from swarmctl.sim.px4 import Px4Mode

__all__ = [
    "LAND_DETECT_S",
    "LIFTOFF_HEIGHT_M",
    "OFFBOARD_RESUME_S",
    "LandDetector",
    "datalink_loss_action",
    "offboard_loss_action",
]

LIFTOFF_HEIGHT_M = 0.3
"""Height above the ground at which the land detector reports the vehicle in the air ("Takeoff detected")."""
LAND_DETECT_S = 0.5
"""How long a vehicle must rest on the ground before "Landing detected"."""
OFFBOARD_RESUME_S = 0.5
"""Setpoints must stream again for this long before PX4 re-enters OFFBOARD after an offboard-loss failsafe."""


def offboard_loss_action(params: Mapping[str, float]) -> Px4Mode:
    action = int(params["COM_OBL_RC_ACT"])
    if action == 5:
        return Px4Mode.HOLD
    if action in (4, 6, 7):
        return Px4Mode.LAND
    return Px4Mode.RETURN_TO_LAUNCH  # 0-2 need RC, which the simulator has not: PX4 falls back to Return


def datalink_loss_action(params: Mapping[str, float]) -> Px4Mode | None:
    action = int(params["NAV_DLL_ACT"])
    return {0: None, 1: Px4Mode.HOLD, 2: Px4Mode.RETURN_TO_LAUNCH}.get(action, Px4Mode.LAND)


class LandDetector:
    """Whether the vehicle is in the air, whether it has flown since it was armed, and when it landed."""

    def __init__(self) -> None:
        self.in_air = False
        self.has_flown = False
        self._ground_since_s: float | None = None
        self.landed_at_s: float | None = None

    def armed(self) -> None:
        """A new flight begins: nothing flown, nothing landed yet."""
        self.has_flown = False
        self.landed_at_s = None

    def update(self, now: float, armed: bool, height: float, vertical_mps: float, on_ground: bool) -> str | None:
        """Advance to ``now``; the status text of a detection ("Takeoff detected", "Landing detected"), if any."""
        if armed and not self.in_air and height > LIFTOFF_HEIGHT_M:
            self.in_air = True
            self.has_flown = True
            self._ground_since_s = None
            return "Takeoff detected"
        if self.in_air:
            if on_ground and abs(vertical_mps) < 0.2:
                if self._ground_since_s is None:
                    self._ground_since_s = now
                elif now - self._ground_since_s >= LAND_DETECT_S:
                    self.in_air = False
                    self.landed_at_s = now
                    return "Landing detected"
            else:
                self._ground_since_s = None
        return None
