"""Where the shell's command lines come from: a terminal (prompt_toolkit: completion, history, a live status bar),
a pipe or a file (scripts, each line echoed with its number), or a list (tests and embedding). Its messages go
through a :class:`~swarmctl.console.ConsoleWriter`."""

from __future__ import annotations

import asyncio
import contextlib
import os
import stat
import sys
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, Protocol

from swarmctl.shell.commands import completions

__all__ = ["InputInterrupted", "LineSource", "ListSource", "PromptSource", "ScriptSource", "history_path"]


class InputInterrupted(Exception):
    """Ctrl-C typed at the prompt: the session ends as on SIGINT."""


class LineSource(Protocol):
    """Where command lines come from. ``readline`` returns None at the end of input; ``label`` names line N."""

    interactive: bool

    async def readline(self) -> str | None: ...

    def label(self, number: int) -> str: ...

    def echo(self, number: int, line: str) -> str | None: ...


class _NumberedLines:
    """Lines read in order without a terminal: errors name line N, and each line is echoed with its number."""

    interactive = False

    def label(self, number: int) -> str:
        return f"line {number}"

    def echo(self, number: int, line: str) -> str | None:
        text = line.strip()
        return f"swarm:{number}> {text}" if text else None


class ScriptSource(_NumberedLines):
    """Lines from a pipe or a file, read without blocking the event loop; each line is echoed with its number."""

    def __init__(self, stream: Any = None) -> None:
        self.stream = stream if stream is not None else sys.stdin
        self._reader: asyncio.StreamReader | None = None
        self._transport: asyncio.BaseTransport | None = None
        self._regular = False

    async def _open(self) -> None:
        fd = self.stream.fileno()
        mode = os.fstat(fd).st_mode
        if stat.S_ISREG(mode) or (stat.S_ISCHR(mode) and not os.isatty(fd)):
            # A regular file, or a device such as /dev/null, never blocks (and the selector refuses both).
            self._regular = True
            return
        loop = asyncio.get_running_loop()
        self._reader = asyncio.StreamReader()
        self._transport, _ = await loop.connect_read_pipe(
            lambda: asyncio.StreamReaderProtocol(self._reader), self.stream  # type: ignore[arg-type]
        )

    async def readline(self) -> str | None:
        if self._reader is None and not self._regular:
            await self._open()
        if self._regular:
            line = self.stream.readline()
            return line if line else None
        assert self._reader is not None
        data = await self._reader.readline()
        return data.decode("utf-8", errors="replace") if data else None

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()


class ListSource(_NumberedLines):
    """Lines from a list (tests and embedding), read like a script."""

    def __init__(self, lines: Iterable[str]) -> None:
        self._lines = list(lines)

    async def readline(self) -> str | None:
        await asyncio.sleep(0)
        return self._lines.pop(0) + "\n" if self._lines else None


class PromptSource:
    """Lines typed at a terminal: prompt_toolkit with completion, history and a live status bar."""

    interactive = True

    def __init__(self, toolbar: Callable[[], str], history_path: Path | None) -> None:
        from prompt_toolkit import PromptSession
        from prompt_toolkit.completion import Completer, Completion
        from prompt_toolkit.history import FileHistory, InMemoryHistory

        class _Completer(Completer):
            def get_completions(self, document: Any, complete_event: Any) -> Iterable[Completion]:
                text = document.text_before_cursor
                current = "" if not text or text[-1].isspace() else text.split()[-1]
                for word in completions(text):
                    yield Completion(word, start_position=-len(current))

        history: Any = InMemoryHistory()
        if history_path is not None:
            with contextlib.suppress(OSError):
                history_path.touch(exist_ok=True)
                history = FileHistory(str(history_path))
        self.session: Any = PromptSession(
            completer=_Completer(), history=history, bottom_toolbar=toolbar, refresh_interval=0.5,
            complete_while_typing=False,
        )

    async def readline(self) -> str | None:
        try:
            return str(await self.session.prompt_async("swarm> ", handle_sigint=False))
        except EOFError:
            return None
        except KeyboardInterrupt:
            # Ctrl-C is a key in the terminal's raw mode. A KeyboardInterrupt escaping a task would stop the
            # event loop itself (and the control loop with it), so it becomes an ordinary exception here.
            raise InputInterrupted() from None

    def label(self, number: int) -> str:
        return "error"

    def echo(self, number: int, line: str) -> str | None:
        return None


def history_path() -> Path:
    """``$SWARMCTL_HISTORY``, or ``~/.swarmctl_history``."""
    return Path(os.environ.get("SWARMCTL_HISTORY") or Path.home() / ".swarmctl_history")
