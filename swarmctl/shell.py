"""The interactive shell: fly the swarm by hand, one command at a time, while the formation loop keeps its rate.

Three layers, so that each can be tested alone:

- **Parsing** (:func:`parse_command`): one line of text -> a frozen :class:`Command` value, or a
  :class:`CommandError` whose message is one line (what is wrong, with a suggestion for typos, and the
  command's usage). No I/O, no swarm.
- **Execution** (:class:`Shell`): a command -> an action on the fleet. Flying commands become the same
  :mod:`swarmctl.mission` steps a mission file gives, carried out by :meth:`MissionRun.execute
  <swarmctl.replay.MissionRun.execute>`, so the shell and the missions share one code path, one set of step
  metrics and one summary. Checks that need the swarm's state ("not flying: takeoff first") are made
  synchronously by :meth:`Shell.prepare`, before anything is sent.
- **Input** (:func:`run_session`): lines come from a terminal (prompt_toolkit: completion, history, a live
  status bar) or from a pipe or file (scripts). The control loop lives in its own tasks; reading input never
  blocks the event loop. On a terminal each command runs as a task, so a long ``move`` leaves the prompt free;
  from a pipe each command finishes before the next line is read, so a script is deterministic.

Whatever ends the session (``quit``, end of input, Ctrl-C, SIGTERM, an error), every vehicle is landed before
it returns (``quit --leave-flying`` leaves a holding swarm in HOLD instead), and the log is flushed.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import difflib
import math
import os
import shlex
import stat
import sys
from collections.abc import Callable, Coroutine, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from swarmctl.clock import now
from swarmctl.control.assignment import ASSIGNMENTS
from swarmctl.control.formation import SHAPES, formation_offsets
from swarmctl.errors import ConfigError, SwarmError, describe_error
from swarmctl.fleet import BackgroundTasks, secure_text
from swarmctl.mission import (
    AVOIDANCE_MODES,
    DEFAULT_SPACING_M,
    MAX_ALTITUDE_M,
    MAX_DISTANCE_M,
    MAX_DURATION_S,
    MAX_SPACING_M,
    MAX_SPEED_MPS,
    PLANNED_SPACING_MARGIN_M,
    AltitudeStep,
    FormationStep,
    HoldStep,
    LandStep,
    Mission,
    MoveStep,
    TakeoffStep,
    default_timeouts,
    load_mission,
    parse_mission,
    planned_spacing_error,
)
from swarmctl.replay import EXIT_CODES, MissionRun, cancel_on_signals, exit_code, safe_action
from swarmctl.report import min_separation
from swarmctl.tasks import cancel_and_wait, wait_done
from swarmctl.vehicles.base import LandedState

__all__ = [
    "COMMANDS",
    "Abort",
    "Altitude",
    "Avoidance",
    "Command",
    "CommandError",
    "CommandSpec",
    "Formation",
    "Heading",
    "Help",
    "Hold",
    "Land",
    "LineSource",
    "Log",
    "Move",
    "Pause",
    "Quit",
    "Repulsion",
    "Resume",
    "RunMission",
    "Shell",
    "Sleep",
    "Spacing",
    "Status",
    "Takeoff",
    "WaitMission",
    "WaitSettled",
    "completions",
    "format_status",
    "parse_command",
    "run_session",
    "shell_mission",
    "status_line",
]

DEFAULT_MOVE_SPEED_MPS = 1.0
DEFAULT_WAIT_TIMEOUT_S = 60.0
MAX_REPULSION_GAIN = 100.0
MAX_SAFE_DISTANCE_M = 100.0


class CommandError(ConfigError):
    """A command that cannot be carried out as typed (or not now); the message is one line. Nothing was sent."""


# --------------------------------------------------------------------------------------------------- commands


@dataclass(frozen=True)
class Takeoff:
    altitude_m: float | None = None


@dataclass(frozen=True)
class Formation:
    shape: str
    spacing_m: float | None = None
    heading_deg: float | None = None
    assignment: str | None = None


@dataclass(frozen=True)
class Spacing:
    spacing_m: float


@dataclass(frozen=True)
class Heading:
    heading_deg: float


@dataclass(frozen=True)
class Move:
    north_m: float
    east_m: float
    speed_mps: float | None = None


@dataclass(frozen=True)
class Altitude:
    altitude_m: float


@dataclass(frozen=True)
class Avoidance:
    """``planned`` (planned transitions and the safety layer) or ``paper`` (eq. 17-19 on unplanned steps)."""

    mode: str


@dataclass(frozen=True)
class Repulsion:
    """Exactly one of the fields is set: on/off, a new gain G, or a new safe distance L_safe."""

    enabled: bool | None = None
    gain: float | None = None
    safe_distance_m: float | None = None


@dataclass(frozen=True)
class Hold:
    pass


@dataclass(frozen=True)
class Land:
    pass


@dataclass(frozen=True)
class Abort:
    pass


@dataclass(frozen=True)
class Status:
    pass


@dataclass(frozen=True)
class RunMission:
    path: str


@dataclass(frozen=True)
class Pause:
    pass


@dataclass(frozen=True)
class Resume:
    pass


@dataclass(frozen=True)
class WaitSettled:
    timeout_s: float | None = None


@dataclass(frozen=True)
class WaitMission:
    timeout_s: float | None = None


@dataclass(frozen=True)
class Sleep:
    seconds: float


@dataclass(frozen=True)
class Log:
    enabled: bool


@dataclass(frozen=True)
class Help:
    topic: str | None = None


@dataclass(frozen=True)
class Quit:
    leave_flying: bool = False


Command = (
    Takeoff | Formation | Spacing | Heading | Move | Altitude | Repulsion | Avoidance | Hold | Land | Abort | Status
    | RunMission | Pause | Resume | WaitSettled | WaitMission | Sleep | Log | Help | Quit
)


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
        CommandSpec("run", "run MISSION", "fly a mission file's steps (its takeoff is skipped when flying)"),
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

_FLYING_KINDS = (Takeoff, Formation, Spacing, Heading, Move, Altitude, Hold, Land, RunMission)
"""Commands that change where the swarm goes: typed during a mission, they take over from it."""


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
    if name == "takeoff":
        if not args:
            return Takeoff()
        return Takeoff(_number(name, "ALT", _one(name, args, "ALT"), 0.0, MAX_ALTITUDE_M, unit="m"))
    if name == "formation":
        return _parse_formation(args)
    if name == "spacing":
        return Spacing(_number(name, "spacing", _one(name, args, "S"), 0.0, MAX_SPACING_M, unit="m"))
    if name == "heading":
        value = _one(name, args, "DEG")
        return Heading(_number(name, "heading", value, -360.0, 360.0, low_open=False, unit="deg"))
    if name == "move":
        return _parse_move(args)
    if name == "altitude":
        return Altitude(_number(name, "ALT", _one(name, args, "ALT"), 0.0, MAX_ALTITUDE_M, unit="m"))
    if name == "repulsion":
        return _parse_repulsion(args)
    if name == "avoidance":
        mode = _one(name, args, "planned or paper")
        if mode not in AVOIDANCE_MODES:
            raise _fail(name, f"{mode!r} is not an avoidance mode{_suggest(mode, AVOIDANCE_MODES)}")
        return Avoidance(mode)
    if name == "run":
        return RunMission(_one(name, args, "MISSION (a mission file)"))
    if name == "wait":
        return _parse_wait(args)
    if name == "sleep":
        return Sleep(_number(name, "S", _one(name, args, "S (seconds)"), 0.0, MAX_DURATION_S, unit="s"))
    if name == "log":
        return Log(_on_off(name, args))
    if name == "help":
        if not args:
            return Help()
        topic = _one(name, args, "COMMAND").lower()
        if topic not in COMMANDS:
            raise CommandError(f"help: {topic!r} is not a command{_suggest(topic, COMMANDS)}; type help for the list")
        return Help(topic)
    if name == "quit":
        if not args:
            return Quit()
        flag = _one(name, args, "--leave-flying")
        if flag != "--leave-flying":
            raise _fail(name, f"unknown option {flag!r}{_suggest(flag, ('--leave-flying',))}")
        return Quit(leave_flying=True)
    simple: dict[str, Command] = {
        "hold": Hold(), "land": Land(), "abort": Abort(), "status": Status(), "pause": Pause(), "resume": Resume(),
    }
    _no_more(name, args)
    return simple[name]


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
        elif len(before) == 1:
            options = _WORD_ARGUMENTS.get(name, ())
        else:
            options = ()
    return [word for word in options if word.startswith(current)]


# --------------------------------------------------------------------------------------------------- status


def _loop_rate_hz(fleet: Any) -> float:
    """Measured loop rate over the last second of ticks (NaN before two ticks)."""
    periods = fleet.stats.periods_s[-int(fleet.settings.rate_hz) :]
    return 1.0 / float(np.mean(periods)) if periods else math.nan



def _formation_text(formation: FormationStep | None, target: Any) -> str:
    if target is None:
        return "none"
    if formation is None or target.fixed_positions is not None:
        return "station keeping (no formation yet)"
    if formation.shape == "custom":
        what = "custom"
    else:
        what = f"{formation.shape} {formation.spacing_m:g} m"
    return f"{what}, heading {formation.heading_deg:g} deg, {formation.assignment}"


def format_status(fleet: Any, formation: FormationStep | None, state: str, mission: str | None = None) -> str:
    """The ``status`` table: one row per vehicle, then the swarm's formation, settling, separation and loop."""
    t = now()
    rows = [("vehicle", "mode", "armed", "north", "east", "alt", "slot err", "battery", "link age")]
    for k, vehicle in enumerate(fleet.vehicles):
        tel = vehicle.telemetry
        north, east, down = tel.position_ned
        err = fleet.errors[k] if fleet.target is not None and state != "ground" else math.nan
        age = t - tel.timestamp_s
        rows.append((
            vehicle.name,
            tel.flight_mode.value,
            "yes" if tel.armed else "no",
            f"{north:.2f}",
            f"{east:.2f}",
            f"{-down:.2f}",
            "-" if math.isnan(err) else f"{err:.2f} m",
            "-" if math.isnan(tel.battery_pct) else f"{tel.battery_pct:.0f} %",
            "never" if math.isinf(age) else f"{age:.2f} s",
        ))
    widths = [max(len(row[c]) for row in rows) for c in range(len(rows[0]))]
    lines = ["  ".join(cell.rjust(w) if c >= 3 else cell.ljust(w) for c, (cell, w) in enumerate(zip(row, widths)))
             for row in rows]
    target = fleet.target
    settled = fleet.settle.settled and state == "flying" and not (target is not None and target.moving)
    leader = "" if target is None else f", leader ({target.leader[0]:.1f}, {target.leader[1]:.1f})"
    moving = " moving" if target is not None and target.moving else ""
    lines.append(
        f"swarm: {state}; formation {_formation_text(formation, target)}{leader}{moving}; "
        f"settled {'yes' if settled else 'no'}"
        + (f"; mission {mission}" if mission else "")
    )
    flight_min = fleet.min_separation_m
    lines.append(
        f"separation: now {min_separation(fleet.positions):.2f} m, flight minimum "
        f"{'n/a' if math.isinf(flight_min) else f'{flight_min:.2f} m'}; collisions {len(fleet.separation.events)}, "
        f"near misses {len(fleet.separation.near_miss_events)}"
    )
    stats = fleet.stats
    lines.append(
        f"loop: {stats.ticks} ticks, {_loop_rate_hz(fleet):.1f} Hz (target {stats.rate_hz:g} Hz), "
        f"{stats.overruns} overruns, {stats.stalls} stalls; repulsion "
        f"{'on' if fleet.law.repulsion.enabled else 'off'} (gain {fleet.law.repulsion.gain:g}, "
        f"safe {fleet.law.repulsion.safe_distance_m:g} m); avoidance {fleet.avoidance}; tick log {'on' if fleet.log.enabled else 'off'}"
    )
    return "\n".join(lines)


