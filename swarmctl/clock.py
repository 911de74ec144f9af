"""Time for the fleet: real time or simulated time through one code path, and a drift-free ticker.

All flight code reads time as ``now()`` (the running event loop's clock) and waits with ``asyncio.sleep`` /
``asyncio.timeout`` / :class:`Ticker`. What that time *is* is decided once, by :func:`run`:

- ``speed=1``: the ordinary asyncio loop, real monotonic time.
- ``speed=k`` (k > 1) or ``speed=inf`` ("max"): a :class:`VirtualTimeLoop`, whose clock jumps forward whenever
  every task is waiting for a timer, instead of sleeping. At ``inf`` the loop runs as fast as the CPU allows; at
  finite k it really sleeps 1/k of each wait. Only in-process backends (the mock swarm) can be flown faster than
  real time: a network peer would still live in real time.
"""

from __future__ import annotations

import asyncio
import math
import select
import selectors
import time
from collections import deque
from collections.abc import Coroutine
from typing import Any, TypeVar

__all__ = [
    "PreciseSelector", "Ticker", "VirtualTimeLoop", "new_event_loop", "now", "parse_speed", "run", "skip_to",
]

T = TypeVar("T")


def now() -> float:
    """Seconds on the running loop's clock (real monotonic, or simulated)."""
    return asyncio.get_running_loop().time()


class PreciseSelector(selectors.DefaultSelector):
    """The platform's selector (epoll on Linux), waking for a timer to the microsecond.

    ``epoll_wait`` takes whole milliseconds and Python rounds a timeout up, so every timed wake-up of the loop
    came up to 1 ms late: a 50 Hz loop's period p99 was 1.5 ms above its period on an idle machine. ``select()``
    on the epoll descriptor itself (one descriptor, whatever its number) waits to the microsecond, and then the
    ready events are collected without waiting. A descriptor beyond ``select()``'s range (FD_SETSIZE, 1024 on
    Linux: a process that had opened that many files before its loop) waits as epoll does."""

    def __init__(self) -> None:
        super().__init__()
        # The descriptor a timed wait selects on: the platform selector's own (None where it has none, as
        # select() itself, which already keeps microseconds).
        native = getattr(self, "_selector", None)
        self._wait_fd: int | None = None if native is None else native.fileno()

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        if timeout is not None and timeout > 0 and self._wait_fd is not None:
            try:
                select.select([self._wait_fd], [], [], timeout)
                timeout = 0
            except ValueError:  # out of select()'s range: whole milliseconds, as before
                self._wait_fd = None
        return super().select(timeout)


def new_event_loop() -> asyncio.AbstractEventLoop:
    """A real-time event loop whose timers are kept to the microsecond (:class:`PreciseSelector`)."""
    return asyncio.SelectorEventLoop(PreciseSelector())


_POLL_EVERY_S = 0.001
"""At ``speed=inf``, real I/O (a signal, a socket of the live view) is polled at most this often in wall time: a
flight's loop turns over tens of thousands of times a second, and a system call on each turn was a twentieth of
its time."""


_MAXIMUM_SELECT_TIMEOUT_S = 24 * 3600
"""asyncio's longest wait in one turn of its loop (asyncio.base_events.MAXIMUM_SELECT_TIMEOUT)."""


