"""The shell's commands: one line of text -> a frozen :class:`Command` value, or a :class:`CommandError` whose
message is one line (what is wrong, with a suggestion for typos, and the command's usage). No I/O, no swarm.

Also the command table (:data:`COMMANDS`: usage and help), the help text and the words that complete a line.
"""

from __future__ import annotations

import difflib
import math
import shlex
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any, dataclass_transform

from swarmctl.control.assignment import ASSIGNMENTS
from swarmctl.control.formation import SHAPES
from swarmctl.errors import ConfigError
from swarmctl.mission import (
    AVOIDANCE_MODES,
    MAX_ALTITUDE_M,
    MAX_DISTANCE_M,
    MAX_DURATION_S,
    MAX_SPACING_M,
    MAX_SPEED_MPS,
)

__all__ = [
    "COMMANDS", "DEFAULT_MOVE_SPEED_MPS", "DEFAULT_WAIT_TIMEOUT_S", "Abort", "Altitude",
    "Avoidance", "Command", "CommandError", "CommandSpec", "Formation", "Heading", "Help", "Hold", "Land", "Log",
    "Move", "Pause", "Quit", "Repulsion", "Resume", "RunMission", "Sleep", "Spacing", "Status", "Takeoff",
    "WaitMission", "WaitSettled", "completions", "help_text", "parse_command",
]

DEFAULT_MOVE_SPEED_MPS = 1.0
DEFAULT_WAIT_TIMEOUT_S = 60.0
MAX_REPULSION_GAIN = 100.0
MAX_SAFE_DISTANCE_M = 100.0


class CommandError(ConfigError):
    """A command that cannot be carried out as typed (or not now); the message is one line. Nothing was sent."""


# --------------------------------------------------------------------------------------------------- commands


@dataclass_transform(frozen_default=True)
class Command:
    """A parsed command. Each kind of command is a subclass, made a frozen dataclass by subclassing: its fields
    are the command's arguments (a command without arguments has none)."""

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        dataclass(frozen=True)(cls)


class Takeoff(Command):
    altitude_m: float | None = None


class Formation(Command):
    shape: str
    spacing_m: float | None = None
    heading_deg: float | None = None
    assignment: str | None = None


class Spacing(Command):
    spacing_m: float


class Heading(Command):
    heading_deg: float


class Move(Command):
    north_m: float
    east_m: float
    speed_mps: float | None = None


class Altitude(Command):
    altitude_m: float


class Avoidance(Command):
    """``planned`` (planned transitions and the safety layer) or ``paper`` (eq. 17-19 on unplanned steps)."""

    mode: str


class Repulsion(Command):
    """Exactly one of the fields is set: on/off, a new gain G, or a new safe distance L_safe."""

    enabled: bool | None = None
    gain: float | None = None
    safe_distance_m: float | None = None


class Hold(Command):
    """The leader stops where it is."""


class Land(Command):
    """Every vehicle lands; the command waits for touchdown."""


class Abort(Command):
    """Every vehicle lands now; any mission stops."""


class Status(Command):
    """The status table."""


class RunMission(Command):
    path: str
    wait: bool = True
    """From a script, the command lasts as long as the mission; False (``--no-wait``): only until it starts."""


class Pause(Command):
    """The running mission stops after its current step."""


class Resume(Command):
    """The paused mission goes on."""


class WaitSettled(Command):
    timeout_s: float | None = None


class WaitMission(Command):
    timeout_s: float | None = None


class Sleep(Command):
    seconds: float


class Log(Command):
    enabled: bool


class Help(Command):
    topic: str | None = None


class Quit(Command):
    leave_flying: bool = False


@dataclass(frozen=True)
class CommandSpec:
    """A command's name, its usage line and its one-line help."""

    name: str
    usage: str
    summary: str


