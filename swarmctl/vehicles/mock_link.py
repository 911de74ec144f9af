"""What the ground station sees of the mock swarm: each vehicle's telemetry as last published, as arrays.

The swarm hands every sample to :class:`PublishedTelemetry` (:meth:`~PublishedTelemetry.take`, all vehicles of
one step at once); a sample is published ``latency_s`` later, and a vehicle whose link went silent is declared
disconnected once its heartbeats are overdue (:meth:`~PublishedTelemetry.expire`). The
:class:`~swarmctl.vehicles.base.Telemetry` object of a vehicle is built only when it is read, and kept until the
next sample; :meth:`~PublishedTelemetry.arrays` gives many vehicles at once without building any.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np

from swarmctl.vehicles.base import EMPTY_TELEMETRY, FlightMode, LandedState, Telemetry, TelemetryArrays

__all__ = ["LANDED", "LANDED_CODE", "MODE", "MODES", "PublishedTelemetry"]

MODES: tuple[FlightMode, ...] = tuple(FlightMode)
"""Flight mode codes, as the mock's arrays hold them: ``MODES[code]`` is the mode, ``MODE[mode]`` its code."""
MODE = {mode: code for code, mode in enumerate(MODES)}
LANDED: tuple[LandedState, ...] = tuple(LandedState)
LANDED_CODE = {state: code for code, state in enumerate(LANDED)}
_MODE_OBJECTS = np.array(MODES, dtype=object)
_ON_GROUND = LANDED_CODE[LandedState.ON_GROUND]


@dataclass
class _Sample:
    """A sample of the vehicles in ``rows``, taken at ``t``, not yet published to all of them."""

    t: float
    rows: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    armed: np.ndarray
    in_air: np.ndarray
    landed: np.ndarray
    mode: np.ndarray
    battery_pct: np.ndarray


class PublishedTelemetry:
    """The telemetry of N vehicles as last published (row k = vehicle k); before a first sample, EMPTY_TELEMETRY."""

    def __init__(self, n: int, latency_s: float, heartbeat_timeout_s: float) -> None:
        self.latency_s = latency_s
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self.time = np.full(n, -math.inf)
        self.position = np.full((n, 3), math.nan)
        self.velocity = np.full((n, 3), math.nan)
        self.armed = np.zeros(n, dtype=bool)
        self.in_air = np.zeros(n, dtype=bool)
        self.landed = np.full(n, LANDED_CODE[LandedState.UNKNOWN], dtype=np.int8)
        self.mode = np.full(n, MODE[FlightMode.UNKNOWN], dtype=np.int8)
        self.battery_pct = np.full(n, math.nan)
        """Unrounded; the Telemetry object rounds it to 0.1 %."""
        self.connected = np.zeros(n, dtype=bool)
        self._version = np.zeros(n, dtype=np.int64)
        self._objects: list[tuple[int, Telemetry]] = [(0, EMPTY_TELEMETRY)] * n
        self._pending: collections.deque[_Sample] = collections.deque()

    def take(
        self, t: float, rows: np.ndarray, position: np.ndarray, velocity: np.ndarray, armed: np.ndarray,
        in_air: np.ndarray, landed: np.ndarray, mode: np.ndarray, battery_pct: np.ndarray,
    ) -> None:
        """A sample of the vehicles in ``rows`` (a mask) taken now: published at once without latency, else
        queued (and whatever of theirs is due is published)."""
        if self.latency_s > 0:
            self._pending.append(_Sample(t, rows.copy(), position, velocity, armed.copy(), in_air, landed,
                                         mode.copy(), battery_pct.copy()))
            self.publish(t, rows)
        else:
            self._apply(_Sample(t, rows, position, velocity, armed, in_air, landed, mode, battery_pct), rows)

    def publish(self, t: float, who: np.ndarray) -> None:
        """Publish, to the vehicles in ``who`` (a mask), every sample whose latency has passed (the latest wins)."""
        due = t - self.latency_s + 1e-9
        for sample in self._pending:
            if sample.t > due:
                break
            rows = sample.rows & who
            if rows.any():
                self._apply(sample, rows)
                sample.rows &= ~who
        while self._pending and not self._pending[0].rows.any():
            self._pending.popleft()

    @property
    def pending(self) -> bool:
        return bool(self._pending)

    def expire(self, t: float, silent: np.ndarray) -> None:
        """The vehicles in ``silent`` (a mask) send no heartbeat: each one overdue is no longer connected."""
        gone = silent & self.connected & (t - self.time > self.heartbeat_timeout_s)
        if gone.any():
            self.connected[gone] = False
            self._version[gone] += 1

    def _apply(self, sample: _Sample, rows: np.ndarray) -> None:
        where: slice | np.ndarray = slice(None) if rows.all() else rows
        self.time[where] = sample.t
        self.position[where] = sample.position[where]
        self.velocity[where] = sample.velocity[where]
        self.armed[where] = sample.armed[where]
        self.in_air[where] = sample.in_air[where]
        self.landed[where] = sample.landed[where]
        self.mode[where] = sample.mode[where]
        self.battery_pct[where] = sample.battery_pct[where]
        self.connected[where] = True
        self._version[where] += 1

    def telemetry(self, k: int) -> Telemetry:
        """Vehicle k's snapshot (the same object until its next sample)."""
        version = int(self._version[k])
        cached = self._objects[k]
        if cached[0] == version:
            return cached[1]
        p, v = self.position[k].tolist(), self.velocity[k].tolist()
        telemetry = Telemetry(
            timestamp_s=float(self.time[k]),
            position_ned=(p[0], p[1], p[2]),
            velocity_ned=(v[0], v[1], v[2]),
            armed=bool(self.armed[k]),
            in_air=bool(self.in_air[k]),
            landed_state=LANDED[self.landed[k]],
            flight_mode=MODES[self.mode[k]],
            battery_pct=round(float(self.battery_pct[k]), 1),
            connected=bool(self.connected[k]),
        )
        self._objects[k] = (version, telemetry)
        return telemetry

    def arrays(self, rows: np.ndarray) -> TelemetryArrays:
        """What each row's :meth:`telemetry` says, as arrays (copies)."""
        rows = np.asarray(rows, dtype=np.intp)
        return TelemetryArrays(
            timestamp_s=self.time[rows],
            position_ned=self.position[rows],
            velocity_ned=self.velocity[rows],
            connected=self.connected[rows],
            armed=self.armed[rows],
            landed=(self.landed[rows] == _ON_GROUND) & ~self.in_air[rows],
            flight_mode=_MODE_OBJECTS[self.mode[rows]],
        )
