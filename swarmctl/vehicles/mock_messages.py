"""The mock autopilots' status texts: what PX4 would say (STATUSTEXT) where the mock models its behaviour.

The wording is PX4's (and :mod:`swarmctl.sim.autopilot`'s): a refused arming or offboard switch, the
offboard-loss failsafe. Each vehicle keeps the texts not yet taken, bounded like a ground station's buffer.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from swarmctl.clock import now
from swarmctl.vehicles.base import AutopilotMessage

__all__ = ["ARMING_DENIED", "FAILSAFE", "OFFBOARD_DENIED", "MockMessages"]

FAILSAFE = "Failsafe activated"
ARMING_DENIED = "Arming denied: Resolve system health failures first"
OFFBOARD_DENIED = "Switching to Offboard is currently not possible"
_KEPT = 50


class MockMessages:
    """The status texts of ``n`` mock vehicles not yet taken, per vehicle (the most recent ``_KEPT``)."""

    def __init__(self, n: int) -> None:
        self._unread: list[deque[AutopilotMessage]] = [deque(maxlen=_KEPT) for _ in range(n)]
        self.lost_rows = np.zeros(n, dtype=np.intp)
        """Filled by the physics step with the rows that lost offboard in it (the first ones of its count)."""

    def say(self, k: int, severity: str, text: str, time_s: float | None = None) -> None:
        self._unread[k].append(AutopilotMessage(now() if time_s is None else time_s, severity, text))

    def offboard_lost(self, t: float, count: int, link_up: np.ndarray) -> None:
        """``count`` vehicles lost offboard in the step at ``t`` (rows in :attr:`lost_rows`): PX4's failsafe,
        heard where the link is up (a text sent into a dead link is lost, as over MAVLink)."""
        for k in self.lost_rows[:count]:
            if link_up[k]:
                self.say(int(k), "CRITICAL", FAILSAFE, t)

    def take(self, k: int) -> list[AutopilotMessage]:
        unread = self._unread[k]
        if not unread:
            return []
        taken = list(unread)
        unread.clear()
        return taken
