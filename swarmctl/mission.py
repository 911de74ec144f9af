"""Mission scripts: YAML text -> a typed, validated :class:`Mission`, before anything flies.

Every problem a mission file can have (bad YAML, a duplicate or unknown key, a wrong type, a missing key, a value
out of range, impossible geometry, steps in an order that cannot be flown, more vehicles than connections) is
reported as one :class:`~swarmctl.errors.MissionError` whose text is exactly one line::

    <file>:<line>: <what is wrong>; <what is allowed>

Line numbers come from the YAML nodes themselves (``yaml.compose``), never from a guess, so the line is the one
holding the offending key or value. Typos get a suggestion (``did you mean 'wedge'?``).

The format is documented in ``missions/README.md``. Parsing only: flying a mission is the replay engine's job.
"""

from __future__ import annotations

import dataclasses
import datetime
import difflib
import math
import os
import re
import sys
import types
import typing
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn, Union

import yaml
import yaml.constructor

from swarmctl.control.dynamics import WindParams
from swarmctl.errors import ConfigError, MissionError
from swarmctl.report import NEAR_MISS_MARGIN_M
from swarmctl.safety import (
    FENCE_ACTIONS,
    REFUSED_ACTIONS,
    REJOIN_RULES,
    SEPARATION_ACTIONS,
    VEHICLE_LOST_ACTIONS,
    Geofence,
    SafetyPolicy,
)

if TYPE_CHECKING:
    from swarmctl.control.law import AdrcParams, PidParams, PParams
    from swarmctl.control.repulsion import RepulsionParams

__all__ = [
    "AVOIDANCE_MODES",
    "FAULT_KINDS",
    "AltitudeStep",
    "FaultSpec",
    "FormationStep",
    "GeoOrigin",
    "HoldStep",
    "LandStep",
    "Mission",
    "MoveStep",
    "Step",
    "TakeoffStep",
    "load_mission",
    "parse_mission",
    "shipped_missions_dir",
    "validate_command",
]

# Limits of the format. They bound what a ground station should ever be asked to fly, so that a typo such as
# an extra zero is caught before takeoff rather than in the air.
MAX_VEHICLES = 1000
MIN_RATE_HZ = 1.0
MAX_RATE_HZ = 50.0
DEFAULT_RATE_HZ = 20.0
MAX_ALTITUDE_M = 120.0  # the usual legal ceiling for small unmanned aircraft
DEFAULT_ALTITUDE_M = 5.0
MAX_SPEED_MPS = 12.0  # PX4 MPC_XY_VEL_MAX default: faster setpoints would be clipped anyway
MAX_DISTANCE_M = 10_000.0  # leader positions, waypoints and slot offsets
MAX_SPACING_M = 100.0
DEFAULT_SPACING_M = 3.0
DEFAULT_COLLISION_DISTANCE_M = 1.0
DEFAULT_SETTLE_TOLERANCE_M = 0.3
DEFAULT_SETTLE_DWELL_S = 1.0
DEFAULT_HOLD_TIMEOUT_S = 60.0
MAX_DURATION_S = 3600.0
SPAWN_LAYOUTS = ("grid", "row", "column")
DEFAULT_SPAWN_SPACING_M = 3.0
SPAWN_MARGIN_M = 1.0
"""A spawn closer than the collision distance plus this is flown, with a warning (the takeoff is PX4's own)."""
PLANNED_SPACING_MARGIN_M = NEAR_MISS_MARGIN_M
"""Under ``avoidance: planned`` no two slots of a formation are closer than the collision distance plus this.
A vehicle holds its slot to about 0.1 m RMS on real PX4, and wind gusts push each vehicle its own way: a pair
held within about 0.2 m of the collision distance dips inside it (seen on the random missions), whatever the
plan. At the near-miss distance a formation held in its slots is not a near miss."""


def planned_spacing_error(spacing_m: float, collision_distance_m: float) -> str | None:
    """Why a formation whose closest slots are ``spacing_m`` apart cannot be flown under ``avoidance: planned``
    (None when it can)."""
    least = collision_distance_m + PLANNED_SPACING_MARGIN_M
    if spacing_m >= least - 1e-9:
        return None
    return (
        f"closest slots {spacing_m:.3g} m apart, within {PLANNED_SPACING_MARGIN_M:g} m of the collision distance "
        f"({collision_distance_m:g} m): avoidance planned does not hold a formation that tight in wind and gusts"
    )


DEFAULT_CONNECT_TIMEOUT_S = 30.0
DEFAULT_TAKEOFF_TIMEOUT_S = 60.0
DEFAULT_LAND_TIMEOUT_S = 90.0
PX4_TAKEOFF_SPEED_MPS = 1.5  # MPC_TKO_SPEED: PX4 climbs this fast in its takeoff mode
PX4_LAND_SPEED_MPS = 0.7  # MPC_LAND_SPEED: and descends this fast in its land mode (the slowest case)


def default_timeouts(altitude_m: float) -> tuple[float, float]:
    """The default takeoff and land timeouts for a flight that reaches ``altitude_m``: the defaults above, or
    twice (takeoff) and one and a half times (land) the time PX4 needs at its own climb and descent speeds, plus
    30 s for arming and mode changes, whichever is longer."""
    takeoff = max(DEFAULT_TAKEOFF_TIMEOUT_S, 30.0 + 2.0 * altitude_m / PX4_TAKEOFF_SPEED_MPS)
    land = max(DEFAULT_LAND_TIMEOUT_S, 30.0 + 1.5 * altitude_m / PX4_LAND_SPEED_MPS)
    return math.ceil(takeoff), math.ceil(land)

MAX_FILE_BYTES = 512 * 1024  # a 1000-vehicle custom formation is about 25 kB; PyYAML reads ~250 kB/s
MAX_NESTING = 32  # the deepest place of the format (a polygon point, a polar slot) is 5 levels down
MAX_VERTICAL_SPEED_MPS = 3.0  # PX4 MPC_Z_VEL_MAX_UP default
AVOIDANCE_MODES = ("planned", "paper")
"""``planned``: every transition planned collision-free plus the reactive safety layer; ``paper``: eq. 17-19."""
STEP_KINDS = ("takeoff", "formation", "hold", "move", "altitude", "land")
# Coincident slots: closer than this is the same point for any vehicle.
_COINCIDENT_M = 1e-6


# --------------------------------------------------------------------------------------------------- values


@dataclass(frozen=True)
class GeoOrigin:
    """Geodetic origin of the swarm's common NED frame (degrees, metres above mean sea level)."""

    lat: float
    lon: float
    alt: float


@dataclass(frozen=True)
class TakeoffStep:
    """Arm every vehicle and climb to ``altitude_m`` (metres above the ground, positive up)."""

    line: int
    altitude_m: float

    @property
    def kind(self) -> str:
        return "takeoff"

    def describe(self) -> str:
        return f"takeoff to {self.altitude_m:g} m"


@dataclass(frozen=True)
class FormationStep:
    """Switch to a formation: a named ``shape`` or ``"custom"`` ``offsets`` (north, east) in the formation frame.

    ``heading_deg`` rotates the formation frame (0 = the formation's front points north, 90 = east). For a custom
    formation ``spacing_m`` is the smallest distance between two of its slots (for information only).
    """

    line: int
    shape: str
    spacing_m: float
    heading_deg: float
    assignment: str
    offsets: tuple[tuple[float, float], ...] | None

    @property
    def kind(self) -> str:
        return "formation"

    def describe(self) -> str:
        if self.shape == "custom":
            assert self.offsets is not None
            count = len(self.offsets)
            what = f"custom formation of {count} slot{'s' if count != 1 else ''}"
        else:
            what = f"{self.shape} formation, spacing {self.spacing_m:g} m"
        return f"{what}, heading {self.heading_deg:g} deg, {self.assignment} assignment"


@dataclass(frozen=True)
class HoldStep:
    """Keep the formation: for ``duration_s``, or until it has settled (at most ``timeout_s``)."""

    line: int
    duration_s: float | None
    until_settled: bool
    timeout_s: float | None

    @property
    def kind(self) -> str:
        return "hold"

    def describe(self) -> str:
        if self.until_settled:
            return f"hold until settled (timeout {self.timeout_s:g} s)"
        return f"hold {self.duration_s:g} s"