def status_line(fleet: Any, formation: FormationStep | None, state: str) -> str:
    """The one-line live status (the terminal's bottom bar)."""
    target = fleet.target
    shape = "none" if target is None else ("hold" if formation is None or target.fixed_positions is not None
                                           else formation.shape)
    settled = fleet.settle.settled and state == "flying"
    return (
        f" {state} | formation {shape} | settled {'yes' if settled else 'no'} | "
        f"min sep {min_separation(fleet.positions):.2f} m | loop {_loop_rate_hz(fleet):.1f} Hz, "
        f"{fleet.stats.ticks} ticks"
    )


# --------------------------------------------------------------------------------------------------- execution


def shell_mission(vehicles: int) -> Mission:
    """The defaults a shell session flies with (the same as a mission file's): N vehicles, no steps yet."""
    text = f"name: shell\nvehicles: {vehicles}\nsteps: [takeoff, {{hold: {{duration_s: 1}}}}]\n"
    return dataclasses.replace(parse_mission(text, source="<shell>"), steps=())


class Shell:
    """Carries out commands on a :class:`~swarmctl.replay.MissionRun`'s fleet.

    ``background`` True (a terminal): long commands run as tasks and the next command can be typed at once;
    False (a script): :meth:`handle_line` returns when the command has finished. ``write`` prints one message.
    """

    def __init__(self, run: MissionRun, write: Callable[[str], None], *, background: bool) -> None:
        self.run = run
        self.fleet = run.fleet
        self.write = write
        self.background = background
        self.state = "ground"
        """ground, taking off, flying, landing, or held (the safety policy stopped the loop; vehicles hold)."""
        self.formation: FormationStep | None = None
        self.mission_task: asyncio.Task[None] | None = None
        self.mission_name: str | None = None
        self.mission_step: str | None = None
        self.failed: str | None = None
        """The last flight error (the swarm was landed because of it)."""
        self.fatal: BaseException | None = None
        """An error no command expects (a fault of swarmctl itself): the swarm is landed and the session ends."""
        self.stop_input: Callable[[], None] | None = None
        """Set by the session: stops reading lines (a fatal error in a command running in the background)."""
        self.quit_request: Quit | None = None
        self.completed_missions: list[str] = []
        """Missions flown to their last step."""
        self.taken_over: list[str] = []
        """Missions a flying command took over, as ``<name> at step <k/n>``."""
        self._resume = asyncio.Event()
        self._resume.set()
        self._tasks = BackgroundTasks(self._task_failed)
        self._move_task: asyncio.Task[None] | None = None
        self._securing = False

    # -- lines ----------------------------------------------------------------------------------------

    async def handle_line(self, line: str, label: str, number: int = 0) -> None:
        """Parse and carry out line ``number``; errors are written as ``<label>: <message>`` and never raised."""
        try:
            command = parse_command(line)
            if command is None:
                return
            action = self.prepare(command, number)
        except CommandError as exc:
            self.write(f"{label}: {exc}")
            return
        if action is None:
            return
        if self.background:
            self.spawn(self._guarded(action, label))
        else:
            await self._guarded(action, label)

    def run_line(self, line: str, label: str) -> str | None:
        """Carry out a line from elsewhere (the web view) as a typed one: the same parsing, checks and steps; a
        long command runs in the background. Returns the error (also written, nothing sent), or None."""
        try:
            command = parse_command(line)
            action = None if command is None else self.prepare(command)
        except CommandError as exc:
            self.write(f"{label}: {exc}")
            return str(exc)
        if action is not None:
            self.spawn(self._guarded(action, label))
        return None

    def spawn(self, coro: Coroutine[Any, Any, None]) -> asyncio.Task[None]:
        """A command in the background; the shell owns it (``close`` awaits it) and reads how it ended."""
        return self._tasks.spawn(coro)

    def _task_failed(self, task: asyncio.Task[None], exc: BaseException) -> None:
        # even securing failed: end the session (it lands every vehicle on its way out)
        self.write(f"error: {describe_error(exc)}")
        self._end(exc)

    def _end(self, exc: BaseException) -> None:
        if self.fatal is None:
            self.fatal = exc
            self.failed = self.failed or describe_error(exc)
        if self.background and self.stop_input is not None:
            self.stop_input()

    async def _guarded(self, action: Coroutine[Any, Any, None], label: str) -> None:
        try:
            await action
        except CommandError as exc:
            self.write(f"{label}: {exc}")
        except SwarmError as exc:
            await self._flight_error(exc, label)
        except Exception as exc:  # noqa: BLE001 - not a flight error swarmctl knows: land, then end the session
            try:
                await self._flight_error(exc, label)
            finally:
                self._end(exc)

    async def _flight_error(self, exc: BaseException, label: str) -> None:
        """A backend, loop or safety failure while flying: report it and secure every vehicle as ``fly`` does
        (land, or hold when the safety policy says so)."""
        if self._securing:
            return
        self._securing = True
        try:
            action = safe_action(exc, self.fleet.safety.policy)
            self.failed = describe_error(exc)
            self.write(f"{label}: error: {self.failed}; {action} every vehicle")
            self.run.event("abort", f"aborted: {self.failed}; {action} every vehicle")
            await self._cancel_others()
            self.state = "landing" if action == "land" else self.state
            results = await self.fleet.secure(action, self.run.mission.land_timeout_s)
            if any(not r.ok for r in results):
                self.write(f"{label}: {secure_text(action, results, self.fleet.names)}")
            self.formation = None
            self.state = "ground" if action == "land" else "held"
            if action == "hold":
                self.write("every vehicle holds (the formation loop is stopped): land, abort or quit")
        finally:
            self._securing = False

    async def watch(self) -> None:
        """Act on a failure the fleet detects while no command is waiting on it (the operator is typing)."""
        while True:
            await asyncio.sleep(1.0 / self.fleet.settings.rate_hz)
            if self.state in ("flying", "taking off") and not self._securing:
                try:
                    self.fleet.check()
                except SwarmError as exc:
                    await self._flight_error(exc, "safety")

    async def _cancel_others(self) -> None:
        current = asyncio.current_task()
        others = [t for t in (*self._tasks, self.mission_task) if t is not None and t is not current and not t.done()]
        for exc in await cancel_and_wait(others):  # each is guarded: an error here is a fault of the shell
            self.write(f"error: a stopped command failed: {describe_error(exc)}")
        self.mission_task = None
        self._resume.set()

    async def close(self) -> None:
        """Stop every command still running (their effects stay; the caller secures the swarm)."""
        await self._cancel_others()

    # -- checks -----------------------------------------------------------------------------------------

    def _require_flying(self, name: str) -> None:
        if self.state == "ground":
            raise CommandError(f"{name}: not flying: takeoff first")
        if self.state == "taking off":
            raise CommandError(f"{name}: busy: the takeoff is still in progress (abort lands now)")
        if self.state == "landing":
            raise CommandError(f"{name}: busy: the swarm is landing")
        if self.state == "held" and name != "land":
            raise CommandError(f"{name}: the swarm was stopped and holds (formation loop off): land, abort or quit")

    def _require_formation(self, name: str) -> FormationStep:
        self._require_flying(name)
        if self.formation is None:
            raise CommandError(f"{name}: no formation yet: give one first (formation SHAPE)")
        return self.formation

    def _airborne(self) -> list[Any]:
        """Vehicles that telemetry shows in the air (unknown is not in the air: no sample yet, or a dead link)."""
        flying = (LandedState.TAKING_OFF, LandedState.IN_AIR, LandedState.LANDING)
        return [v for v in self.fleet.vehicles if v.telemetry.in_air or v.telemetry.landed_state in flying]

    def _all_landed(self) -> bool:
        return not self._airborne()

    def _airborne_text(self) -> str:
        up = self._airborne()
        modes = sorted({v.telemetry.flight_mode.value for v in up})
        return f"{len(up)} of {len(self.fleet.vehicles)} vehicles still airborne (PX4 flies them, {', '.join(modes)})"

    @property
    def shown_state(self) -> str:
        """The state for the operator: the shell's own, except that "ground" is only said when every vehicle has
        landed (after a failed flight PX4 may still be bringing them down)."""
        if self.state == "ground" and not self._all_landed():
            return f"ground expected, but {self._airborne_text()}"
        return self.state

    @property
    def mission_running(self) -> bool:
        return self.mission_task is not None and not self.mission_task.done()

    def _check_planned(self, name: str, step: FormationStep | None, doing: str, allowed: str) -> None:
        """Refuse ``doing`` when it would hold ``step`` under ``avoidance planned`` closer than it can."""
        if step is None or len(self.fleet.vehicles) < 2:
            return
        collision = self.run.mission.collision_distance_m
        why = planned_spacing_error(step.spacing_m, collision)
        if why is not None:
            raise CommandError(
                f"{name}: cannot {doing}: {why}; allowed: {allowed} "
                f"(at least {collision + PLANNED_SPACING_MARGIN_M:g} m), or avoidance paper"
            )

    def _check_spacing(self, name: str, shape: str, spacing: float) -> None:
        limit = self.run.mission.collision_distance_m
        if spacing <= limit:
            raise CommandError(
                f"{name}: spacing {spacing:g} m puts neighbouring slots within the collision distance "
                f"({limit:g} m); allowed: > {limit:g} m"
            )
        tight = planned_spacing_error(spacing, limit)
        if tight is not None and self.fleet.avoidance == "planned" and len(self.fleet.vehicles) >= 2:
            raise CommandError(
                f"{name}: spacing {spacing:g} m: {tight}; allowed: >= {limit + PLANNED_SPACING_MARGIN_M:g} m "
                "under avoidance planned, or avoidance paper first"
            )
        try:
            formation_offsets(shape, len(self.fleet.vehicles), spacing)
        except ConfigError as exc:
            raise CommandError(f"{name}: {exc}") from None

    def _take_over(self) -> asyncio.Task[None] | None:
        """A flying command typed during a mission ends the mission; the leader stops where it is."""
        if not self.mission_running:
            return None
        task = self.mission_task
        assert task is not None
        task.cancel()
        self.write(f"taking over: mission {self.mission_name} stopped at step {self.mission_step}")
        self.taken_over.append(f"{self.mission_name} at step {self.mission_step}")
        self.run.event("command", f"mission {self.mission_name} taken over at step {self.mission_step}")
        self.mission_task = None
        self._resume.set()
        self.fleet.stop_leader()
        return task

    def _log_command(self, text: str) -> None:
        self.fleet.log.event(now(), "command", text)

    # -- commands -----------------------------------------------------------------------------------------

    def prepare(self, command: Command, line: int = 0) -> Coroutine[Any, Any, None] | None:
        """Check ``command`` against the swarm's state now and start it.

        Quick commands are done here and return None; long ones return the coroutine that carries them out.
        Raises :class:`CommandError` (nothing sent) when the command cannot be carried out now. ``line`` (the
        command's line number) goes into the steps it makes, as a mission file's line does.
        """
        if isinstance(command, Status):
            self.write(format_status(self.fleet, self.formation, self.shown_state, self._mission_text()))
            return None
        if isinstance(command, Help):
            self.write(help_text(command.topic))
            return None
        if isinstance(command, Log):
            self.fleet.log.enabled = command.enabled
            self._log_command(f"log {'on' if command.enabled else 'off'}")
            self.write(f"tick log {'on' if command.enabled else 'off'}")
            return None
        if isinstance(command, Repulsion):
            self._repulsion(command)
            return None
        if isinstance(command, Avoidance):
            if command.mode == "planned":
                self._check_planned(
                    "avoidance", self.formation, "switch to avoidance planned", "widen the formation first"
                )
            self.fleet.set_avoidance(command.mode)
            self._log_command(f"avoidance {command.mode}")
            self.write(f"avoidance {command.mode}" + (
                ": the next formation change is planned, the safety layer is on" if command.mode == "planned"
                else ": the paper's eq. 17-19 only, unplanned steps, fixed assignment by default"
            ))
            return None
        if isinstance(command, Pause):
            if not self.mission_running:
                raise CommandError("pause: no mission is running (run MISSION starts one)")
            if not self._resume.is_set():
                raise CommandError("pause: the mission is already paused (resume goes on)")
            self._resume.clear()
            self._log_command("pause")
            self.write(f"pausing mission {self.mission_name} after step {self.mission_step}; the formation holds")
            return None
        if isinstance(command, Resume):
            if not self.mission_running:
                raise CommandError("resume: no mission is running")
            if self._resume.is_set():
                raise CommandError("resume: the mission is not paused")
            self._resume.set()
            self._log_command("resume")
            self.write(f"resuming mission {self.mission_name}")
            return None
        if isinstance(command, Quit):
            self._quit(command)
            return None
        if isinstance(command, Abort):
            return self._abort()
        if isinstance(command, Sleep):
            return self.fleet.sleep(command.seconds)
        if isinstance(command, WaitMission):
            if not self.mission_running:
                raise CommandError("wait: no mission is running")
            return self._wait_mission(command.timeout_s or DEFAULT_WAIT_TIMEOUT_S)
        if isinstance(command, WaitSettled):
            self._require_formation("wait")
            if self.mission_running and self._resume.is_set():
                raise CommandError("wait: a mission is flying its own steps; use wait mission (or pause first)")
            return self._step(HoldStep(line, None, True, command.timeout_s or DEFAULT_WAIT_TIMEOUT_S))
        if isinstance(command, _FLYING_KINDS):
            return self._prepare_flying(command, line)
        raise CommandError(f"unsupported command {command!r}")  # pragma: no cover - parse_command makes only these

    def _prepare_flying(self, command: Command, line: int) -> Coroutine[Any, Any, None] | None:
        mission = self.run.mission
        if isinstance(command, Takeoff):
            if self.state != "ground":
                raise CommandError(f"takeoff: already {self.state}")
            if not self._all_landed():
                raise CommandError(f"takeoff: {self._airborne_text()}; wait until every vehicle has landed")
            previous = self._take_over()
            altitude = command.altitude_m if command.altitude_m is not None else mission.altitude_m
            self.state = "taking off"
            return self._step(TakeoffStep(line, altitude), previous, text=f"takeoff {altitude:g}")
        if isinstance(command, Land):
            if self.state == "ground" and self._all_landed():
                self.write("land: already on the ground; nothing to do")
                return None
            self._require_flying("land")
            previous = self._take_over()
            self.state = "landing"
            return self._step(LandStep(line), previous, text="land")
        if isinstance(command, Hold):
            self._require_flying("hold")
            self._take_over()
            target = self.fleet.target
            if target is not None:
                self.fleet.stop_leader()
                self._log_command(f"hold at ({target.leader[0]:.2f}, {target.leader[1]:.2f})")
                self.write(f"holding: the leader stops at ({target.leader[0]:.1f}, {target.leader[1]:.1f})")
            return None
        if isinstance(command, RunMission):
            return self._prepare_run(command)
        if isinstance(command, (Formation, Spacing, Heading)):
            step = self._formation_step(command, line)
            previous = self._take_over()
            self.formation = step  # commanded now: the next command may build on it before this one has run
            return self._step(step, previous, text=_formation_command_text(step))
        if isinstance(command, Move):
            self._require_formation("move")
            previous = self._take_over()
            speed = command.speed_mps if command.speed_mps is not None else DEFAULT_MOVE_SPEED_MPS
            u_max = mission.controller_params.u_max_xy
            if speed > u_max:
                raise CommandError(
                    f"move: speed {speed:g} m/s is faster than the command limit u_max_xy ({u_max:g} m/s): the "
                    f"formation could not follow the leader; allowed: <= {u_max:g} m/s"
                )
            move = MoveStep(line, ((command.north_m, command.east_m),), speed)
            text = f"move {command.north_m:g} {command.east_m:g} speed {speed:g}"
            if self.background and self._move_task is not None and not self._move_task.done():
                self._move_task.cancel()  # the new destination replaces the old one
            return self._step(move, previous, text=text)
        if isinstance(command, Altitude):
            self._require_formation("altitude")
            previous = self._take_over()
            return self._step(AltitudeStep(line, command.altitude_m), previous, text=f"altitude {command.altitude_m:g}")
        raise CommandError(f"unsupported command {command!r}")  # pragma: no cover

    def _formation_step(self, command: Formation | Spacing | Heading, line: int) -> FormationStep:
        current = self.formation
        if isinstance(command, Formation):
            self._require_flying("formation")
            keep = current if current is not None and current.shape != "custom" else None
            spacing = command.spacing_m if command.spacing_m is not None else (
                keep.spacing_m if keep is not None else DEFAULT_SPACING_M
            )
            heading = command.heading_deg if command.heading_deg is not None else (
                current.heading_deg if current is not None else 0.0
            )
            assignment = command.assignment or ("optimal" if self.fleet.avoidance == "planned" else "fixed")
            self._check_spacing("formation", command.shape, spacing)
            return FormationStep(line, command.shape, spacing, heading, assignment, None)
        name = "spacing" if isinstance(command, Spacing) else "heading"
        current = self._require_formation(name)
        if isinstance(command, Spacing):
            if current.shape == "custom":
                raise CommandError("spacing: the current formation has custom slots; spacing applies to named shapes")
            self._check_spacing("spacing", current.shape, command.spacing_m)
            return dataclasses.replace(current, line=line, spacing_m=command.spacing_m)
        return dataclasses.replace(current, line=line, heading_deg=command.heading_deg)

    def _repulsion(self, command: Repulsion) -> None:
        law = self.fleet.law
        old = law.repulsion
        try:
            if command.enabled is not None:
                new = dataclasses.replace(old, enabled=command.enabled)
                text = f"repulsion {'on' if command.enabled else 'off'}"
            elif command.gain is not None:
                new = dataclasses.replace(old, gain=command.gain)
                text = f"repulsion gain {command.gain:g}"
            else:
                assert command.safe_distance_m is not None
                collision = self.run.mission.collision_distance_m
                if command.safe_distance_m <= collision:
                    raise CommandError(
                        f"safe {command.safe_distance_m:g} m is not above the collision distance "
                        f"({collision:g} m): vehicles would touch before they repel; allowed: > {collision:g} m"
                    )
                new = dataclasses.replace(old, safe_distance_m=command.safe_distance_m)
                text = f"repulsion safe {command.safe_distance_m:g}"
        except ConfigError as exc:
            raise CommandError(f"repulsion: {exc}") from None
        law.repulsion = new
        self._log_command(text)
        self.write(f"{text} (gain {new.gain:g} 1/s, safe distance {new.safe_distance_m:g} m)")

    def _prepare_run(self, command: RunMission) -> Coroutine[Any, Any, None]:
        if self.state in ("taking off", "landing"):
            self._require_flying("run")
        try:
            mission = load_mission(command.path)
        except ConfigError as exc:
            raise CommandError(f"run: {exc}") from None
        n = len(self.fleet.vehicles)
        if mission.vehicles != n:
            raise CommandError(f"run: {command.path} flies {mission.vehicles} vehicles; this swarm has {n}")
        if self.fleet.avoidance == "planned":
            for step in mission.steps:
                if isinstance(step, FormationStep):
                    self._check_planned(
                        "run", step, f"fly {command.path}:{step.line} with this session's avoidance planned",
                        "a wider formation",
                    )
        previous = self._take_over()
        self._log_command(f"run {command.path}")
        self.start_mission(mission, record=True, after=previous)
        task = self.mission_task
        assert task is not None
        return self._wait_mission_end(task)

    def start_mission(self, mission: Mission, *, record: bool, after: asyncio.Task[None] | None = None) -> None:
        """Fly ``mission``'s steps in a task of its own (``pause``/``resume`` act on it, flying commands end it).

        ``record`` True appends its steps to the session's steps; False: they are already the run's mission steps.
        """
        self.mission_name = mission.name
        self.mission_step = "0"
        self._resume.set()
        self.mission_task = asyncio.create_task(
            self._guarded(self._fly_mission(mission, record, after), f"mission {mission.name}"),
            name=f"mission-{mission.name}",
        )
        self.mission_task.add_done_callback(self._tasks.done)

    async def _wait_mission_end(self, task: asyncio.Task[None]) -> None:
        if self.background:
            return  # the prompt is free at once; the mission reports its own end
        try:
            await asyncio.shield(task)
        except asyncio.CancelledError:
            task.cancel()
            raise

    async def _wait_mission(self, timeout_s: float) -> None:
        task = self.mission_task
        assert task is not None
        done, _ = await asyncio.wait({task}, timeout=timeout_s)
        if not done:
            self.write(f"mission {self.mission_name} still flying after {timeout_s:g} s (step {self.mission_step})")

    async def _fly_mission(self, mission: Mission, record: bool, after: asyncio.Task[None] | None) -> None:
        if after is not None:
            await wait_done([after])  # the mission it takes over from stops first (our own cancel still stops us)
        collisions = len(self.fleet.separation.events)
        try:
            await self._fly_mission_steps(mission, record)
        finally:
            if mission.expect_collisions:  # a mission meant to collide (fig11): its collisions fail nothing
                self.run.expected_collisions += len(self.fleet.separation.events) - collisions

    async def _fly_mission_steps(self, mission: Mission, record: bool) -> None:
        total = len(mission.steps)
        for index, step in enumerate(mission.steps):
            if not self._resume.is_set():
                self.write(f"mission {mission.name}: paused before step {index + 1}/{total}")
                await self._resume.wait()
            self.mission_step = f"{index + 1}/{total}"
            if step.kind == "takeoff" and self.state != "ground":
                self.write(f"mission {mission.name}: already flying, step {index + 1} (takeoff) skipped")
                continue
            if step.kind == "takeoff":
                self.state = "taking off"
            elif step.kind == "land":
                self.state = "landing"
            await self._carry_out(step, None if record else index)
        self.completed_missions.append(mission.name)
        self.write(f"mission {mission.name}: completed ({total} steps)")
        self.run.event("mission", f"mission {mission.name} completed")

    async def _step(
        self, step: Any, previous: asyncio.Task[None] | None = None, text: str | None = None
    ) -> None:
        """A command's step: wait for the mission it took over to stop, log the command, carry the step out."""
        if previous is not None:
            await wait_done([previous])  # the mission it takes over from stops first (our own cancel still stops us)
        if text is not None:
            self._log_command(text)
        if isinstance(step, MoveStep):
            self._move_task = asyncio.current_task()
        await self._carry_out(step, None)
        if isinstance(step, MoveStep) and self.fleet.target is not None:
            leader = self.fleet.target.leader
            self.write(f"leader at ({leader[0]:.1f}, {leader[1]:.1f})")

    async def _carry_out(self, step: Any, index: int | None) -> None:
        """Begin the step's metrics and execute it through the mission replay (one code path with missions)."""
        run = self.run
        if index is None:
            run.mission = dataclasses.replace(run.mission, steps=(*run.mission.steps, step))
            index = len(run.mission.steps) - 1
        run.begin_step(index, step)
        kind = step.kind
        if kind in ("takeoff", "altitude"):
            # Typed altitudes go up to the ceiling: the timeouts must let PX4 climb there and land from there.
            takeoff_s, land_s = default_timeouts(step.altitude_m)
            m = run.mission
            if takeoff_s > m.takeoff_timeout_s or land_s > m.land_timeout_s:
                run.mission = dataclasses.replace(
                    m, takeoff_timeout_s=max(takeoff_s, m.takeoff_timeout_s), land_timeout_s=max(land_s, m.land_timeout_s)
                )
        await run.execute(step)
        if kind == "takeoff":
            self.state = "flying"
            self.formation = None
            self.write(f"airborne: every vehicle holds at {step.altitude_m:g} m in offboard; give a formation")
        elif kind == "land":
            self.state = "ground"
            self.formation = None
            self.write("landed")
        elif kind == "formation":
            self.formation = step

    async def _abort(self) -> None:
        self._log_command("abort")
        self.run.event("abort", "abort: every vehicle lands now")
        self.write("abort: every vehicle lands now")
        await self._cancel_others()
        self.state = "landing"
        await self.fleet.secure("land", self.run.mission.land_timeout_s)
        self.state = "ground"
        self.formation = None
        self.write("landed" if all(v.telemetry.landed for v in self.fleet.vehicles) else "landing (not all down)")

    def _quit(self, command: Quit) -> None:
        if command.leave_flying and self.state != "ground":
            target = self.fleet.target
            if self.state != "flying" or self.mission_running or (target is not None and target.moving):
                raise CommandError(
                    "quit: --leave-flying needs a holding swarm (no mission, leader not moving, not taking off "
                    "or landing); hold first, or quit to land"
                )
            self.write(
                f"warning: leaving {len(self.fleet.vehicles)} vehicles flying in HOLD; nothing keeps the formation "
                "and nothing watches them once swarmctl has exited"
            )
        self.quit_request = command
        self._log_command("quit --leave-flying" if command.leave_flying else "quit")

    def _mission_text(self) -> str | None:
        if not self.mission_running:
            return None
        paused = "" if self._resume.is_set() else ", paused"
        return f"{self.mission_name} step {self.mission_step}{paused}"

    @property
    def leave_flying(self) -> bool:
        return self.quit_request is not None and self.quit_request.leave_flying and self.state == "flying"


