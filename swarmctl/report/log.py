"""The flight log: a per-tick CSV table (pandas and PlotJuggler read it) and an event log.

``<dir>/ticks.csv`` has one row per vehicle per control tick::

    t_s, vehicle, step, x, y, z, vx, vy, vz, xd, yd, zd, cmd_x, cmd_y, cmd_z, dist_x, dist_y, dist_z,
    rep_x, rep_y, rep_z

in the swarm's common NED frame (metres, m/s): position and velocity from telemetry, the desired slot position,
the velocity command sent, the ESO's disturbance estimate and the repulsive velocity. ``<dir>/events.csv`` has
``t_s, kind, vehicles, text``: step starts, formation changes, settling, collisions, near misses, faults,
errors, and the autopilots' own messages (kind ``autopilot``, e.g. ``PX4 CRITICAL: Failsafe activated``). Rows are buffered and flushed at least once a second of wall time and when the log closes, so an aborted
flight keeps everything up to its last tick.
"""

from __future__ import annotations

import contextlib
import csv
import logging
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TextIO

import numpy as np

from swarmctl.vehicles.base import WARNING_SEVERITIES

__all__ = ["CONSOLE_EVENT_KINDS", "EVENT_COLUMNS", "SHOWN_SEVERITIES", "TICK_COLUMNS", "FlightLog", "console_listener"]

logger = logging.getLogger(__name__)

TICK_COLUMNS = (
    ["t_s", "vehicle", "step", "x", "y", "z", "vx", "vy", "vz", "xd", "yd", "zd", "cmd_x", "cmd_y", "cmd_z", "dist_x", "dist_y", "dist_z", "rep_x", "rep_y", "rep_z"]
)
EVENT_COLUMNS = ["t_s", "kind", "vehicles", "text"]
CONSOLE_EVENT_KINDS = frozenset({
    "telemetry_stale", "link_lost", "bad_telemetry", "rejoin", "rejoin_failed", "geofence", "bad_command",
    "loop_stall", "separation_breach", "collision", "near_miss", "retry", "error", "brake",
})
"""Incidents the operator is shown as they happen (the fleet writes them to the log; steps are shown anyway),
and the landing's brake (the fleet's own step between the descent and PX4's Land)."""
SHOWN_SEVERITIES = WARNING_SEVERITIES
"""The autopilot messages (``autopilot`` events) the operator is shown: WARNING and worse."""


def console_listener(
    write: Callable[[str], None], order: Sequence[str] | None = None
) -> Callable[[dict[str, object]], None]:
    """A :attr:`FlightLog.listener` that writes every incident as one line: ``[t s] vehicles: what: action``,
    the vehicles short at any N (``uav1-uav100 (100 vehicles)``, runs found in ``order``, the fleet's names), and
    every autopilot message of WARNING or worse (``uav2: PX4 CRITICAL: Failsafe activated``)."""
    from swarmctl.fleet.plural import names_text

    def listen(record: dict[str, object]) -> None:
        shown = record["kind"] in CONSOLE_EVENT_KINDS or (
            record["kind"] == "autopilot" and record.get("severity") in SHOWN_SEVERITIES
        )
        if shown:
            vehicles = record["vehicles"]
            text = str(record["text"])
            if record["kind"] in ("collision", "near_miss"):
                text = f"{str(record['kind']).replace('_', ' ')}: {text}"  # the text names the pair
            elif isinstance(vehicles, list) and vehicles:
                text = f"{names_text([str(v) for v in vehicles], order)}: {text}"
            write(f"[{float(record['t_s']):7.2f} s] {text}")  # type: ignore[arg-type]

    return listen