@dataclass(frozen=True)
class MoveStep:
    """Move the virtual leader along ``waypoints`` (north, east) at ``speed_mps``; the formation follows it."""

    line: int
    waypoints: tuple[tuple[float, float], ...]
    speed_mps: float

    @property
    def kind(self) -> str:
        return "move"

    def describe(self) -> str:
        north, east = self.waypoints[-1]
        along = f" along {len(self.waypoints)} waypoints" if len(self.waypoints) > 1 else ""
        return f"move leader{along} to ({north:g}, {east:g}) at {self.speed_mps:g} m/s"


@dataclass(frozen=True)
class AltitudeStep:
    """Change the common flight altitude of the formation (metres above the ground, positive up)."""

    line: int
    altitude_m: float

    @property
    def kind(self) -> str:
        return "altitude"

    def describe(self) -> str:
        return f"altitude {self.altitude_m:g} m"


@dataclass(frozen=True)
class LandStep:
    """Land every vehicle where it is."""

    line: int

    @property
    def kind(self) -> str:
        return "land"

    def describe(self) -> str:
        return "land"


Step = TakeoffStep | FormationStep | HoldStep | MoveStep | AltitudeStep | LandStep

FAULT_KINDS = (
    "drop_link", "restore_link", "freeze_telemetry", "unfreeze_telemetry", "refuse", "no_answer", "nan_telemetry",
    "gust", "kill",
)
"""Faults a mission can inject into simulated vehicles (the mock backend), to rehearse a failure."""


@dataclass(frozen=True)
class FaultSpec:
    """Inject ``kind`` into vehicle ``vehicle`` (0-based) ``at_s`` seconds after the mission started."""

    line: int
    at_s: float
    vehicle: int
    kind: str
    duration_s: float | None = None
    """For drop_link, freeze_telemetry, nan_telemetry and gust: undo it after this long (None: for good)."""
    command: str | None = None
    """For refuse and no_answer: arm, takeoff, start_offboard, stop_offboard, hold or land."""
    times: int | None = None
    """For refuse and no_answer: how many times (None: every time)."""
    velocity: tuple[float, float, float] | None = None
    """For gust: the drift velocity (north, east, down), m/s."""

    def describe(self) -> str:
        extra = ""
        if self.command:
            extra = f" {self.command}" + (f" x{self.times}" if self.times else "")
        if self.duration_s is not None:
            extra += f" for {self.duration_s:g} s"
        return f"{self.kind}{extra} on vehicle {self.vehicle + 1} at {self.at_s:g} s"


@dataclass(frozen=True)
class Mission:
    """A validated mission: everything the fleet needs, in SI units, with every default filled in."""

    name: str
    description: str
    source: str
    """Where the mission was read from (the path as given, or ``"<string>"``)."""
    vehicles: int
    rate_hz: float
    altitude_m: float
    """Common flight altitude (positive up) until an altitude step changes it."""
    origin: GeoOrigin | None
    leader: tuple[float, float]
    """Initial virtual-leader position (north, east)."""
    controller_kind: str
    controller_params: AdrcParams | PParams | PidParams
    repulsion: RepulsionParams
    collision_distance_m: float
    near_miss_m: float
    """A pair closer than this is a near miss: ``safety.near_miss_m``, or the default rule (see the format)."""
    settle_tolerance_m: float
    settle_dwell_s: float
    wind: WindParams
    position_noise_std_m: float
    estimator_drift_mps: float
    spawn_layout: str
    spawn_spacing_m: float
    seed: int
    connect_timeout_s: float
    takeoff_timeout_s: float
    land_timeout_s: float
    steps: tuple[Step, ...]
    safety: SafetyPolicy = dataclasses.field(default_factory=SafetyPolicy)
    faults: tuple[FaultSpec, ...] = ()
    avoidance: str = "planned"
    """``planned`` (planned transitions and the safety layer, the default) or ``paper`` (eq. 17-19 only)."""
    expect_collisions: bool = False
    """The mission is meant to collide (the paper's Fig. 11): a collision does not fail the flight or the
    pre-flight check."""
    warnings: tuple[str, ...] = ()
    """Limits that contradict each other but are still safe to fly (``<file>:<line>: warning: ...``)."""

    @property
    def period_s(self) -> float:
        """The control period, 1 / rate_hz."""
        return 1.0 / self.rate_hz


# --------------------------------------------------------------------------------------------------- public API


def load_mission(path: str | Path, vehicles_available: int | None = None) -> Mission:
    """Read and validate a mission file. Raises :class:`MissionError` (one line) for anything wrong with it.

    ``vehicles_available`` is the number of connections given on the command line (None: not checked).
    """
    source = str(path)
    data = _read_bounded(source)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise MissionError(
            f"{source}:{line}: the file is not valid UTF-8 (byte 0x{data[exc.start]:02x}); "
            "allowed: UTF-8 text"
        ) from exc
    return parse_mission(text, source=source, vehicles_available=vehicles_available)


SHIPPED_MISSIONS_ENV = "SWARMCTL_MISSIONS"


def shipped_missions_dir() -> Path:
    """The directory of the missions that ship with swarmctl (``swarmctl compare`` flies them).

    In order: ``$SWARMCTL_MISSIONS``; ``missions/`` of a source checkout (the directory above the package); the
    copy an installed wheel puts under ``<prefix>/share/swarmctl/missions``. ConfigError naming every place
    looked at when none has them.
    """
    import sysconfig

    marker = "fig09-row-keeping.yaml"
    places: list[Path] = []
    if os.environ.get(SHIPPED_MISSIONS_ENV):
        places.append(Path(os.environ[SHIPPED_MISSIONS_ENV]))
    places.append(Path(__file__).resolve().parent.parent / "missions")
    for prefix in dict.fromkeys([sysconfig.get_path("data"), sys.prefix, sys.base_prefix]):
        places.append(Path(prefix) / "share" / "swarmctl" / "missions")
    for place in places:
        if (place / marker).is_file():
            return place
    raise ConfigError(
        "cannot find the shipped missions (looked in " + ", ".join(str(p) for p in places) + f"); allowed: set "
        f"{SHIPPED_MISSIONS_ENV} to a directory holding them, or give the mission files on the command line"
    )


def _read_bounded(source: str) -> bytes:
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


def parse_mission(text: str, source: str = "<string>", vehicles_available: int | None = None) -> Mission:
    """Validate mission YAML ``text``; ``source`` names it in error messages. See :func:`load_mission`."""
    if vehicles_available is not None and (
        isinstance(vehicles_available, bool)
        or not isinstance(vehicles_available, int)
        or vehicles_available < 1
    ):
        raise ConfigError(f"vehicles_available must be an integer >= 1 or None, got {vehicles_available!r}")
    reader = _Reader(source)
    root = reader.compose(text)
    return _MissionParser(reader, vehicles_available).parse(root)


def validate_command(
    path: str, vehicles_available: int | None = None, then: Callable[[Mission], int] | None = None
) -> int:
    """``swarmctl validate``: print ``<file>: ok (...)`` and return 0, or print the one-line error and return 2.

    ``then``, when given, is called with the valid mission after the ok line, and its exit code is returned
    (the CLI's pre-flight prediction)."""
    try:
        mission = load_mission(path, vehicles_available=vehicles_available)
    except MissionError as exc:
        print(str(exc), file=sys.stderr)
        return exc.exit_code
    for warning in mission.warnings:
        print(warning, file=sys.stderr)
    print(f"{path}: ok ({mission.name}, {mission.vehicles} vehicles, {len(mission.steps)} steps)")
    return 0 if then is None else then(mission)


# --------------------------------------------------------------------------------------------------- YAML nodes

_STANDARD_TAG_PREFIX = "tag:yaml.org,2002:"
# Plain data only: no python/* objects, no binary, no sets, no merge tricks.
_ALLOWED_TAGS = frozenset(
    _STANDARD_TAG_PREFIX + t for t in ("str", "int", "float", "bool", "null", "seq", "map", "timestamp")
)
_PLAIN_FLOAT = re.compile(r"^[-+]?(\d+(\.\d*)?|\.\d+)([eE][-+]?\d+)$")


def _suggestion(word: str, options: Sequence[str]) -> str:
    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""


def _shown(value: object) -> str:
    """A value as it appears in a message: short, and on one line (repr escapes newlines)."""
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _type_name(node: yaml.Node, value: object = None) -> str:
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
        return f"the string {_shown(value)}"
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
    problem = _one_line(exc.problem or "malformed YAML")
    context = _one_line(exc.context or "")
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