def _formation_command_text(step: FormationStep) -> str:
    return (
        f"formation {step.shape} spacing {step.spacing_m:g} heading {step.heading_deg:g} assign {step.assignment}"
    )


# --------------------------------------------------------------------------------------------------- input


class LineSource(Protocol):
    """Where command lines come from. ``readline`` returns None at the end of input; ``label`` names line N."""

    interactive: bool

    async def readline(self) -> str | None: ...

    def label(self, number: int) -> str: ...

    def echo(self, number: int, line: str) -> str | None: ...


class ScriptSource:
    """Lines from a pipe or a file, read without blocking the event loop; each line is echoed with its number."""

    interactive = False

    def __init__(self, stream: Any = None) -> None:
        self.stream = stream if stream is not None else sys.stdin
        self._reader: asyncio.StreamReader | None = None
        self._transport: asyncio.BaseTransport | None = None
        self._regular = False

    async def _open(self) -> None:
        fd = self.stream.fileno()
        if stat.S_ISREG(os.fstat(fd).st_mode):
            self._regular = True  # a regular file never blocks (and the selector refuses it)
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

    def label(self, number: int) -> str:
        return f"line {number}"

    def echo(self, number: int, line: str) -> str | None:
        text = line.strip()
        return f"swarm:{number}> {text}" if text else None

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()


