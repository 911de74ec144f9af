"""YAML with file and line: the mission file read (bounded), composed into nodes (``yaml.compose``), and every
value read from a node with its type and range checked.

Every problem becomes one :class:`~swarmctl.errors.MissionError` whose text is exactly one line::

    <file>:<line>: <what is wrong>; <what is allowed>

Line numbers come from the YAML nodes themselves, never from a guess, so the line is the one holding the
offending key or value. Typos get a suggestion (``did you mean 'wedge'?``).
"""

from __future__ import annotations

import datetime
import difflib
import math
import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NoReturn, TypeVar

import yaml
import yaml.constructor

from swarmctl.errors import ConfigError, MissionError
from swarmctl.mission.model import MAX_ALTITUDE_M, MAX_DISTANCE_M, MAX_DURATION_S, MAX_FILE_BYTES, MAX_NESTING

_T = TypeVar("_T")

_STANDARD_TAG_PREFIX = "tag:yaml.org,2002:"
# Plain data only: no python/* objects, no binary, no sets, no merge tricks.
_ALLOWED_TAGS = frozenset(
    _STANDARD_TAG_PREFIX + t for t in ("str", "int", "float", "bool", "null", "seq", "map", "timestamp")
)
_PLAIN_FLOAT = re.compile(r"^[-+]?(\d+(\.\d*)?|\.\d+)([eE][-+]?\d+)$")


def suggestion(word: str, options: Sequence[str]) -> str:
    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""


def shown(value: object) -> str:
    """A value as it appears in a message: short, and on one line (repr escapes newlines)."""
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def type_name(node: yaml.Node, value: object = None) -> str:
    if isinstance(node, yaml.MappingNode):
        return "a mapping"
    if isinstance(node, yaml.SequenceNode):
        return "a list"
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    if isinstance(value, int):
        return f"the integer {value}"
    if isinstance(value, float):
        return f"the number {value:g}"
    if isinstance(value, str):
        return f"the string {shown(value)}"
    if isinstance(value, (datetime.date, datetime.datetime)):
        return f"the date {value}"
    return f"a {type(value).__name__}"


def _yaml_error_text(exc: yaml.MarkedYAMLError) -> str:
    """``<line>: invalid YAML: ...`` for a PyYAML error, pointing at the line a user has to fix.

    PyYAML notices an unclosed quote or bracket only where the text ends, so for those the line that opened it
    is the one to report; for everything else it is the line where the problem was found.
    """
    problem_line = exc.problem_mark.line + 1 if exc.problem_mark is not None else None
    context_line = exc.context_mark.line + 1 if exc.context_mark is not None else None
    problem = one_line(exc.problem or "malformed YAML")
    context = one_line(exc.context or "")
    unclosed = "quoted scalar" in context or "flow" in context
    if context_line is not None and (unclosed or problem_line is None):
        noticed = f", noticed at line {problem_line}" if problem_line not in (None, context_line) else ""
        return f"{context_line}: invalid YAML: {problem} ({context} that starts here{noticed})"
    line = problem_line or 1
    if context and context_line not in (None, line):
        return f"{line}: invalid YAML: {problem} ({context} at line {context_line})"
    return f"{line}: invalid YAML: {problem}" + (f" ({context})" if context else "")