def _line_of(node: yaml.Node) -> int:
    return node.start_mark.line + 1


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


@dataclass(frozen=True)
class _Entry:
    """One key of a YAML mapping: the key's node (for 'unknown key' errors) and the value's node."""

    key_node: yaml.ScalarNode
    value: yaml.Node


@dataclass(frozen=True)
class _Range:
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


_ANY = _Range()
_POSITIVE = _Range(0.0, low_open=True)

CONTROLLER_BOUNDS: dict[str, _Range] = {
    # ADRC (swarmctl.control.adrc.AdrcParams)
    "r": _Range(0.0, 20.0, low_open=True),  # m/s^2: TD acceleration; PX4 flies at most ~15 m/s^2 horizontally
    "h0": _Range(0.0, 10.0, low_open=True),  # s: TD filter step
    "w0": _Range(0.0, 200.0, low_open=True),  # rad/s: ESO bandwidth (the rate bounds it further: w0*dt < 2)
    "b": _Range(0.1, 10.0),  # a velocity setpoint moves the position at about that velocity: b near 1
    "m": _Range(0.0, 100.0, low_open=True),  # 1/s: NLSEF gain
    "alpha": _Range(0.0, 1.0, low_open=True, high_open=True),
    "delta": _Range(0.0, 10.0, low_open=True),  # m: fal linear zone
    "velocity_lag_s": _Range(0.0, 5.0),  # s: the shaped velocity response; PX4's loop lags some 0.1-0.5 s
    "vel_p": _Range(0.0, 50.0, low_open=True),  # 1/s: PX4 MPC_XY_VEL_P_ACC (0.6..5 in PX4), MPC_Z_VEL_P_ACC
    "vel_i": _Range(0.0, 50.0),  # 1/s^2: PX4 MPC_XY_VEL_I_ACC, MPC_Z_VEL_I_ACC
    "vel_d": _Range(0.0, 10.0),  # PX4 MPC_XY_VEL_D_ACC, MPC_Z_VEL_D_ACC
    "drag": _Range(0.0, 20.0),  # 1/s: linear drag per unit mass of the airframe
    "attitude_tau_s": _Range(0.0, 2.0, low_open=True),  # s: lag of the attitude (thrust) loop
    "delay_s": _Range(0.0, 1.0),  # s: setpoint-to-telemetry delay
    # P and PID (swarmctl.control.baselines)
    "kp": _Range(0.0, 100.0, low_open=True),  # 1/s
    "ki": _Range(0.0, 100.0),  # 1/s^2
    "kd": _Range(0.0, 100.0),  # dimensionless (m/s per m/s)
    "tracking_time_s": _Range(0.0, 60.0, low_open=True),
    # every controller
    "u_max_xy": _Range(0.0, MAX_SPEED_MPS, low_open=True),  # m/s: PX4 MPC_XY_VEL_MAX
    "u_max_z": _Range(0.0, MAX_VERTICAL_SPEED_MPS, low_open=True),  # m/s: PX4 MPC_Z_VEL_MAX_UP
}
"""The physical range of every controller parameter a mission may set (per axis for per-axis gains)."""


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
                raise _TooDeep(self.peek_event().start_mark.line + 1)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


class _Reader:
    """Typed access to YAML nodes; every failure becomes a one-line MissionError at the node's line."""

    def __init__(self, source: str) -> None:
        self.source = source
        self._constructor = yaml.constructor.SafeConstructor()

    def fail(self, where: yaml.Node | int, what: str, allowed: str) -> NoReturn:
        line = where if isinstance(where, int) else _line_of(where)
        raise MissionError(f"{self.source}:{line}: {_one_line(what)}; allowed: {_one_line(allowed)}")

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
                f"{self.source}:1: invalid YAML: {_one_line(str(exc))}; allowed: well-formed YAML"
            ) from exc
        if node is None:
            self.fail(1, "the mission is empty", "a mapping with at least name, vehicles and steps")
        return node

    def _check_tag(self, node: yaml.Node, path: str) -> None:
        if node.tag not in _ALLOWED_TAGS:
            tag = node.tag.replace(_STANDARD_TAG_PREFIX, "!!")
            self.fail(
                node,
                f"{path}: the YAML tag {_shown(tag)} is not supported",
                "plain YAML values (numbers, strings, booleans, null, lists, mappings)",
            )

    def scalar(self, node: yaml.Node, path: str) -> object:
        """The Python value of a scalar node (int, float, bool, str, None, date); lists and mappings fail."""
        self._check_tag(node, path)
        if not isinstance(node, yaml.ScalarNode):
            return node  # callers test the type; a node stands for "not a scalar"
        try:
            value = self._constructor.construct_object(node, deep=True)
        except (yaml.constructor.ConstructorError, ValueError) as exc:
            self.fail(
                node,
                f"{path}: {_shown(node.value)} cannot be read ({_one_line(str(exc))})",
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
    ) -> dict[str, _Entry]:
        """The entries of a mapping node, refusing duplicate, unknown and missing keys."""
        self._check_tag(node, path)
        if not isinstance(node, yaml.MappingNode):
            value = self.scalar(node, path) if isinstance(node, yaml.ScalarNode) else None
            self.fail(node, f"{path}: expected a mapping, got {_type_name(node, value)}", what)
        entries: dict[str, _Entry] = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, yaml.ScalarNode):
                self.fail(
                    key_node,
                    f"{path}: a key must be a plain name, got {_type_name(key_node)}",
                    _keys_words(allowed),
                )
            key = str(key_node.value)
            if key in entries:
                first = _line_of(entries[key].key_node)
                key_path = key if path == "mission" else f"{path}.{key}"
                self.fail(
                    key_node, f"{key_path}: duplicate key (first given at line {first})", "each key once"
                )
            if key not in allowed:
                hint = " (merge keys are not supported)" if key == "<<" else _suggestion(key, allowed)
                self.fail(key_node, f"{path}: unknown key {_shown(key)}{hint}", _keys_words(allowed))
            entries[key] = _Entry(key_node, value_node)
        missing = [key for key in required if key not in entries]
        if missing:
            self.fail(
                node,
                f"{path}: missing required key {_shown(missing[0])}",
                "a mapping with " + ", ".join(required) + (" (required)" if len(required) > 1 else ""),
            )
        return entries

    def sequence(self, node: yaml.Node, path: str, what: str) -> list[yaml.Node]:
        self._check_tag(node, path)
        if not isinstance(node, yaml.SequenceNode):
            value = self.scalar(node, path) if isinstance(node, yaml.ScalarNode) else None
            self.fail(node, f"{path}: expected a list, got {_type_name(node, value)}", what)
        return list(node.value)

    def string(self, node: yaml.Node, path: str, allow_empty: bool = False) -> str:
        value = self.scalar(node, path)
        if not isinstance(value, str):
            self.fail(
                node, f"{path}: expected a string, got {_type_name(node, value)}", "a string (quote it)"
            )
        if not allow_empty and not value.strip():
            self.fail(node, f"{path}: must not be empty", "a non-empty string")
        return value

    def boolean(self, node: yaml.Node, path: str) -> bool:
        value = self.scalar(node, path)
        if not isinstance(value, bool):
            self.fail(node, f"{path}: expected true or false, got {_type_name(node, value)}", "true, false")
        return value

    def integer(self, node: yaml.Node, path: str, allowed: _Range) -> int:
        value = self.scalar(node, path)
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(
                node,
                f"{path}: expected an integer, got {_type_name(node, value)}",
                allowed.words("an integer"),
            )
        if not allowed.contains(value):
            self.fail(node, f"{path}: {value} is out of range", allowed.words("an integer"))
        return value

    def number(self, node: yaml.Node, path: str, allowed: _Range) -> float:
        value = self.scalar(node, path)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(node, f"{path}: expected a number, got {_type_name(node, value)}", allowed.words())
        number = float(value)
        if not math.isfinite(number):
            self.fail(node, f"{path}: {number} is not a finite number", allowed.words())
        if not allowed.contains(number):
            self.fail(node, f"{path}: {number:g} is out of range", allowed.words())
        return number

    def optional_number(self, node: yaml.Node, path: str, allowed: _Range) -> float | None:
        if isinstance(node, yaml.ScalarNode) and self.scalar(node, path) is None:
            return None
        return self.number(node, path, allowed)

    def choice(self, node: yaml.Node, path: str, options: Sequence[str], noun: str) -> str:
        value = self.scalar(node, path)
        if not isinstance(value, str):
            self.fail(node, f"{path}: expected {noun}, got {_type_name(node, value)}", ", ".join(options))
        if value not in options:
            self.fail(
                node,
                f"{path}: {_shown(value)} is not {noun}{_suggestion(value, options)}",
                ", ".join(options),
            )
        return value

    def vector(self, node: yaml.Node, path: str, size: int, names: str, allowed: _Range) -> tuple[float, ...]:
        what = f"a list of {size} numbers [{names}]"
        items = self.sequence(node, path, what)
        if len(items) != size:
            self.fail(node, f"{path}: expected {size} numbers, got {len(items)}", what)
        return tuple(self.number(item, f"{path}[{i}]", allowed) for i, item in enumerate(items))

    def point(self, node: yaml.Node, path: str) -> tuple[float, float]:
        north, east = self.vector(node, path, 2, "north, east", _Range(-MAX_DISTANCE_M, MAX_DISTANCE_M))
        return (north, east)