class FlightLog:
    """Writes the tick table and the events; ``FlightLog(None, ...)`` records events in memory only."""

    def __init__(self, directory: Path | str | None, names: list[str]) -> None:
        self.names = names
        self.directory = Path(directory) if directory is not None else None
        self.events: list[dict[str, object]] = []
        self.enabled = True
        self.error: str | None = None
        """Why the log stopped writing (a full disk), or None."""
        self.t0 = 0.0
        """Times are written relative to this (the mission's start)."""
        self.listener: Callable[[dict[str, object]], None] | None = None
        """Called with every event's record as it is logged (the console shows incidents through it)."""
        self._ticks: TextIO | None = None
        self._events: TextIO | None = None
        self._last_flush = time.monotonic()
        if self.directory is not None:
            self.directory.mkdir(parents=True, exist_ok=True)
            # Open for the whole flight; close() (always called by the CLI) flushes and closes them.
            self._ticks = open(self.directory / "ticks.csv", "w", newline="", buffering=1 << 16)  # noqa: SIM115
            self._events = open(self.directory / "events.csv", "w", newline="", buffering=1 << 14)  # noqa: SIM115
            self._tick_writer = csv.writer(self._ticks)
            self._event_writer = csv.writer(self._events)
            self._tick_writer.writerow(TICK_COLUMNS)
            self._event_writer.writerow(EVENT_COLUMNS)

    def tick(
        self,
        t: float,
        step: int,
        position: np.ndarray,
        velocity: np.ndarray,
        desired: np.ndarray,
        command: np.ndarray,
        disturbance: np.ndarray,
        repulsion: np.ndarray,
    ) -> None:
        if self._ticks is None or not self.enabled:
            return
        table = np.round(np.hstack([position, velocity, desired, command, disturbance, repulsion]), 4)
        ts = f"{t - self.t0:.3f}"
        rows: list[list[object]] = table.tolist()
        unknown = np.isnan(table)
        if unknown.any():  # not known (no slot, no telemetry yet): an empty cell, as pandas reads it
            cells = table.astype(object)
            cells[unknown] = ""
            rows = cells.tolist()
        try:
            self._tick_writer.writerows(
                [ts, name, step, *row] for name, row in zip(self.names, rows)
            )
        except OSError as exc:
            self._failed(exc)
            return
        self._maybe_flush()

    def event(
        self, t: float, kind: str, text: str, vehicles: list[str] | tuple[str, ...] = (), severity: str | None = None
    ) -> None:
        """Log one event at clock time ``t``; ``severity``: an autopilot message's (kept in the record only)."""
        t -= self.t0
        record: dict[str, object] = {"t_s": round(t, 3), "kind": kind, "vehicles": list(vehicles), "text": text}
        if severity is not None:
            record["severity"] = severity
        self.events.append(record)
        if self.listener is not None:
            try:
                self.listener(record)
            except Exception as exc:  # noqa: BLE001 - showing an incident must never stop the flight
                logger.warning("could not show the %s event: %r", kind, exc)
        if self._events is not None:
            try:
                self._event_writer.writerow([f"{t:.3f}", kind, " ".join(vehicles), text])
            except OSError as exc:
                self._failed(exc)
                return
            self._maybe_flush()

    def _maybe_flush(self) -> None:
        wall = time.monotonic()
        if wall - self._last_flush >= 1.0:
            self._last_flush = wall
            self.flush()

    def flush(self) -> None:
        try:
            for f in (self._ticks, self._events):
                if f is not None:
                    f.flush()
        except OSError as exc:
            self._failed(exc)

    def _failed(self, exc: OSError) -> None:
        """The disk refused (full, gone): stop writing, say so once, and let the flight go on safely."""
        if self.error is None:
            self.error = f"flight log stopped: {exc}"
            logger.warning("%s", self.error)
        files, self._ticks, self._events = (self._ticks, self._events), None, None
        for f in files:
            if f is not None:
                with contextlib.suppress(OSError):  # what it still holds is lost with the disk; its descriptor is not
                    f.close()

    def close(self) -> None:
        for f in (self._ticks, self._events):
            if f is not None:
                try:
                    f.flush()
                    f.close()
                except OSError as exc:
                    self._failed(exc)
        self._ticks = self._events = None