class ListSource:
    """Lines from a list (tests and embedding), read like a script."""

    interactive = False

    def __init__(self, lines: Iterable[str]) -> None:
        self._lines = list(lines)

    async def readline(self) -> str | None:
        await asyncio.sleep(0)
        return self._lines.pop(0) + "\n" if self._lines else None

    def label(self, number: int) -> str:
        return f"line {number}"

    def echo(self, number: int, line: str) -> str | None:
        text = line.strip()
        return f"swarm:{number}> {text}" if text else None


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


# --------------------------------------------------------------------------------------------------- session


async def _serve(shell: Shell, source: LineSource, start: Callable[[], Coroutine[Any, Any, None]]) -> str:
    """Connect (in this task, so that Ctrl-C, which cancels it, stops a connect at once), then read and carry
    out lines until quit, the end of input or an error that ends the session."""
    try:
        await start()  # not a line is read (nor typed ahead into the fleet) before every vehicle is up
    except Exception as exc:
        raise _StartFailed(exc) from exc
    watchdog = asyncio.create_task(shell.watch(), name="shell-watch")
    try:
        number = 0
        while shell.fatal is None:
            line = await source.readline()
            if line is None:
                return "end of input"
            number += 1
            echoed = source.echo(number, line)
            if echoed is not None:
                shell.write(echoed)
            await shell.handle_line(line, source.label(number), number)
            if shell.quit_request is not None:
                return "quit"
        return "error"
    finally:
        for failure in await cancel_and_wait([watchdog]):
            shell.write(f"error: the safety watch failed: {describe_error(failure)}")
            shell.fatal = shell.fatal or failure


