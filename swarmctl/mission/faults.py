"""A mission's ``faults:`` replayed in flight: each fault (and, for one with a duration, its end) injected into
its simulated vehicle at its time from the mission's start, through the vehicle's ``inject``."""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from swarmctl.clock import now
from swarmctl.mission.model import FaultSpec
from swarmctl.vehicles.base import Vehicle

__all__ = ["FaultTimeline"]

# A fault with a duration is ended by its undo (``clear`` for those that have none of their own).
_UNDO = {"drop_link": "restore_link", "freeze_telemetry": "unfreeze_telemetry"}


@dataclass(frozen=True)
class _Injection:
    at_s: float
    vehicle: int
    kind: str
    options: dict[str, object]
    text: str
    ends: bool
    """The end of an earlier fault, not a fault of its own."""


class FaultTimeline:
    """The injections of a mission's faults, in time order (a fault's end after the fault)."""

    def __init__(self, faults: Sequence[FaultSpec]) -> None:
        timeline: list[_Injection] = []
        for f in faults:
            options: dict[str, object] = {}
            if f.kind in ("refuse", "no_answer"):
                options = {"command": f.command, **({"times": f.times} if f.times else {})}
            elif f.kind == "gust":
                options = {"velocity": f.velocity, "duration_s": f.duration_s or 2.0}
            timeline.append(_Injection(f.at_s, f.vehicle, f.kind, options, f.describe(), False))
            if f.duration_s is not None and f.kind != "gust":
                back = _UNDO.get(f.kind, "clear")
                timeline.append(
                    _Injection(f.at_s + f.duration_s, f.vehicle, back, {"fault": f.kind}, f"{f.kind} ends", True)
                )
        self.injections = sorted(timeline, key=lambda item: item.at_s)

    async def replay(
        self,
        t0: float,
        vehicles: Sequence[Vehicle],
        event: Callable[[str, str], None],
        injected: list[dict[str, object]],
    ) -> None:
        """Inject each fault at ``t0`` plus its time; ``event`` tells of each, ``injected`` records the faults
        injected (not their ends) for the flight's summary."""
        for item in self.injections:
            delay = t0 + item.at_s - now()
            if delay > 0:
                await asyncio.sleep(delay)
            vehicle = vehicles[item.vehicle]
            inject = getattr(vehicle, "inject", None)
            if inject is None:
                event("fault", f"{vehicle.name}: cannot inject {item.kind} on this backend")
                continue
            inject(item.kind, **item.options)
            if item.ends:
                event("fault", f"{vehicle.name}: {item.text}")
                continue
            injected.append({"t_s": round(now() - t0, 3), "vehicle": vehicle.name, "kind": item.kind})
            event("fault", f"{vehicle.name}: injected {item.text}")
