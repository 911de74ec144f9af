"""The fault model of the mock swarm: what can be injected into a mock vehicle, and how a command meets it.

Lasting faults (``never_connect``, ``drop_link``, ``freeze_telemetry``, ``nan_telemetry``, ``kill``) are masks
over the swarm, one per kind, which its physics step reads for every vehicle at once; ``refuse`` and
``no_answer`` count down per command of one vehicle; ``gust`` is handed to the swarm's physics.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable

import numpy as np

from swarmctl.errors import CommandRefused, ConfigError, NoAnswer

__all__ = ["COMMANDS", "FAULT_KINDS", "VehicleFaults"]

COMMANDS = ("arm", "takeoff", "start_offboard", "stop_offboard", "hold", "land")
"""Commands a ``refuse`` or ``no_answer`` fault can name."""

FAULT_KINDS = ("never_connect", "drop_link", "freeze_telemetry", "nan_telemetry", "kill")
"""The faults that last until undone (a mask over the swarm each); ``refuse`` and ``gust`` are kept apart."""


class VehicleFaults:
    """The faults injected into vehicle ``index``: its row of the swarm's ``masks``, its refusals and silences."""

    def __init__(
        self,
        masks: dict[str, np.ndarray],
        index: int,
        name: str,
        add_gust: Callable[[int, np.ndarray, float], None],
    ) -> None:
        self._masks = masks
        self._index = index
        self._name = name
        self._add_gust = add_gust
        self.options: dict[str, object] = {}
        """The lasting faults injected now (kind -> options)."""
        self.refusals: dict[str, int] = {}
        self.silences: dict[str, int] = {}
        """Commands (``no_answer`` faults) left unanswered, how many more times."""

    def inject(self, kind: str, **options: object) -> None:
        """Inject a fault now. ``refuse`` and ``no_answer`` take ``command=`` (one of COMMANDS) and ``times=``
        (default forever)."""
        if kind in ("refuse", "no_answer"):
            command = str(options.get("command"))
            if command not in COMMANDS:
                raise ConfigError(f"{kind}: command {command!r} is not one of {', '.join(COMMANDS)}")
            times = options.get("times", 1_000_000)
            table = self.refusals if kind == "refuse" else self.silences
            table[command] = int(times) if isinstance(times, (int, float, str)) else 1_000_000
        elif kind == "gust":
            velocity = np.asarray(options.get("velocity", (3.0, 0.0, 0.0)), dtype=float)
            duration = float(options.get("duration_s", 2.0))  # type: ignore[arg-type]
            self._add_gust(self._index, velocity, duration)
        elif kind in ("restore_link", "unfreeze_telemetry"):
            self._set({"restore_link": "drop_link", "unfreeze_telemetry": "freeze_telemetry"}[kind], None)
        elif kind == "clear":
            fault = str(options.get("fault"))
            if fault in FAULT_KINDS:
                self._set(fault, None)
        elif kind in FAULT_KINDS:
            self._set(kind, options)
        else:
            raise ConfigError(f"unknown fault {kind!r}")

    def _set(self, kind: str, options: dict[str, object] | None) -> None:
        if options is None:
            self.options.pop(kind, None)
        else:
            self.options[kind] = options
        self._masks[kind][self._index] = options is not None

    async def answer(self, command: str, link_up: bool, delay_s: float, timeout_s: float) -> None:
        """How the vehicle answers ``command``: after ``delay_s``; NoAnswer after ``timeout_s`` with the link
        down or a ``no_answer`` fault; CommandRefused for a ``refuse`` fault."""
        if not link_up or self.silences.get(command, 0) > 0:
            if link_up:
                self.silences[command] -= 1
            await asyncio.sleep(timeout_s)
            raise NoAnswer(f"{command}: no answer within {timeout_s:g} s", self._name)
        await asyncio.sleep(delay_s)
        if self.refusals.get(command, 0) > 0:
            self.refusals[command] -= 1
            raise CommandRefused(f"{command} refused (injected fault)", self._name)
