import asyncio
import itertools
import math
import time

import pytest

from swarmctl import clock


def test_virtual_time_runs_faster_than_real_time_and_keeps_order():
    order = []

    async def sleeper(name, delay):
        await asyncio.sleep(delay)
        order.append((name, clock.now()))

    async def main():
        start = clock.now()
        await asyncio.gather(sleeper("b", 20.0), sleeper("a", 10.0), sleeper("c", 30.0))
        return clock.now() - start

    wall = time.perf_counter()
    elapsed = clock.run(main(), math.inf)
    assert time.perf_counter() - wall < 2.0  # 30 simulated seconds must not be slept for real
    assert elapsed == pytest.approx(30.0)
    assert [name for name, _ in order] == ["a", "b", "c"]
    assert [t for _, t in order] == pytest.approx([10.0, 20.0, 30.0])


def test_timeouts_fire_in_virtual_time():
    async def main():
        start = clock.now()
        with pytest.raises(TimeoutError):
            async with asyncio.timeout(2.5):
                await asyncio.sleep(100.0)
        return clock.now() - start

    assert clock.run(main(), math.inf) == pytest.approx(2.5)


def test_ticker_has_no_drift_and_counts_overruns():
    async def main():
        ticker = clock.Ticker(0.05)
        deadlines = []
        for k in range(100):
            deadlines.append(await ticker.tick())
            if k == 50:
                time_before = clock.now()
                # Block past several deadlines: simulate a stalled loop iteration.
                clock_loop = asyncio.get_running_loop()
                clock_loop.advance(0.23)
                assert clock.now() == pytest.approx(time_before + 0.23)
        return ticker, deadlines

    ticker, deadlines = clock.run(main(), math.inf)
    gaps = [b - a for a, b in itertools.pairwise(deadlines)]
    # every deadline is on the grid t0 + k * period
    t0 = deadlines[0] - 0.05
    assert all(abs(((d - t0) / 0.05) - round((d - t0) / 0.05)) < 1e-6 for d in deadlines)
    # 0.23 s of blocking passes 4 deadlines: all count, the tick runs at once for the 4th, none is replayed
    assert ticker.overruns == 4
    assert max(gaps) == pytest.approx(0.05 * 4)
    assert ticker.ticks == 100


def _stepper_trace(use_skip: bool, other_delays: list[float]) -> tuple[list[tuple[str, float]], int]:
    """A 10 ms stepper (like the mock's physics) beside sleepers; every wake and its instant, and how many
    of the stepper's waits went on without a turn of the loop."""
    trace: list[tuple[str, float]] = []
    skipped = 0

    async def stepper() -> None:
        nonlocal skipped
        t0 = clock.now()
        for k in range(1, 31):
            deadline = t0 + k * 0.01
            delay = deadline - clock.now()
            if use_skip and delay > 0 and clock.skip_to(deadline):
                skipped += 1
            elif delay > 0:
                await asyncio.sleep(delay)
            trace.append(("step", clock.now()))

    async def sleeper(delay: float) -> None:
        await asyncio.sleep(delay)
        trace.append((f"sleeper {delay}", clock.now()))

    async def main() -> None:
        await asyncio.gather(stepper(), *(sleeper(d) for d in other_delays))

    clock.run(main(), math.inf)
    return trace, skipped


def test_skip_to_wakes_in_the_same_order_and_at_the_same_instants_as_sleeping() -> None:
    others = [0.05, 0.1, 0.125, 0.2, 0.2 + 1e-10]
    slept, _ = _stepper_trace(False, others)
    skipped_trace, skipped = _stepper_trace(True, others)
    assert skipped_trace == slept  # the same events, in the same order, at bit-identical instants
    assert 0 < skipped < 30  # it did skip, and not past the sleepers' timers


def test_skip_to_refuses_when_another_task_is_due_first_or_ready_or_time_is_real() -> None:
    async def due_first() -> tuple[bool, float]:
        asyncio.get_running_loop().call_later(0.5, lambda: None)
        start = clock.now()
        return clock.skip_to(start + 1.0), clock.now() - start

    assert clock.run(due_first(), math.inf) == (False, 0.0)

    async def ready() -> bool:
        asyncio.get_running_loop().call_soon(lambda: None)
        return clock.skip_to(clock.now() + 1.0)

    assert clock.run(ready(), math.inf) is False

    async def alone() -> tuple[bool, float]:
        start = clock.now()
        return clock.skip_to(start + 1.0), clock.now() - start

    assert clock.run(alone(), math.inf) == (True, 1.0)
    assert clock.run(alone(), 10.0)[0] is False  # at a finite speed the wait is really (partly) slept
    assert clock.run(alone(), 1.0)[0] is False  # real time


def test_parse_speed():
    assert clock.parse_speed("max") == math.inf
    assert clock.parse_speed("10") == 10.0
    for bad in ("0.5", "fast", "-1", "nan"):
        with pytest.raises(ValueError, match="number >= 1 or 'max'"):
            clock.parse_speed(bad)


def test_the_precise_selector_waits_its_timeout_to_the_microsecond_and_still_wakes_for_io(monkeypatch) -> None:
    import select
    import selectors
    import socket

    selector = clock.PreciseSelector()
    a, b = socket.socketpair()
    try:
        selector.register(a, selectors.EVENT_READ)
        started = time.monotonic()
        assert selector.select(0.002) == []  # nothing ready: not back before its time
        assert time.monotonic() - started >= 0.002
        b.send(b"x")
        started = time.monotonic()
        ready = selector.select(5.0)
        assert [key.fileobj for key, _ in ready] == [a] and time.monotonic() - started < 1.0
        waits = []
        real_select = select.select

        def spy(r, w, x, timeout):
            waits.append(timeout)
            return real_select(r, w, x, timeout)

        monkeypatch.setattr(clock.select, "select", spy)
        a.recv(1)
        selector.select(0.0004)
        assert waits == [0.0004]  # what epoll_wait would have rounded up to 1 ms
    finally:
        selector.close()
        a.close()
        b.close()


def test_real_time_flights_run_on_the_precise_selector() -> None:
    async def selector_kind() -> type:
        return type(asyncio.get_running_loop()._selector)  # type: ignore[attr-defined]

    assert clock.run(selector_kind(), 1.0) is clock.PreciseSelector


def test_the_precise_selector_waits_as_epoll_does_where_select_cannot_take_its_descriptor(monkeypatch) -> None:
    selector = clock.PreciseSelector()

    def out_of_range(*args):
        raise ValueError("filedescriptor out of range in select()")

    monkeypatch.setattr(clock.select, "select", out_of_range)
    try:
        started = time.monotonic()
        assert selector.select(0.003) == []
        assert time.monotonic() - started >= 0.003  # it still waited, on epoll
        assert selector._wait_fd is None  # and so on: epoll's milliseconds
    finally:
        selector.close()
