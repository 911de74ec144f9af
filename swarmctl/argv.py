"""The command lines' parser: :class:`ArgumentParser`, argparse with a bad command line said in one line."""

from __future__ import annotations

import argparse
import math
import re
import sys
from collections.abc import Callable
from typing import NoReturn

from swarmctl.errors import SwarmError

__all__ = [
    "MAX_SEED", "ArgumentParser", "explained", "integer", "non_negative_number", "positive_number", "run_main", "seed",
]


class ArgumentParser(argparse.ArgumentParser):
    """argparse's parser whose error is one line, ``PROG: what is wrong (PROG --help says what is allowed)``, and
    exit 2, instead of the usage block and then the error (its sub-commands' parsers are of this class too)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: {explained(message, self.prog)}\n")


def explained(message: str, prog: str) -> str:
    """argparse's ``message`` with what to do about it: where the allowed values are said, and how to give an
    option a value that starts with '-' (argparse takes ``--wind -1,0,0`` for an option without its value)."""
    option = re.match(r"argument (-[-\w]+)(?:/-[-\w]+)*: expected one argument", message)
    if option:
        return f"{message} (none given, or one that starts with '-': give that as {option.group(1)}=VALUE)"
    return message if "allowed:" in message else f"{message} ({prog} --help says what is allowed)"



MAX_SEED = 2**32 - 1
"""The largest seed a command line takes (numpy's seed sequences take any, the missions' ``seed`` this range)."""


def integer(low: int, high: int | None = None) -> Callable[[str], int]:
    """An argparse ``type``: an integer from ``low`` to ``high`` (None: no upper limit), else one line naming it."""
    allowed = f"an integer {low}..{high}" if high is not None else f"an integer >= {low}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer; allowed: {allowed}") from None
        if value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"{value} is out of range; allowed: {allowed}")
        return value

    return parse


def positive_number(text: str) -> float:
    """An argparse ``type``: a finite number > 0."""
    value = _number(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{text!r}: allowed: a finite number > 0")
    return value


def non_negative_number(text: str) -> float:
    """An argparse ``type``: a finite number >= 0."""
    value = _number(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: allowed: a finite number >= 0")
    return value


def _number(text: str) -> float:
    """``text`` as a finite number, else NaN (which every limit refuses)."""
    try:
        value = float(text)
    except ValueError:
        return math.nan
    return value if math.isfinite(value) else math.nan


seed = integer(0, MAX_SEED)
"""An argparse ``type`` for ``--seed``: an integer 0..MAX_SEED."""


def run_main(main: Callable[[], int], prog: str) -> NoReturn:
    """A ``python -m`` entry point: ``main``'s exit code, or an error swarmctl reports (a bad option value found
    after parsing, a mission refused) as one line ``PROG: ...`` with its exit code, not a traceback."""
    try:
        code = main()
    except SwarmError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        code = exc.exit_code
    raise SystemExit(code)
