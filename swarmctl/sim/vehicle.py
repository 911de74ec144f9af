"""One simulated PX4 vehicle on the wire: its UDP socket, when its streams are due, and fault hooks.

The flight logic lives in :class:`~swarmctl.sim.autopilot.SimAutopilot`; the messages the vehicle sends are built
by :class:`~swarmctl.sim.messages.MessageBuilder` and those it receives are answered by
:class:`~swarmctl.sim.handlers.MessageHandler`, the way PX4's onboard link does (streams at PX4's rates,
COMMAND_ACK to the sender, parameter protocol, requested messages). This module sends them and offers the fault
injection used by tests and the ``--fault`` option (the faults themselves: :mod:`swarmctl.sim.faults`).
"""

from __future__ import annotations

import asyncio
import math
import socket
from collections.abc import Callable
from typing import Any

import numpy as np

from swarmctl.forwarding import forwarded
from swarmctl.sim.autopilot import SimAutopilot
from swarmctl.sim.faults import Faults
from swarmctl.sim.framing import pack
from swarmctl.sim.geo import ned_to_geodetic
from swarmctl.sim.handlers import MessageHandler
from swarmctl.sim.messages import MessageBuilder
from swarmctl.sim.px4 import DEFAULT_STREAM_RATES_HZ, MAV, MOTION_MESSAGES, Px4Mode

__all__ = ["Faults", "SimVehicle"]