class _VirtualTimeSelector(selectors.BaseSelector):
    """Wraps the real selector: a wait for a timer becomes a jump of the virtual clock."""

    def __init__(self, real: selectors.BaseSelector, loop: VirtualTimeLoop) -> None:
        self._real = real
        self._loop = loop
        self.polled_at = -math.inf
        """perf_counter() at the last poll of real I/O."""

    def register(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._real.register(fileobj, events, data)

    def unregister(self, fileobj: Any) -> selectors.SelectorKey:
        return self._real.unregister(fileobj)

    def modify(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._real.modify(fileobj, events, data)

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        speed = self._loop.speed
        if timeout is not None and math.isinf(speed):
            wall = time.perf_counter()
            ready: list[tuple[selectors.SelectorKey, int]] = []
            if wall - self.polled_at >= _POLL_EVERY_S:
                ready = self._real.select(0)
                self.polled_at = wall
            if not ready and timeout > 0:
                self._loop.advance(timeout)
            return ready
        ready = self._real.select(0)
        if ready or timeout == 0:
            return ready
        if timeout is None:
            # Nothing is scheduled: only I/O (a signal, a thread finishing) can wake us, so wait for it.
            return self._real.select(None)
        started = time.perf_counter()
        ready = self._real.select(timeout / speed)
        self._loop.advance(min(timeout, (time.perf_counter() - started) * speed))
        return ready

    def close(self) -> None:
        self._real.close()

    def get_key(self, fileobj: Any) -> selectors.SelectorKey:
        return self._real.get_key(fileobj)

    def get_map(self) -> Any:
        return self._real.get_map()


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """An event loop whose clock is simulated; it runs ``speed`` times faster than real time (inf = max)."""

    # asyncio's own state, read by skip_to (the stub files leave it out).
    _ready: deque[asyncio.Handle]
    _scheduled: list[asyncio.TimerHandle]
    _stopping: bool
    _clock_resolution: float

    def __init__(self, speed: float = math.inf, start_time: float = 0.0) -> None:
        if not speed > 0:
            raise ValueError(f"speed must be > 0, got {speed!r}")
        self.speed = speed
        self._virtual_now = start_time
        self._virtual_selector = _VirtualTimeSelector(PreciseSelector(), self)
        super().__init__(self._virtual_selector)

    def time(self) -> float:
        return self._virtual_now

    def advance(self, seconds: float) -> None:
        if seconds > 0:
            self._virtual_now += seconds

    def skip_to(self, deadline: float) -> bool:
        """At ``speed=inf``, if nothing else would run before ``deadline``, move the clock there as a sleep until
        it would, and return True; otherwise False (then sleep as usual).

        A task that wakes many times between the other tasks' timers (the mock's physics) goes on without a
        turn of the loop for each wake, in the same order and at the same instants as its sleeps would have
        given. It still yields once per :data:`_POLL_EVERY_S` of wall time, as often as real I/O is polled."""
        if not math.isinf(self.speed) or self._ready or self._stopping:
            return False
        if time.perf_counter() - self._virtual_selector.polled_at >= _POLL_EVERY_S:
            return False
        current = self._virtual_now
        when = current + (deadline - current)  # as call_later would schedule it
        woken = current + min(max(0.0, when - current), _MAXIMUM_SELECT_TIMEOUT_S)
        if self._scheduled:
            head = self._scheduled[0]
            # A cancelled head is dropped by the loop's next turn; a live one due with this wake runs first.
            if head.cancelled() or head.when() < woken + self._clock_resolution:
                return False
        self._virtual_now = woken
        return True


def skip_to(deadline: float) -> bool:
    """:meth:`VirtualTimeLoop.skip_to` on the running loop; False on any other loop (sleep as usual)."""
    loop = asyncio.get_running_loop()
    return isinstance(loop, VirtualTimeLoop) and loop.skip_to(deadline)


def parse_speed(text: str) -> float:
    """``"max"`` -> inf, ``"1"`` -> 1.0, ``"10"`` -> 10.0; ValueError with the allowed forms otherwise."""
    if text.strip().lower() in ("max", "inf"):
        return math.inf
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"speed {text!r} is not allowed; use a number >= 1 or 'max'") from None
    if not (value >= 1.0 and math.isfinite(value)):
        raise ValueError(f"speed {text!r} is not allowed; use a number >= 1 or 'max'")
    return value


def run(main: Coroutine[Any, Any, T], speed: float = 1.0) -> T:
    """Run ``main`` to completion in real time (speed 1) or simulated time (speed > 1, inf = max)."""
    factory = new_event_loop if speed == 1.0 else lambda: VirtualTimeLoop(speed)
    with asyncio.Runner(loop_factory=factory) as runner:
        return runner.run(main)


class Ticker:
    """Ticks on absolute deadlines ``t0 + k * period``: no drift, and missed deadlines are counted.

    ``await tick()`` returns the deadline it woke for. A tick awaited after its deadline has passed runs at
    once, for the latest deadline already passed: older missed deadlines are skipped (no catch-up burst), and
    every deadline that had passed counts as an overrun.
    """

    def __init__(self, period_s: float, start_s: float | None = None) -> None:
        if not period_s > 0:
            raise ValueError(f"period must be > 0, got {period_s!r}")
        self.period_s = period_s
        self._t0 = now() if start_s is None else start_s
        self._k = 0
        self.overruns = 0
        self.ticks = 0

    @property
    def next_deadline(self) -> float:
        return self._t0 + self._k * self.period_s

    async def tick(self) -> float:
        self._k += 1
        deadline = self.next_deadline
        current = now()
        if current > deadline:
            # The previous iteration ran past this deadline: run now, for the latest deadline already passed.
            missed = int((current - deadline) // self.period_s)
            self.overruns += missed + 1
            self._k += missed
            deadline = self.next_deadline
        if deadline > current:
            await asyncio.sleep(deadline - current)
        self.ticks += 1
        return deadline
