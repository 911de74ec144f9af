"""The faults of one simulated vehicle (what is injected and until when); the hooks that inject them are
:class:`~swarmctl.sim.vehicle.SimVehicle`'s (``drop_link``, ``freeze_telemetry``, ``refuse_command``, ...)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from swarmctl.sim.px4 import MOTION_MESSAGES

__all__ = ["Faults"]


@dataclass
class Faults:
    """Active faults of one vehicle; ``*_until`` are simulated times (inf = until cleared)."""

    link_down_until: float = -math.inf
    freeze_until: float = -math.inf
    freeze_repeat: bool = False
    frozen: frozenset[int] = MOTION_MESSAGES
    """The message ids a freeze stops (all motion messages unless one stream is singled out)."""
    nan_until: float = -math.inf
    refuse: dict[int, list[int]] = field(default_factory=dict)
    """MAV_CMD -> [remaining count, MAV_RESULT]."""
    gust_until: float = -math.inf