COMMANDS: dict[str, CommandSpec] = {
    spec.name: spec
    for spec in (
        CommandSpec("takeoff", "takeoff [ALT]", "arm and climb to ALT m (default: the common altitude)"),
        CommandSpec(
            "formation",
            "formation SHAPE [spacing S] [heading DEG] [assign fixed|optimal]",
            f"fly into a formation: {', '.join(SHAPES)} (spacing and heading default to the current ones)",
        ),
        CommandSpec("spacing", "spacing S", "re-issue the current formation with spacing S m"),
        CommandSpec("heading", "heading DEG", "re-issue the current formation with heading DEG (0 north, 90 east)"),
        CommandSpec(
            "move", "move N E [speed V]", f"move the virtual leader to (N, E) at V m/s (default "
            f"{DEFAULT_MOVE_SPEED_MPS:g}); the formation follows",
        ),
        CommandSpec("altitude", "altitude ALT", "change the formation's common altitude to ALT m"),
        CommandSpec("repulsion", "repulsion on|off|gain G|safe D", "switch the virtual repulsion, or set G or L_safe"),
        CommandSpec(
            "avoidance", "avoidance planned|paper",
            "planned: plan each formation change and brake in time (default); paper: eq. 17-19 only",
        ),
        CommandSpec("hold", "hold", "stop the virtual leader where it is; the formation holds"),
        CommandSpec("land", "land", "land every vehicle and wait for touchdown"),
        CommandSpec("abort", "abort", "every vehicle lands now (no confirmation); stops any mission"),
        CommandSpec("status", "status", "per vehicle: mode, armed, position, slot error, battery, link age"),
        CommandSpec(
            "run", "run MISSION [--no-wait]",
            "fly a mission file's steps (its takeoff is skipped when flying); a script goes on at once with --no-wait",
        ),
        CommandSpec("pause", "pause", "the running mission stops after its current step; the formation holds"),
        CommandSpec("resume", "resume", "the paused mission goes on"),
        CommandSpec(
            "wait", "wait settled|mission [timeout S]",
            f"wait until the formation has settled, or the mission has ended (default timeout "
            f"{DEFAULT_WAIT_TIMEOUT_S:g} s)",
        ),
        CommandSpec("sleep", "sleep S", "wait S seconds (the swarm keeps flying)"),
        CommandSpec("log", "log on|off", "start or stop writing control ticks to the flight log"),
        CommandSpec("help", "help [COMMAND]", "list the commands, or explain one"),
        CommandSpec(
            "quit", "quit [--leave-flying]", "land and leave; --leave-flying leaves a holding swarm in HOLD",
        ),
    )
}

def _usage(name: str) -> str:
    return f"usage: {COMMANDS[name].usage}"


def _fail(name: str, what: str) -> CommandError:
    return CommandError(f"{name}: {what}; {_usage(name)}")


def _suggest(word: str, options: Iterable[str]) -> str:
    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""


def _number(
    name: str, label: str, token: str, low: float, high: float, *, low_open: bool = True, unit: str = ""
) -> float:
    """A finite number within (low, high] (or [low, high]); the error names the command, the value and the range."""
    try:
        value = float(token)
    except ValueError:
        raise _fail(name, f"{label} {token!r} is not a number") from None
    lower_ok = value > low if low_open else value >= low
    if not (math.isfinite(value) and lower_ok and value <= high):
        unit_text = f" {unit}" if unit else ""
        bound = ">" if low_open else ">="
        raise CommandError(
            f"{name}: {label} {token} is not allowed; allowed: {bound} {low:g}{unit_text} and <= {high:g}{unit_text}"
        )
    return value


def _no_more(name: str, args: Sequence[str]) -> None:
    if args:
        raise _fail(name, f"unexpected argument {args[0]!r}")


def _one(name: str, args: Sequence[str], what: str) -> str:
    if not args:
        raise _fail(name, f"missing {what}")
    _no_more(name, args[1:])
    return args[0]


def _options(name: str, args: Sequence[str], allowed: Sequence[str]) -> dict[str, str]:
    """``key value`` pairs in any order, each key at most once."""
    found: dict[str, str] = {}
    i = 0
    while i < len(args):
        key = args[i]
        if key not in allowed:
            raise _fail(name, f"unknown option {key!r}{_suggest(key, allowed)}")
        if key in found:
            raise _fail(name, f"option {key!r} given twice")
        if i + 1 >= len(args):
            raise _fail(name, f"option {key!r} needs a value")
        found[key] = args[i + 1]
        i += 2
    return found


def _parse_formation(args: list[str]) -> Formation:
    if not args:
        raise _fail("formation", "missing SHAPE")
    shape = args[0]
    if shape not in SHAPES:
        raise CommandError(
            f"formation: {shape!r} is not a formation{_suggest(shape, SHAPES)}; shapes: {', '.join(SHAPES)}"
        )
    opts = _options("formation", args[1:], ("spacing", "heading", "assign"))
    spacing = heading = None
    if "spacing" in opts:
        spacing = _number("formation", "spacing", opts["spacing"], 0.0, MAX_SPACING_M, unit="m")
    if "heading" in opts:
        heading = _number("formation", "heading", opts["heading"], -360.0, 360.0, low_open=False, unit="deg")
    assignment = opts.get("assign")
    if assignment is not None and assignment not in ASSIGNMENTS:
        raise CommandError(
            f"formation: assign {assignment!r} is not an assignment{_suggest(assignment, ASSIGNMENTS)}; "
            f"allowed: {', '.join(ASSIGNMENTS)}"
        )
    return Formation(shape, spacing, heading, assignment)