class SimVehicle(asyncio.DatagramProtocol):
    """Vehicle K of the swarm: sysid K+1, compid 1, sending to ``target`` from its own socket.

    State for tests: :attr:`autopilot` (mode, armed, params, ...), :attr:`position_ned` / :attr:`velocity_ned`
    (its own local NED frame, origin = :attr:`origin`), :attr:`global_position`. Fault hooks: :meth:`drop_link`,
    :meth:`restore_link`, :meth:`freeze_telemetry`, :meth:`refuse_command`, :meth:`kill`,
    :meth:`nan_telemetry`, :meth:`gust`.
    """

    def __init__(
        self,
        index: int,
        origin: tuple[float, float, float],
        target: tuple[str, int],
        autopilot: SimAutopilot,
        clock: Callable[[], float],
        on_gust: Callable[[int, np.ndarray], None],
    ) -> None:
        self.index = index
        self.sysid = index + 1
        self.compid = MAV.MAV_COMP_ID_AUTOPILOT1
        self.origin = origin
        self.target = target
        self.autopilot = autopilot
        self.faults = Faults()
        self._clock = clock
        self._on_gust = on_gust
        self._transport: asyncio.DatagramTransport | None = None
        self._socket: socket.socket | None = None
        # Builds the messages (``*_encode``) and keeps the sequence number; :meth:`send` frames and sends them.
        self.mav = MAV.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
        self.mav.robust_parsing = True
        self._parser = MAV.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
        self._parser.robust_parsing = True
        self.position_ned = np.zeros(3)
        self.velocity_ned = np.zeros(3)
        self.acceleration_ned = np.zeros(3)
        self.geodetic = ned_to_geodetic(origin, self.position_ned)
        """(lat_deg, lon_deg, alt_m) of :attr:`position_ned`, as GLOBAL_POSITION_INT and GPS_RAW_INT send it."""
        self._intervals: dict[int, float | None] = {
            mid: 1.0 / hz for mid, hz in DEFAULT_STREAM_RATES_HZ.items()
        }
        self._next_due: dict[int, float] = {mid: 0.0 for mid in self._intervals}
        self._next_send = 0.0
        """The earliest time a stream is due: before it, and with no status text or origin to send, a tick has
        nothing to send (most ticks, at lean rates), and :meth:`send_due` returns at once."""
        self._last_sent: dict[int, Any] = {}
        self._origin_sent = False
        self._gcs: tuple[int, int] = (0, 0)
        self.sent_counts: dict[str, int] = {}
        self.received_counts: dict[str, int] = {}
        self.ignored_for_other_sysid = 0
        self.unhandled: dict[str, int] = {}
        self._listeners: list[Callable[[Any], None]] = []
        self._messages = MessageBuilder(self)
        self._handlers = MessageHandler(self, self._messages).handlers

    # ----------------------------------------------------------------- convenience state for tests
    @property
    def name(self) -> str:
        return f"sim{self.sysid}"

    mode = forwarded[Px4Mode]("autopilot.mode")
    armed = forwarded[bool]("autopilot.armed")

    @property
    def params(self) -> dict[str, float]:
        return dict(self.autopilot.params)

    @property
    def global_position(self) -> tuple[float, float, float]:
        lat, lon, alt = self.geodetic
        return float(lat), float(lon), float(alt)

    @property
    def link_up(self) -> bool:
        return self._clock() >= self.faults.link_down_until and not self.autopilot.killed

    # ----------------------------------------------------------------- faults
    def drop_link(self, duration_s: float | None = None) -> None:
        """Stop sending and receiving (a dead radio) for ``duration_s`` simulated seconds, or until restored."""
        self.faults.link_down_until = math.inf if duration_s is None else self._clock() + duration_s

    def restore_link(self) -> None:
        self.faults.link_down_until = -math.inf

    def freeze_telemetry(
        self, duration_s: float | None = None, repeat: bool = False, messages: frozenset[int] | None = None
    ) -> None:
        """Motion messages stop (or repeat their last sample when ``repeat``); HEARTBEAT and status go on.
        ``messages``: only these motion message ids (one stream stalling while the others flow)."""
        self.faults.freeze_until = math.inf if duration_s is None else self._clock() + duration_s
        self.faults.freeze_repeat = repeat
        self.faults.frozen = MOTION_MESSAGES if messages is None else frozenset(messages) & MOTION_MESSAGES

    def nan_telemetry(self, duration_s: float | None = None) -> None:
        """Float motion fields become NaN; integer position messages (GLOBAL_POSITION_INT, GPS_RAW_INT) stop."""
        self.faults.nan_until = math.inf if duration_s is None else self._clock() + duration_s

    def refuse_command(
        self, command: int, times: int = 1, result: int = MAV.MAV_RESULT_TEMPORARILY_REJECTED
    ) -> None:
        """The next ``times`` COMMAND_LONG/INT with this MAV_CMD are answered with ``result`` and not executed."""
        self.faults.refuse[int(command)] = [int(times), int(result)]

    def kill(self) -> None:
        """The vehicle's autopilot dies: silence for good; in the air it comes down."""
        self.autopilot.kill()

    def gust(self, velocity_ned: tuple[float, float, float], duration_s: float) -> None:
        """An extra drift velocity (NED, m/s) for ``duration_s`` simulated seconds."""
        self.faults.gust_until = self._clock() + duration_s
        self._on_gust(self.index, np.asarray(velocity_ned, dtype=float))

    def clear_faults(self) -> None:
        if self.faults.gust_until > -math.inf:
            self._on_gust(self.index, np.zeros(3))
        self.faults = Faults()

    def _expire_faults(self, now: float) -> None:
        if math.isfinite(self.faults.gust_until) and now >= self.faults.gust_until:
            self.faults.gust_until = -math.inf
            self._on_gust(self.index, np.zeros(3))

    # ----------------------------------------------------------------- transport
    def use_socket(self, sock: socket.socket) -> None:
        """The bound, non-blocking socket this vehicle's transport is about to be made on: datagrams are sent on
        it directly (see :meth:`_write`)."""
        self._socket = sock

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._transport = transport  # type: ignore[assignment]

    def error_received(self, exc: Exception) -> None:
        # Nobody listening on the ground-station port yet: PX4 keeps sending too.
        pass

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()  # and its socket
        elif self._socket is not None:
            self._socket.close()  # its transport was never made
        self._transport = None
        self._socket = None

    def _write(self, buf: bytes) -> None:
        # Straight to the socket: the transport's sendto costs a fifth again as much as the system call, on the
        # simulator's hottest path. A datagram the kernel will not take now is lost, as PX4's would be (the
        # transport would queue it); ICMP errors of a port nobody listens on yet are ignored, as PX4 does.
        if self._socket is not None:
            try:
                self._socket.sendto(buf, self.target)
            except OSError:
                pass

    def add_listener(self, callback: Callable[[Any], None]) -> None:
        """Call ``callback(message)`` with every MAVLink message this vehicle sends (tests, logging)."""
        self._listeners.append(callback)

    def send(self, msg: Any) -> None:
        """Send one message to the ground station (and show it to the listeners)."""
        mav = self.mav
        self._write(pack(msg, mav.seq, mav.srcSystem, mav.srcComponent))
        mav.seq = (mav.seq + 1) % 256
        kind = msg.get_type()
        self.sent_counts[kind] = self.sent_counts.get(kind, 0) + 1
        for listener in self._listeners:
            listener(msg)

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        if not self.link_up:
            return
        now = self._clock()
        try:
            messages = self._parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 -- pymavlink raises assorted errors on malformed input even when robust
            return
        for msg in messages:
            self.handle(msg, now)

    def handle(self, msg: Any, now: float) -> None:
        """Dispatch one decoded MAVLink message (also callable directly from tests)."""
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        target = getattr(msg, "target_system", None)
        if target is not None and target not in (0, self.sysid):
            self.ignored_for_other_sysid += 1
            return
        self.received_counts[kind] = self.received_counts.get(kind, 0) + 1
        handler = self._handlers.get(kind)
        if handler is None:
            self.unhandled[kind] = self.unhandled.get(kind, 0) + 1
            return
        handler(msg, now)

    # ----------------------------------------------------------------- the swarm's tick
    def set_motion(
        self, position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray, geodetic: np.ndarray
    ) -> None:
        """This tick's sample; ``geodetic``: the position's (lat, lon, alt), projected by the swarm for every
        vehicle at once."""
        self.position_ned = position
        self.velocity_ned = velocity
        self.acceleration_ned = acceleration
        self.geodetic = geodetic

    def send_due(self, now: float) -> None:
        """Send status texts and every stream whose time has come (at most one of each per tick)."""
        self._expire_faults(now)
        ap = self.autopilot
        if now < self._next_send and not ap.statustexts and (self._origin_sent or not ap.ready):
            return
        if not self.link_up:
            self.autopilot.statustexts.clear()
            return
        for severity, text in self.autopilot.statustexts:
            self.send(self.mav.statustext_encode(severity, text.encode()[:50], 0, 0))
        self.autopilot.statustexts.clear()
        if self.autopilot.ready and not self._origin_sent:
            self._origin_sent = True
            self.send(self._messages.gps_global_origin(now))
        for mid, interval in self._intervals.items():
            if interval is None or now < self._next_due[mid]:
                continue
            due = self._next_due[mid] + interval
            self._next_due[mid] = due if due > now else now + interval
            self._send_stream(mid, now)
        self._next_send = min(
            (self._next_due[mid] for mid, interval in self._intervals.items() if interval is not None),
            default=math.inf,
        )

    def _send_stream(self, mid: int, now: float) -> None:
        if mid in MOTION_MESSAGES:
            if now < self.faults.freeze_until and mid in self.faults.frozen:
                last = self._last_sent.get(mid)
                if self.faults.freeze_repeat and last is not None:
                    self.send(last)
                return
            if now < self.faults.nan_until and mid in (
                MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                MAV.MAVLINK_MSG_ID_GPS_RAW_INT,
            ):
                return
        msg = self._messages.builders[mid](now)
        self._last_sent[mid] = msg
        self.send(msg)

    def set_interval(self, message_id: int, interval_us: float, now: float) -> int:
        if message_id not in self._messages.builders:
            return int(MAV.MAV_RESULT_DENIED)
        if not math.isfinite(interval_us) or interval_us == 0:
            hz = DEFAULT_STREAM_RATES_HZ.get(message_id)
            interval = 1.0 / hz if hz else None
        elif interval_us < 0:
            interval = None
        else:
            interval = interval_us / 1e6
        self._intervals[message_id] = interval
        self._next_send = min(self._next_send, self._next_due.setdefault(message_id, now))
        return int(MAV.MAV_RESULT_ACCEPTED)