# --------------------------------------------------------------------------------------------------- the parser

_TOP_KEYS = (
    "name",
    "description",
    "vehicles",
    "rate_hz",
    "altitude_m",
    "origin",
    "leader",
    "controller",
    "repulsion",
    "avoidance",
    "expect_collisions",
    "collision_distance_m",
    "settle",
    "wind",
    "noise",
    "spawn",
    "seed",
    "timeouts",
    "safety",
    "faults",
    "steps",
)
_REQUIRED_TOP_KEYS = ("name", "vehicles", "steps")
_ALTITUDE = _Range(0.0, MAX_ALTITUDE_M, low_open=True)
_DURATION = _Range(0.0, MAX_DURATION_S, low_open=True)
_STEP_USAGE = {
    "takeoff": "takeoff, or {takeoff: {altitude_m: 5}}",
    "formation": "{formation: {shape: wedge, spacing_m: 3}} or {formation: {slots: [[n, e], ...]}}"
    " or {formation: {polar: [[l_d, phi_deg], ...]}}",
    "hold": "{hold: {duration_s: 5}} or {hold: {until: settled, timeout_s: 30}}",
    "move": "{move: {to: [n, e], speed_mps: 1}} or {move: {waypoints: [[n, e], ...], speed_mps: 1}}",
    "altitude": "{altitude: {altitude_m: 8}}",
    "land": "land",
}


