"""Console output that never blocks the event loop: :class:`ConsoleWriter`.

A write to a terminal or a pipe blocks while nobody reads it (Ctrl-S on a terminal, a pager left unscrolled, a
stalled SSH session). Written on the event loop's thread, that would stop the control loop, the setpoint
senders, the safety monitor and the signal handlers with it. So the operator's lines go through a bounded queue
to a thread of their own: a line that finds the queue full is dropped and counted, and the count is said once
the console reads again. The flight log has every event whatever the console does.
"""

from __future__ import annotations

import queue
import sys
import threading
from typing import TextIO

__all__ = ["ConsoleWriter"]


class ConsoleWriter:
    """Writes lines to ``stream`` (None: whatever ``sys.stdout`` is when the line is written, so that inside
    prompt_toolkit's ``patch_stdout`` lines go above the prompt) from its own thread; at most ``limit`` wait."""

    def __init__(self, stream: TextIO | None = None, limit: int = 1000) -> None:
        self._stream = stream
        self._queue: queue.Queue[str | None] = queue.Queue(maxsize=limit)
        self._lock = threading.Lock()
        self._dropped = 0
        self.broken = False
        """The stream refused a write (a closed pipe, ``| head``): nothing more is written to it."""
        self._thread = threading.Thread(target=self._run, name="console", daemon=True)
        self._thread.start()

    def write(self, text: str, end: str = "\n", *, droppable: bool = False) -> None:
        """Queue ``text + end``; never waits. ``droppable``: a line that may go unsaid if it cannot be written
        (a live status line, soon replaced), not counted when it is dropped."""
        if self.broken:
            return
        try:
            self._queue.put_nowait(text + end)
        except queue.Full:
            if not droppable:
                with self._lock:
                    self._dropped += 1

    def __call__(self, text: str) -> None:
        self.write(text)

    def close(self, timeout_s: float = 5.0) -> None:
        """Write what waits (for at most ``timeout_s``: a console still not reading is given up on), then end."""
        if not self._thread.is_alive():
            return
        try:
            self._queue.put(None, timeout=timeout_s)
        except queue.Full:
            return
        self._thread.join(timeout_s)

    def _run(self) -> None:
        while (text := self._queue.get()) is not None:
            self._put(self._dropped_note(" the console was not reading;") + text)
        self._put(self._dropped_note(""))

    def _dropped_note(self, why: str) -> str:
        with self._lock:
            dropped, self._dropped = self._dropped, 0
        if not dropped:
            return ""
        return f"({dropped} console line{'s' if dropped > 1 else ''} not shown:{why} a --log has every event)\n"

    def _put(self, text: str) -> None:
        if not text or self.broken:
            return
        stream = sys.stdout if self._stream is None else self._stream
        try:
            try:
                stream.write(text)
            except UnicodeEncodeError:  # a console that cannot show every character (a name with "ö" on ASCII)
                encoding = getattr(stream, "encoding", None) or "ascii"
                stream.write(text.encode(encoding, "backslashreplace").decode(encoding))
            stream.flush()
        except (OSError, ValueError):  # closed: the flight must not stop for it, and the log has the events
            self.broken = True