async def run_session(
    run: MissionRun,
    source: LineSource,
    write: Callable[[str], None],
    *,
    mission: Mission | None = None,
    handle_signals: bool = True,
    on_shell: Callable[[Shell], None] | None = None,
) -> int:
    """Connect, read and carry out commands until ``quit`` or the end of input, then land; return the exit code.

    Exit codes: 0 (quit or end of input, the swarm landed), 1 (a flight error landed the swarm, an unexpected
    error ended the session after landing it, or nothing could connect), 3 (instead of 0 or 1: vehicles
    collided, and no mission flown expected it), 130 (Ctrl-C / SIGINT, also while connecting), 143 (SIGTERM).
    ``mission``: fly it at once (``fly --interactive``).
    """
    shell = Shell(run, write, background=source.interactive)
    if on_shell is not None:
        on_shell(shell)

    async def start() -> None:
        await run.start()
        write(f"connected to {len(run.fleet.vehicles)} vehicles ({run.backend}); type help for the commands")
        if mission is not None:
            shell.start_mission(mission, record=False)

    serving = asyncio.create_task(_serve(shell, source, start), name="shell-input")

    def stop_input() -> None:
        serving.cancel()

    shell.stop_input = stop_input
    with cancel_on_signals(serving, handle_signals) as interrupted:
        code = 0
        action = "land"
        try:
            try:
                reason = await serving
            except InputInterrupted:
                interrupted.append("SIGINT")
                reason = "interrupt"
            except asyncio.CancelledError:
                if not interrupted and shell.fatal is None:
                    raise
                reason = "interrupt" if interrupted else "error"
            except _StartFailed:
                raise
            except Exception as exc:  # noqa: BLE001 - a fault of the shell itself: land, then exit 1 naming it
                shell.fatal = shell.fatal or exc
                reason = "error"
            await shell.close()
            if interrupted:
                run.outcome = "interrupted"
                run.error = f"interrupted by {interrupted[0]}"
                code = EXIT_CODES.get(interrupted[0], 130)
                connected = any(v.telemetry.connected for v in run.fleet.vehicles)
                write(f"{run.error}: landing every vehicle" if connected else f"{run.error} while connecting")
            elif shell.fatal is not None:
                run.outcome = "aborted"
                run.error = describe_error(shell.fatal)
                code = 1
                write(f"error: {run.error}; landing every vehicle and ending the session")
            else:
                run.outcome = "aborted" if shell.failed else "completed"
                if mission is not None and not shell.failed and mission.name not in shell.completed_missions:
                    # fly --interactive: the session ended well, but the mission itself did not fly to its end.
                    run.outcome = "taken over" if shell.taken_over else "stopped"
                run.error = shell.failed
                code = 1 if shell.failed else 0
                if shell.leave_flying:
                    action = "hold"
                elif shell.state != "ground":
                    write(f"{reason}: landing every vehicle")
            run.event("end", f"session ended ({reason}): {action} every vehicle")
            results = await run.fleet.secure(action, run.mission.land_timeout_s)
            if any(not r.ok for r in results):
                write(secure_text(action, results, run.fleet.names))
        except _StartFailed as failed:
            run.outcome = "aborted"
            run.error = describe_error(failed.__cause__ or failed)
            write(f"error: {run.error}")
            code = 1
        except asyncio.CancelledError:
            await shell.close()
            await run.fleet.secure("land", run.mission.land_timeout_s)
            raise
        finally:
            for late in await cancel_and_wait([serving]):  # what it raised above was handled there
                if late is not shell.fatal and not isinstance(late, (_StartFailed, InputInterrupted)):
                    write(f"error: {describe_error(late)}")
            run.t_end = now()
            await run.fleet.stop_loop()
            run.final_telemetry = [v.telemetry for v in run.fleet.vehicles]
            await run.fleet.each(lambda v: v.disconnect(), bounded=False)
            run.fleet.log.flush()
    return exit_code(run, code)


