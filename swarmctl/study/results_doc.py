"""docs/results.md is partly written by the studies: each owns a section between its two marker comments, and
writing it again replaces that section (or appends it), leaving the rest of the file as it is."""

from __future__ import annotations

import io
import sys
from collections.abc import Iterator
from contextlib import contextmanager, redirect_stdout
from pathlib import Path
from typing import TextIO

from swarmctl.errors import ConfigError

__all__ = ["check_results_folder", "printed", "write_section"]


def check_results_folder(docs: Path | str) -> None:
    """A ``--results`` folder that is not there is a clear error, said before a study runs (not after it)."""
    if not Path(docs).is_dir():
        raise ConfigError(f"--results {docs}: not a directory (give the folder of results.md, e.g. docs/)")


def write_section(docs: Path, begin: str, end: str, section: str) -> Path:
    """Put ``section`` (which starts with ``begin`` and ends with ``end``) into ``docs/results.md``, replacing
    the one there, or at the end."""
    path = docs / "results.md"
    text = path.read_text() if path.exists() else "# Results\n"
    if begin in text and end in text.split(begin, 1)[1]:
        before, rest = text.split(begin, 1)
        after = rest.split(end, 1)[1]
        text = before + section + after
    else:
        text = text.rstrip("\n") + "\n\n" + section + "\n"
    path.write_text(text)
    return path


class _Tee(io.StringIO):
    def __init__(self, out: TextIO) -> None:
        super().__init__()
        self._out = out

    def write(self, text: str) -> int:
        self._out.write(text)
        return super().write(text)

    def flush(self) -> None:
        self._out.flush()


@contextmanager
def printed() -> Iterator[io.StringIO]:
    """What the body prints, still printed, and kept (``.getvalue()``) for a results section."""
    tee = _Tee(sys.stdout)
    with redirect_stdout(tee):
        yield tee