def _parse_move(args: list[str]) -> Move:
    positional = args[:2]
    if len(positional) < 2 or any(p in ("speed",) for p in positional):
        raise _fail("move", "needs the destination N E (metres north and east)")
    north = _number("move", "N", positional[0], -MAX_DISTANCE_M, MAX_DISTANCE_M, low_open=False, unit="m")
    east = _number("move", "E", positional[1], -MAX_DISTANCE_M, MAX_DISTANCE_M, low_open=False, unit="m")
    opts = _options("move", args[2:], ("speed",))
    speed = None
    if "speed" in opts:
        speed = _number("move", "speed", opts["speed"], 0.0, MAX_SPEED_MPS, unit="m/s")
    return Move(north, east, speed)


def _parse_repulsion(args: list[str]) -> Repulsion:
    if not args:
        raise _fail("repulsion", "missing on, off, gain G or safe D")
    word, rest = args[0], args[1:]
    if word in ("on", "off"):
        _no_more("repulsion", rest)
        return Repulsion(enabled=word == "on")
    if word in ("gain", "safe"):
        value = _one("repulsion", rest, "G" if word == "gain" else "D")
        if word == "gain":
            return Repulsion(gain=_number("repulsion", "gain", value, 0.0, MAX_REPULSION_GAIN, unit="1/s"))
        return Repulsion(safe_distance_m=_number("repulsion", "safe", value, 0.0, MAX_SAFE_DISTANCE_M, unit="m"))
    raise _fail("repulsion", f"{word!r} is not a repulsion setting{_suggest(word, ('on', 'off', 'gain', 'safe'))}")


def _parse_wait(args: list[str]) -> WaitSettled | WaitMission:
    if not args:
        raise _fail("wait", "missing what to wait for (settled or mission)")
    what = args[0]
    if what not in ("settled", "mission"):
        raise _fail("wait", f"{what!r} is not something to wait for{_suggest(what, ('settled', 'mission'))}")
    opts = _options("wait", args[1:], ("timeout",))
    timeout = None
    if "timeout" in opts:
        timeout = _number("wait", "timeout", opts["timeout"], 0.0, MAX_DURATION_S, unit="s")
    return WaitSettled(timeout) if what == "settled" else WaitMission(timeout)


def _on_off(name: str, args: list[str]) -> bool:
    word = _one(name, args, "on or off")
    if word not in ("on", "off"):
        raise _fail(name, f"{word!r} is neither on nor off")
    return word == "on"


def _parse_takeoff(args: list[str]) -> Takeoff:
    if not args:
        return Takeoff()
    return Takeoff(_number("takeoff", "ALT", _one("takeoff", args, "ALT"), 0.0, MAX_ALTITUDE_M, unit="m"))


def _parse_spacing(args: list[str]) -> Spacing:
    return Spacing(_number("spacing", "spacing", _one("spacing", args, "S"), 0.0, MAX_SPACING_M, unit="m"))


def _parse_heading(args: list[str]) -> Heading:
    value = _one("heading", args, "DEG")
    return Heading(_number("heading", "heading", value, -360.0, 360.0, low_open=False, unit="deg"))


def _parse_altitude(args: list[str]) -> Altitude:
    return Altitude(_number("altitude", "ALT", _one("altitude", args, "ALT"), 0.0, MAX_ALTITUDE_M, unit="m"))


def _parse_avoidance(args: list[str]) -> Avoidance:
    mode = _one("avoidance", args, "planned or paper")
    if mode not in AVOIDANCE_MODES:
        raise _fail("avoidance", f"{mode!r} is not an avoidance mode{_suggest(mode, AVOIDANCE_MODES)}")
    return Avoidance(mode)


def _parse_sleep(args: list[str]) -> Sleep:
    return Sleep(_number("sleep", "S", _one("sleep", args, "S (seconds)"), 0.0, MAX_DURATION_S, unit="s"))


def _parse_help(args: list[str]) -> Help:
    if not args:
        return Help()
    topic = _one("help", args, "COMMAND").lower()
    if topic not in COMMANDS:
        raise CommandError(f"help: {topic!r} is not a command{_suggest(topic, COMMANDS)}; type help for the list")
    return Help(topic)