class _StartFailed(Exception):
    pass


class InputInterrupted(Exception):
    """Ctrl-C typed at the prompt: the session ends as on SIGINT."""


def _printer(stream: Any = None) -> Callable[[str], None]:
    """Print one message a line to ``stream``; None: to whatever ``sys.stdout`` is at the time of printing, so
    that inside prompt_toolkit's ``patch_stdout`` messages go above the prompt and the status bar, not over
    them."""

    def write(text: str) -> None:
        print(text, file=sys.stdout if stream is None else stream, flush=True)

    return write


def shell_main(
    args: Any, backend: str, urls: list[str], speed: float, mission: Mission | None = None
) -> int:
    """``swarmctl shell`` (``mission`` None) and ``swarmctl fly MISSION --interactive``; returns the exit code."""
    import json

    from swarmctl import clock
    from swarmctl.cli import _print_result, connect_reporter, open_backend
    from swarmctl.log import FlightLog, console_listener
    from swarmctl.replay import build_fleet
    from swarmctl.view.server import WatchSource, attaching, start_view

    watch_only = mission is not None and not getattr(args, "interactive", False)  # fly --view: the page commands, no prompt
    terminal = sys.stdin.isatty() and sys.stdout.isatty() and not watch_only
    if terminal and speed != 1.0:
        raise ConfigError("--speed: faster than real time only for scripted input (stdin not a terminal)")
    if mission is None:
        available = len(urls) if urls else None
        vehicles = args.vehicles if args.vehicles is not None else (available or 4)
        if not 1 <= vehicles <= 1000:
            raise ConfigError(f"--vehicles {vehicles}: allowed 1..1000")
        if available is not None and vehicles > available:
            raise ConfigError(f"--vehicles {vehicles}: only {available} connections given; one per vehicle")
        base = shell_mission(vehicles)
    else:
        base = mission
    summary: dict[str, object] = {}

    async def session() -> int:
        async with open_backend(backend, urls, base) as swarm:
            log = FlightLog(args.log, [v.name for v in swarm.vehicles])
            view = None
            try:
                fleet = build_fleet(base, swarm.vehicles, log)
                write = _printer()
                log.listener = console_listener(write, log.names)
                fleet.on_connect_progress = connect_reporter(write, backend, urls)
                run = MissionRun(base, fleet, backend, on_event=write)
                view = await start_view(args, run, write)  # None without --view
                source: Any
                if terminal:
                    from prompt_toolkit.patch_stdout import patch_stdout

                    shells: list[Shell] = []

                    def toolbar() -> str:
                        return status_line(fleet, shells[0].formation, shells[0].shown_state) if shells else ""

                    source = PromptSource(toolbar, history_path())
                    with patch_stdout():
                        code = await run_session(run, source, write, mission=mission,
                                                 on_shell=attaching(shells.append, view))
                elif watch_only:
                    source = WatchSource()
                    code = await run_session(run, source, write, mission=mission, on_shell=attaching(source, view))
                else:
                    source = ScriptSource(sys.stdin)
                    try:
                        code = await run_session(run, source, write, mission=mission, on_shell=attaching(view))
                    finally:
                        source.close()
                summary.update(run.summary())
            finally:
                if view is not None:
                    await view.close()
                log.close()
        return code

    try:
        code = clock.run(session(), speed)
    finally:
        if args.summary and summary:
            Path(args.summary).parent.mkdir(parents=True, exist_ok=True)
            Path(args.summary).write_text(json.dumps(summary, indent=2) + "\n")
    _print_result(summary, sys.stdout)
    return code