class _MissionParser:
    """Walks the composed YAML tree top-down; the first problem found ends the walk with a MissionError."""

    def __init__(self, reader: _Reader, vehicles_available: int | None) -> None:
        self.r = reader
        self.vehicles_available = vehicles_available
        self.warnings: list[str] = []
        """Contradictions that are still safe to fly: said, not refused."""
        self.avoidance = "planned"
        self.u_max_xy = MAX_SPEED_MPS
        """The controller's horizontal command limit, once the controller is read: no move may be faster."""

    def parse(self, root: yaml.Node) -> Mission:
        r = self.r
        top = r.mapping(
            root, "mission", _TOP_KEYS, _REQUIRED_TOP_KEYS, what="a mapping with name, vehicles and steps"
        )

        def get(key: str) -> yaml.Node | None:
            entry = top.get(key)
            return entry.value if entry is not None else None

        name = r.string(top["name"].value, "name")
        if "\n" in name.strip():
            r.fail(top["name"].value, "name: must be one line", "a one-line string")
        description = r.string(d, "description", allow_empty=True) if (d := get("description")) else ""

        vehicles_node = top["vehicles"].value
        vehicles = r.integer(vehicles_node, "vehicles", _Range(1, MAX_VEHICLES))
        if self.vehicles_available is not None and vehicles > self.vehicles_available:
            r.fail(
                vehicles_node,
                f"vehicles: the mission needs {vehicles} vehicles but only {self.vehicles_available} "
                f"connection{'s were' if self.vehicles_available != 1 else ' was'} given",
                f"at most {self.vehicles_available} vehicles, or one connection per vehicle",
            )

        rate_node = get("rate_hz")
        rate_hz = (
            DEFAULT_RATE_HZ
            if rate_node is None
            else r.number(rate_node, "rate_hz", _Range(MIN_RATE_HZ, MAX_RATE_HZ))
        )
        altitude_m = self._number_or(get("altitude_m"), "altitude_m", _ALTITUDE, DEFAULT_ALTITUDE_M)
        origin = self._origin(get("origin"))
        leader = (0.0, 0.0) if (n := get("leader")) is None else r.point(n, "leader")
        controller_kind, controller_params = self._controller(get("controller"), rate_node, rate_hz)
        repulsion = self._repulsion(get("repulsion"))
        avoidance = "planned" if (n := get("avoidance")) is None else r.choice(n, "avoidance", AVOIDANCE_MODES, "an avoidance mode")
        self.avoidance = avoidance
        expect_collisions = False if (n := get("expect_collisions")) is None else r.boolean(n, "expect_collisions")
        collision_distance_m = self._number_or(
            get("collision_distance_m"),
            "collision_distance_m",
            _Range(0.0, MAX_SPACING_M, low_open=True),
            DEFAULT_COLLISION_DISTANCE_M,
        )
        settle_tolerance_m, settle_dwell_s = self._settle(get("settle"))
        wind = self._wind(get("wind"))
        position_noise_std_m, estimator_drift_mps = self._noise(get("noise"))
        spawn_layout, spawn_spacing_m = self._spawn(
            get("spawn"), collision_distance_m, get("collision_distance_m")
        )
        seed = 0 if (n := get("seed")) is None else r.integer(n, "seed", _Range(0, 2**32 - 1))
        self.u_max_xy = float(controller_params.u_max_xy)
        steps = self._steps(top["steps"].value, vehicles, altitude_m, collision_distance_m)
        highest = max([altitude_m, *(s.altitude_m for s in steps if isinstance(s, (TakeoffStep, AltitudeStep)))])
        connect_s, takeoff_s, land_s = self._timeouts(get("timeouts"), highest)
        safety, near_miss_node = self._safety(get("safety"))
        near_miss_m = self._near_miss(near_miss_node, vehicles, collision_distance_m, spawn_spacing_m, steps)
        if safety.geofence is not None:
            self._check_fence(steps, safety.geofence)
        faults = self._faults(get("faults"), vehicles)

        return Mission(
            name=name.strip(),
            description=description.strip(),
            source=r.source,
            vehicles=vehicles,
            rate_hz=rate_hz,
            altitude_m=altitude_m,
            origin=origin,
            leader=leader,
            controller_kind=controller_kind,
            controller_params=controller_params,
            repulsion=repulsion,
            collision_distance_m=collision_distance_m,
            near_miss_m=near_miss_m,
            settle_tolerance_m=settle_tolerance_m,
            settle_dwell_s=settle_dwell_s,
            wind=wind,
            position_noise_std_m=position_noise_std_m,
            estimator_drift_mps=estimator_drift_mps,
            spawn_layout=spawn_layout,
            spawn_spacing_m=spawn_spacing_m,
            seed=seed,
            connect_timeout_s=connect_s,
            takeoff_timeout_s=takeoff_s,
            land_timeout_s=land_s,
            steps=steps,
            safety=safety,
            faults=faults,
            avoidance=avoidance,
            expect_collisions=expect_collisions,
            warnings=tuple(self.warnings),
        )

    # -- sections ----------------------------------------------------------------------------------------------

    def _number_or(self, node: yaml.Node | None, path: str, allowed: _Range, default: float) -> float:
        return default if node is None else self.r.number(node, path, allowed)

    def _origin(self, node: yaml.Node | None) -> GeoOrigin | None:
        if node is None:
            return None
        keys = ("lat", "lon", "alt")
        m = self.r.mapping(node, "origin", keys, keys, what="{lat: deg, lon: deg, alt: m AMSL}")
        return GeoOrigin(
            lat=self.r.number(m["lat"].value, "origin.lat", _Range(-90.0, 90.0)),
            lon=self.r.number(m["lon"].value, "origin.lon", _Range(-180.0, 180.0)),
            alt=self.r.number(m["alt"].value, "origin.alt", _Range(-500.0, 9000.0)),
        )

    def _controller(
        self, node: yaml.Node | None, rate_node: yaml.Node | None, rate_hz: float
    ) -> tuple[str, Any]:
        from swarmctl.control import law

        kinds = tuple(law.CONTROLLER_KINDS)
        kind = "adrc"
        # Any: the values are checked by the parameter dataclass itself, when it is built.
        overrides: dict[str, tuple[yaml.Node, Any]] = {}
        # The allowed keys depend on the kind, so read the kind first, then check the keys against it.
        if isinstance(node, yaml.MappingNode):
            for key_node, value_node in node.value:
                if isinstance(key_node, yaml.ScalarNode) and key_node.value == "kind":
                    kind = self.r.choice(value_node, "controller.kind", kinds, "a controller kind")
        defaults = law.default_params(kind)
        owner = type(defaults).__name__
        fields = {f.name: f for f in dataclasses.fields(defaults)}
        try:
            declared = typing.get_type_hints(type(defaults))
        except (
            NameError,
            TypeError,
        ):  # an annotation that cannot be resolved: fall back on the defaults' types
            declared = {}
        if node is not None:
            entries = self.r.mapping(
                node,
                "controller",
                ("kind", *fields),
                what=f"{{kind: {'|'.join(kinds)}, <parameter>: value, ...}}",
            )
            for key, entry in entries.items():
                if key != "kind":
                    value = self._param_value(
                        entry.value, f"controller.{key}", declared.get(key), getattr(defaults, key)
                    )
                    overrides[key] = (entry.value, value)
        # Apply each override alone first, so that a bad value is reported at its own line.
        for key, (value_node, value) in overrides.items():
            self._build(
                lambda k=key, v=value: dataclasses.replace(defaults, **{k: v}),
                value_node,
                f"controller.{key}",
                owner,
            )
        where = node if node is not None else (rate_node if rate_node is not None else 1)
        params = self._build(
            lambda: dataclasses.replace(defaults, **{k: v for k, (_, v) in overrides.items()}),
            where,
            "controller",
            owner,
        )
        validate_for = getattr(params, "validate_for", None)
        if validate_for is not None:
            # An observer too fast for the loop rate diverges: the fix is either key, so point at the controller.
            self._build(
                lambda: validate_for(1.0 / rate_hz), where, f"controller at rate_hz {rate_hz:g}", owner
            )
        return kind, params

    def _param_value(self, node: yaml.Node, path: str, declared: object, default: object) -> object:
        """Read a controller parameter with the type its dataclass field declares (number, 3-list, bool, null)."""
        options = (
            typing.get_args(declared)
            if typing.get_origin(declared) in (Union, types.UnionType)
            else (declared,)
        )
        if declared is bool or isinstance(default, bool):
            return self.r.boolean(node, path)
        if type(None) in options and isinstance(node, yaml.ScalarNode) and self.r.scalar(node, path) is None:
            return None
        per_axis = isinstance(default, tuple) or any(
            option is tuple or typing.get_origin(option) is tuple for option in options
        )
        bounds = CONTROLLER_BOUNDS.get(path.removeprefix("controller."), _ANY)
        if per_axis and isinstance(node, yaml.SequenceNode):
            return self.r.vector(node, path, 3, "north, east, down", bounds)
        if declared is int or (
            declared is None and isinstance(default, int) and not isinstance(default, bool)
        ):
            return self.r.integer(node, path, bounds)
        value = self.r.scalar(node, path)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            allowed = "a number or a list of 3 numbers [north, east, down]" if per_axis else "a number"
            self.r.fail(node, f"{path}: expected a number, got {_type_name(node, value)}", allowed)
        return self.r.number(node, path, bounds)

    def _build(self, make: Any, where: yaml.Node | int, path: str, owner: str) -> Any:
        """Call a parameter constructor; its ConfigError/ValueError/TypeError becomes a MissionError at ``where``."""
        try:
            return make()
        except (ConfigError, ValueError, TypeError) as exc:
            if isinstance(exc, MissionError):
                raise
            allowed = owner if owner.startswith("a ") else f"values {owner} accepts (see missions/README.md)"
            self.r.fail(where, f"{path}: {_one_line(str(exc))}", allowed)

    def _repulsion(self, node: yaml.Node | None) -> RepulsionParams:
        from swarmctl.control.repulsion import RepulsionParams

        keys = ("enabled", "gain", "safe_distance_m", "max_speed_mps", "horizontal_only", "approach_filter")
        # Keys left out keep the parameter class's defaults.
        values: dict[str, Any] = {}
        if node is None:
            return self._build(lambda: RepulsionParams(**values), 1, "repulsion", "RepulsionParams")
        r = self.r
        m = r.mapping(
            node, "repulsion", keys, what="{enabled, gain, safe_distance_m, max_speed_mps, horizontal_only}"
        )
        for key, entry in m.items():
            path = f"repulsion.{key}"
            if key in ("enabled", "horizontal_only", "approach_filter"):
                values[key] = r.boolean(entry.value, path)
            elif key == "gain":
                values[key] = r.number(entry.value, path, _Range(0.0, 100.0, low_open=True))
            elif key == "safe_distance_m":
                values[key] = r.number(entry.value, path, _Range(0.0, MAX_SPACING_M, low_open=True))
            else:
                values[key] = r.optional_number(entry.value, path, _Range(0.0, MAX_SPEED_MPS, low_open=True))
        return self._build(lambda: RepulsionParams(**values), node, "repulsion", "RepulsionParams")

    def _settle(self, node: yaml.Node | None) -> tuple[float, float]:
        if node is None:
            return DEFAULT_SETTLE_TOLERANCE_M, DEFAULT_SETTLE_DWELL_S
        m = self.r.mapping(node, "settle", ("tolerance_m", "dwell_s"), what="{tolerance_m: m, dwell_s: s}")
        tolerance = DEFAULT_SETTLE_TOLERANCE_M
        dwell = DEFAULT_SETTLE_DWELL_S
        if "tolerance_m" in m:
            tolerance = self.r.number(
                m["tolerance_m"].value, "settle.tolerance_m", _Range(0.0, 10.0, low_open=True)
            )
        if "dwell_s" in m:
            dwell = self.r.number(m["dwell_s"].value, "settle.dwell_s", _Range(0.0, 60.0))
        return tolerance, dwell

    def _wind(self, node: yaml.Node | None) -> WindParams:
        if node is None:
            return WindParams()
        keys = ("mean", "gust_std", "gust_tau_s")
        m = self.r.mapping(node, "wind", keys, what="{mean: [n, e, d], gust_std: m/s, gust_tau_s: s}")
        defaults = WindParams()
        mean = defaults.mean
        if "mean" in m:
            north, east, down = self.r.vector(
                m["mean"].value, "wind.mean", 3, "north, east, down", _Range(-30.0, 30.0)
            )
            mean = (north, east, down)
        gust_std = defaults.gust_std
        if "gust_std" in m:
            gust_std = self.r.number(m["gust_std"].value, "wind.gust_std", _Range(0.0, 10.0))
        gust_tau_s = defaults.gust_tau_s
        if "gust_tau_s" in m:
            gust_tau_s = self.r.number(
                m["gust_tau_s"].value, "wind.gust_tau_s", _Range(0.0, 600.0, low_open=True)
            )
        return self._build(
            lambda: WindParams(mean=mean, gust_std=gust_std, gust_tau_s=gust_tau_s),
            node,
            "wind",
            "WindParams",
        )

    def _noise(self, node: yaml.Node | None) -> tuple[float, float]:
        if node is None:
            return 0.0, 0.0
        m = self.r.mapping(
            node,
            "noise",
            ("position_std_m", "estimator_drift_mps"),
            what="{position_std_m: m, estimator_drift_mps: m/s}",
        )
        position = 0.0
        drift = 0.0
        if "position_std_m" in m:
            position = self.r.number(m["position_std_m"].value, "noise.position_std_m", _Range(0.0, 10.0))
        if "estimator_drift_mps" in m:
            drift = self.r.number(m["estimator_drift_mps"].value, "noise.estimator_drift_mps", _Range(0.0, 2.0))
        return position, drift

    def _spawn(
        self, node: yaml.Node | None, collision_distance_m: float, collision_node: yaml.Node | None
    ) -> tuple[str, float]:
        layout = "grid"
        spacing = DEFAULT_SPAWN_SPACING_M
        spacing_node: yaml.Node | None = None
        if node is not None:
            m = self.r.mapping(
                node, "spawn", ("layout", "spacing_m"), what="{layout: grid|row|column, spacing_m: m}"
            )
            if "layout" in m:
                layout = self.r.choice(m["layout"].value, "spawn.layout", SPAWN_LAYOUTS, "a spawn layout")
            if "spacing_m" in m:
                spacing_node = m["spacing_m"].value
                spacing = self.r.number(
                    spacing_node, "spawn.spacing_m", _Range(0.0, MAX_SPACING_M, low_open=True)
                )
        if spacing <= collision_distance_m:
            if spacing_node is not None:
                self.r.fail(
                    spacing_node,
                    f"spawn.spacing_m: {spacing:g} m would start vehicles within the collision distance "
                    f"({collision_distance_m:g} m)",
                    "spacing_m > collision_distance_m",
                )
            assert collision_node is not None  # the default collision distance is below the default spacing
            self.r.fail(
                collision_node,
                f"collision_distance_m: {collision_distance_m:g} m is not below the spawn spacing "
                f"({spacing:g} m, the default)",
                "a collision distance below spawn.spacing_m",
            )
        if spacing_node is not None and spacing < collision_distance_m + SPAWN_MARGIN_M:
            self.warnings.append(
                f"{self.r.source}:{_line_of(spacing_node)}: warning: spawn.spacing_m: {spacing:g} m leaves less "
                f"than {SPAWN_MARGIN_M:g} m above the collision distance; PX4 flies the takeoff on its own, "
                "before any formation control, and gusts push each vehicle its own way"
            )
        return layout, spacing

    def _safety(self, node: yaml.Node | None) -> tuple[SafetyPolicy, yaml.Node | None]:
        """The safety policy, and the node of ``near_miss_m`` if given (resolved once the steps are known)."""
        if node is None:
            return SafetyPolicy(), None
        r = self.r
        keys = ("stale_s", "rejoin_after_s", "dead_reckoning_s", "on_vehicle_lost", "rejoin", "on_separation", "on_command_refused",
                "geofence", "near_miss_m")
        m = r.mapping(node, "safety", keys, what="{stale_s, on_vehicle_lost, rejoin, on_separation, "
                      "on_command_refused, geofence, near_miss_m}")
        values: dict[str, Any] = {}
        choices = {"on_vehicle_lost": VEHICLE_LOST_ACTIONS, "rejoin": REJOIN_RULES,
                   "on_separation": SEPARATION_ACTIONS, "on_command_refused": REFUSED_ACTIONS}
        near_miss_node = None
        for key, entry in m.items():
            path = f"safety.{key}"
            if key == "near_miss_m":
                near_miss_node = entry.value
            elif key in choices:
                values[key] = r.choice(entry.value, path, choices[key], "an action")
            elif key == "geofence":
                values[key] = self._geofence(entry.value)
            else:
                values[key] = r.number(entry.value, path, _Range(0.0, 60.0, low_open=key == "stale_s"))
        return self._build(lambda: SafetyPolicy(**values), node, "safety", "SafetyPolicy"), near_miss_node

    def _near_miss(
        self, node: yaml.Node | None, vehicles: int, collision_distance_m: float, spawn_spacing_m: float,
        steps: Sequence[Step],
    ) -> float:
        """``safety.near_miss_m``, or by default the collision distance plus NEAR_MISS_MARGIN_M, but never more
        than halfway from the collision distance to the smallest spacing the mission asks for (spawn, formation
        steps): a formation held at its slots is not a near miss."""
        spacings = [spawn_spacing_m, *(s.spacing_m for s in steps if isinstance(s, FormationStep))]
        tightest = min(spacings) if vehicles >= 2 else math.inf  # one vehicle: no pair, no spacing
        if node is None:
            return min(collision_distance_m + NEAR_MISS_MARGIN_M, (collision_distance_m + tightest) / 2)
        near_miss_m = self.r.number(node, "safety.near_miss_m", _Range(0.0, MAX_SPACING_M, low_open=True))
        if near_miss_m <= collision_distance_m:
            self.r.fail(
                node,
                f"safety.near_miss_m: {near_miss_m:g} m is not above the collision distance "
                f"({collision_distance_m:g} m)",
                f"a distance > collision_distance_m ({collision_distance_m:g} m) and <= {MAX_SPACING_M:g}",
            )
        if near_miss_m >= tightest:
            # Still safe to fly, only noisy: every pair held at that spacing is one long near miss.
            self.warnings.append(
                f"{self.r.source}:{_line_of(node)}: warning: safety.near_miss_m: {near_miss_m:g} m is not below "
                f"the smallest spacing the mission asks for ({tightest:g} m): vehicles held in their slots "
                "count as near misses"
            )
        return near_miss_m

    def _geofence(self, node: yaml.Node) -> Geofence:
        r = self.r
        keys = ("radius_m", "polygon", "ceiling_m", "action", "lookahead_s", "return_speed_mps")
        m = r.mapping(node, "safety.geofence", keys, what="{radius_m: m} or {polygon: [[n, e], ...]}, "
                      "ceiling_m, action: return|land")
        values: dict[str, Any] = {}
        for key, entry in m.items():
            path = f"safety.geofence.{key}"
            if key == "polygon":
                items = r.sequence(entry.value, path, "a list of at least 3 [north, east] points")
                if len(items) < 3:
                    r.fail(entry.value, f"{path}: {len(items)} points do not enclose an area", "at least 3 points")
                values[key] = tuple(r.point(item, f"{path}[{i}]") for i, item in enumerate(items))
            elif key == "action":
                values[key] = r.choice(entry.value, path, FENCE_ACTIONS, "a geofence action")
            elif key == "ceiling_m":
                values[key] = r.number(entry.value, path, _ALTITUDE)
            elif key == "radius_m":
                values[key] = r.number(entry.value, path, _Range(0.0, MAX_DISTANCE_M, low_open=True))
            else:
                values[key] = r.number(entry.value, path, _Range(0.0, 60.0, low_open=True))
        if ("radius_m" in values) == ("polygon" in values):
            r.fail(node, "safety.geofence: give exactly one of radius_m or polygon", "{radius_m: m} or {polygon: ...}")
        return self._build(lambda: Geofence(**values), node, "safety.geofence", "Geofence")

    def _faults(self, node: yaml.Node | None, vehicles: int) -> tuple[FaultSpec, ...]:
        if node is None:
            return ()
        from swarmctl.vehicles.mock_faults import COMMANDS

        r = self.r
        items = r.sequence(node, "faults", "a list of {at_s, vehicle, kind, ...}")
        faults = []
        for i, item in enumerate(items):
            path = f"faults[{i}]"
            keys = ("at_s", "vehicle", "kind", "duration_s", "command", "times", "velocity")
            m = r.mapping(item, path, keys, ("at_s", "vehicle", "kind"), what="{at_s, vehicle, kind, ...}")
            at_s = r.number(m["at_s"].value, f"{path}.at_s", _Range(0.0, MAX_DURATION_S))
            vnode = m["vehicle"].value
            raw = r.scalar(vnode, f"{path}.vehicle")
            names = [f"uav{k + 1}" for k in range(vehicles)]
            allowed = f"a vehicle name uav1..uav{vehicles} or its number 1..{vehicles}"
            if isinstance(raw, str) and raw in names:
                vehicle = names.index(raw)
            elif isinstance(raw, bool) or not isinstance(raw, (str, int)):
                r.fail(vnode, f"{path}.vehicle: expected a vehicle, got {_type_name(vnode, raw)}", allowed)
            elif isinstance(raw, str) or not 1 <= raw <= vehicles:
                r.fail(vnode, f"{path}.vehicle: {_shown(raw)} is not a vehicle of this mission "
                       f"({vehicles} vehicle{'s' if vehicles != 1 else ''})", allowed)
            else:
                vehicle = raw - 1
            kind = r.choice(m["kind"].value, f"{path}.kind", FAULT_KINDS, "a fault")
            duration = r.number(m["duration_s"].value, f"{path}.duration_s", _DURATION) if "duration_s" in m else None
            command = times = velocity = None
            if kind in ("refuse", "no_answer"):
                if "command" not in m:
                    r.fail(item, f"{path}: a {kind} fault needs a command", ", ".join(COMMANDS))
                command = r.choice(m["command"].value, f"{path}.command", COMMANDS, "a command")
                if "times" in m:
                    times = r.integer(m["times"].value, f"{path}.times", _Range(1, 1000))
            else:
                for key in ("command", "times"):
                    if key in m:
                        r.fail(m[key].key_node, f"{path}.{key}: only a refuse or no_answer fault takes {key}",
                               "kind: refuse or no_answer")
            if kind == "gust":
                north, east, down = (3.0, 0.0, 0.0) if "velocity" not in m else r.vector(
                    m["velocity"].value, f"{path}.velocity", 3, "north, east, down", _Range(-30.0, 30.0)
                )
                velocity = (north, east, down)
            elif "velocity" in m:
                r.fail(m["velocity"].key_node, f"{path}.velocity: only a gust fault takes a velocity", "kind: gust")
            faults.append(FaultSpec(_line_of(item), at_s, vehicle, kind, duration, command, times, velocity))
        return tuple(faults)

    def _timeouts(self, node: yaml.Node | None, highest_m: float) -> tuple[float, float, float]:
        takeoff_s, land_s = default_timeouts(highest_m)
        values = {"connect_s": DEFAULT_CONNECT_TIMEOUT_S, "takeoff_s": takeoff_s, "land_s": land_s}
        if node is not None:
            m = self.r.mapping(
                node, "timeouts", tuple(values), what="{connect_s: s, takeoff_s: s, land_s: s}"
            )
            for key, entry in m.items():
                values[key] = self.r.number(entry.value, f"timeouts.{key}", _DURATION)
                # A timeout shorter than PX4 needs at its own speed can only fail the flight.
                speed = {"takeoff_s": PX4_TAKEOFF_SPEED_MPS, "land_s": PX4_LAND_SPEED_MPS}.get(key)
                if speed is not None and values[key] < highest_m / speed:
                    verb = "climb to" if key == "takeoff_s" else "land from"
                    self.r.fail(
                        entry.value,
                        f"timeouts.{key}: {values[key]:g} s is too short to {verb} {highest_m:g} m at PX4's "
                        f"{speed:g} m/s ({highest_m / speed:.0f} s at least)",
                        f"at least {math.ceil(highest_m / speed)} s, or leave it out (default here: "
                        f"{takeoff_s if key == 'takeoff_s' else land_s:g} s)",
                    )
        return values["connect_s"], values["takeoff_s"], values["land_s"]

    def _check_fence(self, steps: Sequence[Step], fence: Geofence) -> None:
        """Steps that would fly the swarm out of its own geofence contradict it: refused at the step's line."""
        import numpy as np

        for index, step in enumerate(steps):
            path = f"steps[{index}].{step.kind}"
            if isinstance(step, (TakeoffStep, AltitudeStep)) and step.altitude_m > fence.ceiling_m:
                self.r.fail(
                    step.line,
                    f"{path}: {step.altitude_m:g} m is above the geofence ceiling ({fence.ceiling_m:g} m)",
                    f"altitudes up to safety.geofence.ceiling_m ({fence.ceiling_m:g} m)",
                )
            if isinstance(step, MoveStep):
                for north, east in step.waypoints:
                    point = np.array([[north, east, -min(fence.ceiling_m, 1.0)]])
                    if not bool(fence.inside(point)[0]):
                        # Still safe (the fence clamps every setpoint), so a warning: a rehearsal may mean it.
                        self.warnings.append(
                            f"{self.r.source}:{step.line}: warning: {path}: the leader leaves the geofence at "
                            f"[{north:g}, {east:g}]; the fence will hold the vehicles back"
                        )
                        break

    # -- steps -------------------------------------------------------------------------------------------------

    def _steps(
        self, node: yaml.Node, vehicles: int, altitude_m: float, collision_distance_m: float
    ) -> tuple[Step, ...]:
        r = self.r
        items = r.sequence(node, "steps", "a list of steps: takeoff, formation, hold, move, altitude, land")
        if not items:
            r.fail(node, "steps: the list is empty", "a list of steps starting with takeoff")
        steps: list[Step] = []
        takeoff_line: int | None = None
        land_line: int | None = None
        formation_line: int | None = None
        for index, item in enumerate(items):
            path = f"steps[{index}]"
            kind, params = self._step_kind(item, path)
            path = f"{path}.{kind}"
            line = _line_of(item)
            # Order first: a step that cannot be flown where it stands is wrong whatever its parameters are.
            if land_line is not None:
                r.fail(item, f"{path}: a step after land (line {land_line})", "land as the last step")
            if kind == "takeoff" and takeoff_line is not None:
                r.fail(
                    item,
                    f"{path}: the swarm is already airborne (takeoff at line {takeoff_line})",
                    "one takeoff, as the first step",
                )
            if kind != "takeoff" and takeoff_line is None:
                r.fail(item, f"{path}: {kind} before takeoff", "takeoff as the first step")
            needs_formation = kind in ("move", "altitude") or (kind == "hold" and self._is_until(params))
            if needs_formation and formation_line is None:
                r.fail(
                    item,
                    f"{path}: {kind} before any formation step",
                    "a formation step first, so that the swarm has slots to keep",
                )

            step: Step
            if kind == "takeoff":
                step = self._takeoff(params, path, line, altitude_m)
                takeoff_line = line
            elif kind == "land":
                if params is not None:
                    r.mapping(params, path, (), what="no parameters: land")
                step = LandStep(line)
                land_line = line
            else:
                assert params is not None  # _step_kind fails these steps when they come without parameters
                if kind == "formation":
                    step = self._formation(params, path, line, vehicles, collision_distance_m)
                    formation_line = line
                elif kind == "hold":
                    step = self._hold(params, path, line)
                elif kind == "move":
                    step = self._move(params, path, line)
                else:
                    step = self._altitude(params, path, line)
            steps.append(step)
        last = steps[-1]
        if last.kind not in ("land", "hold"):
            r.fail(
                items[-1],
                f"steps[{len(steps) - 1}].{last.kind}: the mission ends in the air",
                "land as the last step (or hold, to leave the swarm hovering)",
            )
        return tuple(steps)

    def _step_kind(self, item: yaml.Node, path: str) -> tuple[str, yaml.Node | None]:
        """A step is a bare name (takeoff, land) or a mapping with exactly one step name."""
        r = self.r
        usage = "one of " + ", ".join(STEP_KINDS) + ", as a name or {name: {parameters}}"
        if isinstance(item, yaml.ScalarNode):
            value = r.scalar(item, path)
            if not isinstance(value, str):
                r.fail(item, f"{path}: expected a step, got {_type_name(item, value)}", usage)
            kind, params = value, None
        elif isinstance(item, yaml.MappingNode):
            r._check_tag(item, path)
            if len(item.value) != 1:
                names = ", ".join(str(k.value) for k, _ in item.value) or "none"
                r.fail(
                    item,
                    f"{path}: a step has exactly one step name, got {len(item.value)} ({names})",
                    "one step per list item (start each with '-')",
                )
            key_node, params = item.value[0]
            if not isinstance(key_node, yaml.ScalarNode):
                r.fail(key_node, f"{path}: expected a step name, got {_type_name(key_node)}", usage)
            kind = str(key_node.value)
            if isinstance(params, yaml.ScalarNode) and r.scalar(params, path) is None:
                params = None  # `- land:` with nothing after the colon
        else:
            r.fail(item, f"{path}: expected a step, got a list", usage)
        if kind not in STEP_KINDS:
            r.fail(
                item,
                f"{path}: {_shown(kind)} is not a step{_suggestion(kind, STEP_KINDS)}",
                ", ".join(STEP_KINDS),
            )
        if params is None and kind not in ("takeoff", "land"):
            r.fail(item, f"{path}.{kind}: needs parameters", _STEP_USAGE[kind])
        return kind, params

    def _is_until(self, params: yaml.Node | None) -> bool:
        return isinstance(params, yaml.MappingNode) and any(
            isinstance(k, yaml.ScalarNode) and k.value == "until" for k, _ in params.value
        )

    def _takeoff(self, params: yaml.Node | None, path: str, line: int, altitude_m: float) -> TakeoffStep:
        if params is not None:
            m = self.r.mapping(params, path, ("altitude_m",), what=_STEP_USAGE["takeoff"])
            if "altitude_m" in m:
                altitude_m = self.r.number(m["altitude_m"].value, f"{path}.altitude_m", _ALTITUDE)
        return TakeoffStep(line, altitude_m)

    def _formation(
        self, params: yaml.Node, path: str, line: int, vehicles: int, collision_distance_m: float
    ) -> FormationStep:
        from swarmctl.control import assignment as assignment_module
        from swarmctl.control import formation as formation_module

        r = self.r
        shapes = tuple(formation_module.SHAPES)
        assignments = tuple(assignment_module.ASSIGNMENTS)
        keys = ("shape", "spacing_m", "heading_deg", "assignment", "slots", "polar")
        m = r.mapping(params, path, keys, what=_STEP_USAGE["formation"])
        given = [key for key in ("shape", "slots", "polar") if key in m]
        if len(given) != 1:
            where = m[given[1]].key_node if len(given) > 1 else params
            r.fail(
                where,
                f"{path}: " + ("give only one of " + " and ".join(given) if given else "no shape given"),
                "exactly one of shape, slots, polar",
            )
        heading = 0.0
        if "heading_deg" in m:
            heading = r.number(m["heading_deg"].value, f"{path}.heading_deg", _Range(-360.0, 360.0))
        # Planned transitions are collision-free by construction with the optimal assignment; the paper's
        # method keeps slot k with vehicle k.
        assignment = "optimal" if self.avoidance == "planned" else "fixed"
        if "assignment" in m:
            assignment = r.choice(m["assignment"].value, f"{path}.assignment", assignments, "an assignment")

        if "shape" in m:
            shape = r.choice(m["shape"].value, f"{path}.shape", shapes, "a formation")
            spacing = DEFAULT_SPACING_M
            spacing_node = m["spacing_m"].value if "spacing_m" in m else params
            if "spacing_m" in m:
                spacing = r.number(
                    spacing_node, f"{path}.spacing_m", _Range(0.0, MAX_SPACING_M, low_open=True)
                )
            if spacing <= collision_distance_m:
                default = "" if "spacing_m" in m else " (the default)"
                r.fail(
                    spacing_node,
                    f"{path}.spacing_m: {spacing:g} m{default} puts neighbouring slots within the collision "
                    f"distance ({collision_distance_m:g} m)",
                    "spacing_m > collision_distance_m",
                )
            if vehicles >= 2:
                self._check_planned_spacing(spacing_node, f"{path}.spacing_m", spacing, collision_distance_m)
            # The shape itself may refuse this many vehicles.
            self._build(
                lambda: formation_module.formation_offsets(shape, vehicles, spacing),
                m["shape"].value,
                f"{path}.shape",
                "a named formation of this many vehicles (or custom slots)",
            )
            return FormationStep(line, shape, spacing, heading, assignment, None)

        if "spacing_m" in m:
            r.fail(
                m["spacing_m"].key_node,
                f"{path}.spacing_m: spacing applies to named shapes only",
                "spacing_m with shape; slots and polar give the positions themselves",
            )
        key = given[0]
        slots_node = m[key].value
        noun = "[north, east]" if key == "slots" else "[l_d, phi_deg]"
        items = r.sequence(slots_node, f"{path}.{key}", f"a list of {vehicles} {noun} pairs, one per vehicle")
        if len(items) != vehicles:
            r.fail(
                slots_node,
                f"{path}.{key}: {len(items)} slots for {vehicles} vehicles",
                f"exactly {vehicles} slots, one per vehicle",
            )
        offsets: list[tuple[float, float]] = []
        for i, item in enumerate(items):
            item_path = f"{path}.{key}[{i}]"
            if key == "slots":
                offsets.append(r.point(item, item_path))
            else:
                items_i = r.sequence(item, item_path, "[l_d, phi_deg]")
                if len(items_i) != 2:
                    r.fail(item, f"{item_path}: expected 2 numbers, got {len(items_i)}", "[l_d, phi_deg]")
                distance = r.number(items_i[0], f"{item_path}[0]", _Range(0.0, MAX_DISTANCE_M))
                angle = math.radians(r.number(items_i[1], f"{item_path}[1]", _Range(-360.0, 360.0)))
                # Paper eq. 2: x = l_d cos(phi_d), y = l_d sin(phi_d), x north and y east.
                offsets.append((distance * math.cos(angle), distance * math.sin(angle)))
            for j, other in enumerate(offsets[:-1]):
                gap = math.dist(offsets[-1], other)
                if gap < _COINCIDENT_M:
                    r.fail(
                        item, f"{item_path}: coincides with {key}[{j}]", "a distinct position for every slot"
                    )
                if gap <= collision_distance_m:
                    r.fail(
                        item,
                        f"{item_path}: {gap:.3g} m from {key}[{j}], within the collision distance "
                        f"({collision_distance_m:g} m)",
                        "slots farther apart than collision_distance_m",
                    )
        smallest_gap = min(
            (math.dist(a, b) for i, a in enumerate(offsets) for b in offsets[i + 1 :]), default=0.0
        )
        if len(offsets) >= 2:
            self._check_planned_spacing(slots_node, f"{path}.{key}", smallest_gap, collision_distance_m)
        return FormationStep(line, "custom", smallest_gap, heading, assignment, tuple(offsets))

    def _check_planned_spacing(
        self, node: yaml.Node, path: str, spacing_m: float, collision_distance_m: float
    ) -> None:
        if self.avoidance != "planned" or (why := planned_spacing_error(spacing_m, collision_distance_m)) is None:
            return
        least = collision_distance_m + PLANNED_SPACING_MARGIN_M
        self.r.fail(
            node,
            f"{path}: {why}",
            f"slots at least {least:g} m apart (collision_distance_m + {PLANNED_SPACING_MARGIN_M:g}), "
            "or avoidance: paper",
        )

    def _hold(self, params: yaml.Node, path: str, line: int) -> HoldStep:
        r = self.r
        m = r.mapping(params, path, ("duration_s", "until", "timeout_s"), what=_STEP_USAGE["hold"])
        if "duration_s" in m and "until" in m:
            r.fail(m["until"].key_node, f"{path}: give duration_s or until, not both", _STEP_USAGE["hold"])
        if "duration_s" in m:
            if "timeout_s" in m:
                r.fail(
                    m["timeout_s"].key_node,
                    f"{path}.timeout_s: applies only to until: settled",
                    _STEP_USAGE["hold"],
                )
            return HoldStep(
                line, r.number(m["duration_s"].value, f"{path}.duration_s", _DURATION), False, None
            )
        if "until" not in m:
            r.fail(params, f"{path}: needs duration_s or until", _STEP_USAGE["hold"])
        r.choice(m["until"].value, f"{path}.until", ("settled",), "a hold condition")
        timeout = DEFAULT_HOLD_TIMEOUT_S
        if "timeout_s" in m:
            timeout = r.number(m["timeout_s"].value, f"{path}.timeout_s", _DURATION)
        return HoldStep(line, None, True, timeout)

    def _move(self, params: yaml.Node, path: str, line: int) -> MoveStep:
        r = self.r
        m = r.mapping(
            params, path, ("to", "waypoints", "speed_mps"), required=("speed_mps",), what=_STEP_USAGE["move"]
        )
        if ("to" in m) == ("waypoints" in m):
            where = m["waypoints"].key_node if "to" in m else params
            r.fail(
                where,
                f"{path}: " + ("give to or waypoints, not both" if "to" in m else "no destination given"),
                "exactly one of to: [n, e] and waypoints: [[n, e], ...]",
            )
        if "to" in m:
            waypoints: tuple[tuple[float, float], ...] = (r.point(m["to"].value, f"{path}.to"),)
        else:
            items = r.sequence(m["waypoints"].value, f"{path}.waypoints", "a list of [north, east] points")
            if not items:
                r.fail(
                    m["waypoints"].value, f"{path}.waypoints: the list is empty", "at least one [north, east]"
                )
            waypoints = tuple(r.point(item, f"{path}.waypoints[{i}]") for i, item in enumerate(items))
        speed_node = m["speed_mps"].value
        speed = r.number(speed_node, f"{path}.speed_mps", _Range(0.0, MAX_SPEED_MPS, low_open=True))
        u_max = self.u_max_xy
        if speed > u_max:
            # The slots would move faster than any vehicle is allowed to fly: the formation falls behind for good.
            r.fail(
                speed_node,
                f"{path}.speed_mps: {speed:g} m/s is faster than the controller's command limit u_max_xy "
                f"({u_max:g} m/s), so the formation could not follow the leader",
                f"speed_mps <= {u_max:g} (or raise controller.u_max_xy)",
            )
        return MoveStep(line, waypoints, speed)

    def _altitude(self, params: yaml.Node, path: str, line: int) -> AltitudeStep:
        m = self.r.mapping(
            params, path, ("altitude_m",), required=("altitude_m",), what=_STEP_USAGE["altitude"]
        )
        return AltitudeStep(line, self.r.number(m["altitude_m"].value, f"{path}.altitude_m", _ALTITUDE))