def _parse_run(args: list[str]) -> RunMission:
    words = [a for a in args if a != "--no-wait"]
    if len(words) == 1 and words[0].startswith("--"):
        raise _fail("run", f"unknown option {words[0]!r}{_suggest(words[0], ('--no-wait',))}")
    path = _one("run", words, "MISSION (a mission file)")
    if len(args) - len(words) > 1:
        raise _fail("run", "--no-wait is given once")
    return RunMission(path, wait=len(words) == len(args))


def _parse_quit(args: list[str]) -> Quit:
    if not args:
        return Quit()
    flag = _one("quit", args, "--leave-flying")
    if flag != "--leave-flying":
        raise _fail("quit", f"unknown option {flag!r}{_suggest(flag, ('--leave-flying',))}")
    return Quit(leave_flying=True)


def _without_arguments(name: str, kind: Callable[[], Command]) -> Callable[[list[str]], Command]:
    def parse(args: list[str]) -> Command:
        _no_more(name, args)
        return kind()

    return parse


_PARSERS: dict[str, Callable[[list[str]], Command]] = {
    "takeoff": _parse_takeoff,
    "formation": _parse_formation,
    "spacing": _parse_spacing,
    "heading": _parse_heading,
    "move": _parse_move,
    "altitude": _parse_altitude,
    "repulsion": _parse_repulsion,
    "avoidance": _parse_avoidance,
    "run": _parse_run,
    "wait": _parse_wait,
    "sleep": _parse_sleep,
    "log": lambda args: Log(_on_off("log", args)),
    "help": _parse_help,
    "quit": _parse_quit,
    **{
        name: _without_arguments(name, kind)
        for name, kind in (
            ("hold", Hold), ("land", Land), ("abort", Abort), ("status", Status), ("pause", Pause), ("resume", Resume)
        )
    },
}
"""Each command's parser: its arguments (the words after its name) -> the command."""


def parse_command(line: str) -> Command | None:
    """One line -> a :class:`Command`; None for a blank line or a comment (``# ...``).

    Raises :class:`CommandError` with a one-line message for anything else that is not a valid command.
    """
    try:
        words = shlex.split(line, comments=True)
    except ValueError as exc:
        raise CommandError(f"cannot read the line ({exc}); quote paths with spaces") from None
    if not words:
        return None
    name, args = words[0].lower(), words[1:]
    if name not in COMMANDS:
        raise CommandError(f"{words[0]!r} is not a command{_suggest(name, COMMANDS)}; type help for the list")
    return _PARSERS[name](args)


def help_text(topic: str | None = None) -> str:
    """The command table, or one command's usage and help."""
    if topic is not None:
        spec = COMMANDS[topic]
        return f"{spec.usage}\n  {spec.summary}"
    width = max(len(spec.usage) for spec in COMMANDS.values())
    lines = [f"  {spec.usage:<{width}}  {spec.summary}" for spec in COMMANDS.values()]
    return "commands:\n" + "\n".join(lines) + "\nend of input (Ctrl-D) lands and exits; Ctrl-C lands and exits 130"


_WORD_ARGUMENTS: dict[str, tuple[str, ...]] = {
    "repulsion": ("on", "off", "gain", "safe"),
    "avoidance": AVOIDANCE_MODES,
    "log": ("on", "off"),
    "help": tuple(COMMANDS),
    "quit": ("--leave-flying",),
    "wait": ("settled", "mission"),
}


def completions(text: str) -> list[str]:
    """Words that may complete the last word of ``text`` (the line up to the cursor): commands, shapes, options."""
    words = text.split()
    if not text or text[-1].isspace():
        words.append("")
    current, before = words[-1], words[:-1]
    if not before:
        options: Sequence[str] = tuple(COMMANDS)
    else:
        name = before[0]
        if name == "formation":
            if len(before) == 1:
                options = SHAPES
            elif before[-1] == "assign":
                options = ASSIGNMENTS
            elif before[-1] in ("spacing", "heading"):
                options = ()
            else:
                options = tuple(k for k in ("spacing", "heading", "assign") if k not in before)
        elif name == "move" and len(before) == 3:
            options = ("speed",)
        elif name == "wait" and len(before) == 2:
            options = ("timeout",)
        elif name == "run" and len(before) == 2:
            options = ("--no-wait",)
        elif len(before) == 1:
            options = _WORD_ARGUMENTS.get(name, ())
        else:
            options = ()
    return [word for word in options if word.startswith(current)]
