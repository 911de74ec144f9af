"""The console never holds up the flight: writes go through a thread of their own, and a console that stops
reading loses lines (counted, then said), never time on the event loop."""

from __future__ import annotations

import io
import threading

from swarmctl.console import ConsoleWriter
from swarmctl.outputs import Progress


class StoppedConsole(io.StringIO):
    """A console that does not read until ``reading`` is set (a terminal after Ctrl-S, an unscrolled pager)."""

    def __init__(self) -> None:
        super().__init__()
        self.reading = threading.Event()
        self.writers: set[str] = set()

    def write(self, text: str) -> int:
        self.writers.add(threading.current_thread().name)
        self.reading.wait(10.0)
        return super().write(text)

    def isatty(self) -> bool:
        return True


def test_a_console_that_does_not_read_does_not_hold_up_the_writer() -> None:
    console = StoppedConsole()
    writer = ConsoleWriter(console)
    writer.write("step 3/5 wedge formation")
    writer.write("uav2: telemetry stale")  # returns although the first line is still not written
    assert console.getvalue() == ""
    console.reading.set()
    writer.close()
    assert console.getvalue() == "step 3/5 wedge formation\nuav2: telemetry stale\n"
    assert console.writers == {"console"}


def test_lines_that_find_the_queue_full_are_counted_and_said_once_the_console_reads() -> None:
    console = StoppedConsole()
    writer = ConsoleWriter(console, limit=2)
    writer.write("line 0")
    while not console.writers:  # the console thread holds line 0, stuck in the write
        threading.Event().wait(0.001)
    for k in range(1, 6):
        writer.write(f"line {k}")  # two wait in the queue; three find it full
    writer.write("status", end="", droppable=True)  # a live status line is dropped without a word
    console.reading.set()
    writer.close()
    assert console.getvalue().splitlines() == [
        "line 0",
        "(3 console lines not shown: the console was not reading; a --log has every event)",
        "line 1",
        "line 2",
    ]


def test_a_closed_console_is_given_up_on_without_an_error() -> None:
    class Closed(io.StringIO):
        def write(self, text: str) -> int:
            raise BrokenPipeError

    writer = ConsoleWriter(Closed())
    writer.write("first")
    writer.close()
    assert writer.broken
    writer.write("second")  # nothing raised, nothing queued


def test_the_flights_progress_is_written_off_the_event_loops_thread() -> None:
    console = StoppedConsole()
    progress = Progress(console)
    progress.event("step 2/4 row formation")
    progress.event("[  12.00 s] uav3: telemetry stale: every vehicle holds")
    console.reading.set()
    progress.close()
    assert "uav3: telemetry stale" in console.getvalue()
    assert console.writers == {"console"}


def test_a_line_the_console_cannot_encode_is_shown_escaped_and_the_next_ones_still_are() -> None:
    class Ascii(io.StringIO):
        encoding = "ascii"

        def write(self, text: str) -> int:
            text.encode("ascii")  # what a console in the C locale does
            return super().write(text)

    console = Ascii()
    writer = ConsoleWriter(console)
    writer.write("--log /tmp/fl\u00fcge: written")
    writer.write("step 2/4 row formation")
    writer.close()
    assert not writer.broken
    assert console.getvalue() == "--log /tmp/fl\\xfcge: written\nstep 2/4 row formation\n"