def _number_text(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e15 else f"{x:g}"


def _keys_words(allowed: Sequence[str]) -> str:
    return "keys " + ", ".join(allowed) if allowed else "no keys"


def line_of(node: yaml.Node) -> int:
    return node.start_mark.line + 1


def one_line(text: str) -> str:
    return " ".join(str(text).split())


@dataclass(frozen=True)
class Entry:
    """One key of a YAML mapping: the key's node (for 'unknown key' errors) and the value's node."""

    key_node: yaml.ScalarNode
    value: yaml.Node


@dataclass(frozen=True)
class Range:
    """An allowed interval of numbers, which also words itself for the 'allowed:' part of a message."""

    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    high_open: bool = False

    def contains(self, x: float) -> bool:
        above = x > self.low if self.low_open else x >= self.low
        below = x < self.high if self.high_open else x <= self.high
        return above and below

    def words(self, noun: str = "a number") -> str:
        parts = []
        if self.low > -math.inf:
            parts.append(f"{'>' if self.low_open else '>='} {_number_text(self.low)}")
        if self.high < math.inf:
            parts.append(f"{'<' if self.high_open else '<='} {_number_text(self.high)}")
        return f"{noun} {' and '.join(parts)}" if parts else f"a finite {noun.removeprefix('a ')}"


ANY = Range()
ALTITUDE = Range(0.0, MAX_ALTITUDE_M, low_open=True)
DURATION = Range(0.0, MAX_DURATION_S, low_open=True)


class _TooDeep(Exception):
    def __init__(self, line: int) -> None:
        super().__init__(line)
        self.line = line


class _BoundedLoader(yaml.SafeLoader):
    """PyYAML's safe loader with a bound on nesting: the composer recurses once per level, so 1000 nested
    brackets would end in a RecursionError."""

    _depth = 0

    def compose_node(self, parent: yaml.Node | None, index: int) -> yaml.Node | None:
        self._depth += 1
        try:
            if self._depth > MAX_NESTING:
                # types-PyYAML leaves Parser.peek_event unannotated (only --strict reports the call)
                raise _TooDeep(self.peek_event().start_mark.line + 1)  # type: ignore[no-untyped-call, unused-ignore]
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


class Reader:
    """Typed access to YAML nodes; every failure becomes a one-line MissionError at the node's line."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.warnings: list[str] = []
        """Contradictions that are still safe to fly: said, not refused."""
        self._constructor = yaml.constructor.SafeConstructor()

    def fail(self, where: yaml.Node | int, what: str, allowed: str) -> NoReturn:
        line = where if isinstance(where, int) else line_of(where)
        raise MissionError(f"{self.source}:{line}: {one_line(what)}; allowed: {one_line(allowed)}")

    def warn(self, where: yaml.Node | int, what: str) -> None:
        """Say (not refuse) a contradiction that is still safe to fly: ``<file>:<line>: warning: <what>``."""
        line = where if isinstance(where, int) else line_of(where)
        self.warnings.append(f"{self.source}:{line}: warning: {what}")

    def build(self, make: Callable[[], _T], where: yaml.Node | int, path: str, owner: str) -> _T:
        """Call a parameter constructor; its ConfigError/ValueError/TypeError becomes a MissionError at ``where``."""
        try:
            return make()
        except (ConfigError, ValueError, TypeError) as exc:
            if isinstance(exc, MissionError):
                raise
            allowed = owner if owner.startswith("a ") else f"values {owner} accepts (see missions/README.md)"
            self.fail(where, f"{path}: {one_line(str(exc))}", allowed)

    def compose(self, text: str) -> yaml.Node:
        if len(text) > MAX_FILE_BYTES:
            self.fail(1, f"the mission is longer than {MAX_FILE_BYTES // 1024} KiB",
                      f"a mission of at most {MAX_FILE_BYTES // 1024} KiB")
        try:
            node = yaml.compose(text, Loader=_BoundedLoader)
        except _TooDeep as exc:
            self.fail(exc.line, f"the YAML is nested more than {MAX_NESTING} levels deep",
                      f"at most {MAX_NESTING} levels of lists and mappings")
        except yaml.MarkedYAMLError as exc:
            raise MissionError(
                f"{self.source}:{_yaml_error_text(exc)}; "
                "allowed: well-formed YAML (check indentation, colons, quotes and brackets; no tabs)"
            ) from exc
        except yaml.reader.ReaderError as exc:
            line = text[: exc.position].count("\n") + 1
            code = exc.character if isinstance(exc.character, int) else ord(str(exc.character)[:1] or "\0")
            raise MissionError(
                f"{self.source}:{line}: invalid YAML: the control character U+{code:04X} is not allowed; "
                "allowed: printable text"
            ) from exc
        except yaml.YAMLError as exc:  # any other YAML failure has no mark; report it at the top
            raise MissionError(
                f"{self.source}:1: invalid YAML: {one_line(str(exc))}; allowed: well-formed YAML"
            ) from exc
        if node is None:
            self.fail(1, "the mission is empty", "a mapping with at least name, vehicles and steps")
        return node

    def check_tag(self, node: yaml.Node, path: str) -> None:
        if node.tag not in _ALLOWED_TAGS:
            tag = node.tag.replace(_STANDARD_TAG_PREFIX, "!!")
            self.fail(
                node,
                f"{path}: the YAML tag {shown(tag)} is not supported",
                "plain YAML values (numbers, strings, booleans, null, lists, mappings)",
            )

    def scalar(self, node: yaml.Node, path: str) -> object:
        """The Python value of a scalar node (int, float, bool, str, None, date); lists and mappings fail."""
        self.check_tag(node, path)
        if not isinstance(node, yaml.ScalarNode):
            return node  # callers test the type; a node stands for "not a scalar"
        try:
            value = self._constructor.construct_object(node, deep=True)
        except (yaml.constructor.ConstructorError, ValueError) as exc:
            self.fail(
                node,
                f"{path}: {shown(node.value)} cannot be read ({one_line(str(exc))})",
                "plain YAML values",
            )
        # YAML 1.1 reads 1e3 (no dot) as a string; a user means the number.
        if isinstance(value, str) and node.style is None and _PLAIN_FLOAT.match(value):
            return float(value)
        return value

    def mapping(
        self,
        node: yaml.Node,
        path: str,
        allowed: Sequence[str],
        required: Sequence[str] = (),
        what: str = "a mapping",
    ) -> dict[str, Entry]:
        """The entries of a mapping node, refusing duplicate, unknown and missing keys."""
        self.check_tag(node, path)
        if not isinstance(node, yaml.MappingNode):
            value = self.scalar(node, path) if isinstance(node, yaml.ScalarNode) else None
            self.fail(node, f"{path}: expected a mapping, got {type_name(node, value)}", what)
        entries: dict[str, Entry] = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, yaml.ScalarNode):
                self.fail(
                    key_node,
                    f"{path}: a key must be a plain name, got {type_name(key_node)}",
                    _keys_words(allowed),
                )
            key = str(key_node.value)
            if key in entries:
                first = line_of(entries[key].key_node)
                key_path = key if path == "mission" else f"{path}.{key}"
                self.fail(
                    key_node, f"{key_path}: duplicate key (first given at line {first})", "each key once"
                )
            if key not in allowed:
                hint = " (merge keys are not supported)" if key == "<<" else suggestion(key, allowed)
                self.fail(key_node, f"{path}: unknown key {shown(key)}{hint}", _keys_words(allowed))
            entries[key] = Entry(key_node, value_node)
        missing = [key for key in required if key not in entries]
        if missing:
            self.fail(
                node,
                f"{path}: missing required key {shown(missing[0])}",
                "a mapping with " + ", ".join(required) + (" (required)" if len(required) > 1 else ""),
            )
        return entries

    def sequence(self, node: yaml.Node, path: str, what: str) -> list[yaml.Node]:
        self.check_tag(node, path)
        if not isinstance(node, yaml.SequenceNode):
            value = self.scalar(node, path) if isinstance(node, yaml.ScalarNode) else None
            self.fail(node, f"{path}: expected a list, got {type_name(node, value)}", what)
        return list(node.value)

    def string(self, node: yaml.Node, path: str, allow_empty: bool = False) -> str:
        value = self.scalar(node, path)
        if not isinstance(value, str):
            self.fail(
                node, f"{path}: expected a string, got {type_name(node, value)}", "a string (quote it)"
            )
        if not allow_empty and not value.strip():
            self.fail(node, f"{path}: must not be empty", "a non-empty string")
        return value

    def boolean(self, node: yaml.Node, path: str) -> bool:
        value = self.scalar(node, path)
        if not isinstance(value, bool):
            self.fail(node, f"{path}: expected true or false, got {type_name(node, value)}", "true, false")
        return value

    def integer(self, node: yaml.Node, path: str, allowed: Range) -> int:
        value = self.scalar(node, path)
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(
                node,
                f"{path}: expected an integer, got {type_name(node, value)}",
                allowed.words("an integer"),
            )
        if not allowed.contains(value):
            self.fail(node, f"{path}: {value} is out of range", allowed.words("an integer"))
        return value

    def number(self, node: yaml.Node, path: str, allowed: Range) -> float:
        value = self.scalar(node, path)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(node, f"{path}: expected a number, got {type_name(node, value)}", allowed.words())
        number = float(value)
        if not math.isfinite(number):
            self.fail(node, f"{path}: {number} is not a finite number", allowed.words())
        if not allowed.contains(number):
            self.fail(node, f"{path}: {number:g} is out of range", allowed.words())
        return number

    def optional_number(self, node: yaml.Node, path: str, allowed: Range) -> float | None:
        if isinstance(node, yaml.ScalarNode) and self.scalar(node, path) is None:
            return None
        return self.number(node, path, allowed)

    def choice(self, node: yaml.Node, path: str, options: Sequence[str], noun: str) -> str:
        value = self.scalar(node, path)
        if not isinstance(value, str):
            self.fail(node, f"{path}: expected {noun}, got {type_name(node, value)}", ", ".join(options))
        if value not in options:
            self.fail(
                node,
                f"{path}: {shown(value)} is not {noun}{suggestion(value, options)}",
                ", ".join(options),
            )
        return value

    def vector(self, node: yaml.Node, path: str, size: int, names: str, allowed: Range) -> tuple[float, ...]:
        what = f"a list of {size} numbers [{names}]"
        items = self.sequence(node, path, what)
        if len(items) != size:
            self.fail(node, f"{path}: expected {size} numbers, got {len(items)}", what)
        return tuple(self.number(item, f"{path}[{i}]", allowed) for i, item in enumerate(items))

    def point(self, node: yaml.Node, path: str) -> tuple[float, float]:
        north, east = self.vector(node, path, 2, "north, east", Range(-MAX_DISTANCE_M, MAX_DISTANCE_M))
        return (north, east)


def read_bounded(source: str) -> bytes:
    """The bytes of a regular file of at most MAX_FILE_BYTES; a FIFO, a device or a directory is refused without
    reading it (opened non-blocking, so that a FIFO with no writer cannot hang the check)."""
    import stat

    def refuse(what: str, allowed: str = "a readable YAML file") -> NoReturn:
        # No line to point at: the file itself is the problem.
        raise MissionError(f"{source}: {what}; allowed: {allowed}")

    try:
        fd = os.open(source, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as exc:
        refuse(f"cannot read mission file ({exc.strerror or type(exc).__name__})")
    try:
        with os.fdopen(fd, "rb") as f:
            info = os.fstat(f.fileno())
            if not stat.S_ISREG(info.st_mode):
                kind = "a directory" if stat.S_ISDIR(info.st_mode) else (
                    "a FIFO" if stat.S_ISFIFO(info.st_mode) else "a device or socket")
                refuse(f"cannot read mission file (it is {kind}, not a regular file)")
            data = f.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        refuse(f"cannot read mission file ({exc.strerror or type(exc).__name__})")
    if len(data) > MAX_FILE_BYTES:
        refuse(
            f"the mission file is larger than {MAX_FILE_BYTES // 1024} KiB",
            f"a mission file of at most {MAX_FILE_BYTES // 1024} KiB",
        )
    return data
