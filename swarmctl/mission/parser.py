"""Mission scripts: YAML text -> a typed, validated :class:`~swarmctl.mission.model.Mission`, before anything
flies.

Every problem a mission file can have (bad YAML, a duplicate or unknown key, a wrong type, a missing key, a value
out of range, impossible geometry, steps in an order that cannot be flown, more vehicles than connections) is
reported as one :class:`~swarmctl.errors.MissionError` whose text is exactly one line (see
:mod:`swarmctl.mission.reader`). The top-level keys are walked here in order; each section has its own parser
(:mod:`~swarmctl.mission.controller`, :mod:`~swarmctl.mission.sections`, :mod:`~swarmctl.mission.steps`).

The format is documented in ``missions/README.md``. Parsing only: flying a mission is the replay engine's job.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Callable
from pathlib import Path

import yaml

from swarmctl.errors import ConfigError, MissionError
from swarmctl.mission.controller import ControllerSection
from swarmctl.mission.model import (
    AVOIDANCE_MODES,
    DEFAULT_ALTITUDE_M,
    DEFAULT_COLLISION_DISTANCE_M,
    DEFAULT_RATE_HZ,
    DEFAULT_YAW_DEG,
    MAX_RATE_HZ,
    MAX_SPACING_M,
    MAX_VEHICLES,
    MIN_RATE_HZ,
    AltitudeStep,
    Mission,
    TakeoffStep,
)
from swarmctl.mission.reader import ALTITUDE, Entry, Range, Reader, read_bounded, shown, type_name
from swarmctl.mission.sections import FaultsSection, SafetySection, SettingsSections
from swarmctl.mission.steps import StepContext, StepsParser

__all__ = ["SHIPPED_MISSIONS_ENV", "load_mission", "parse_mission", "shipped_missions_dir", "validate_command"]


def load_mission(path: str | Path, vehicles_available: int | None = None) -> Mission:
    """Read and validate a mission file. Raises :class:`MissionError` (one line) for anything wrong with it.

    ``vehicles_available`` is the number of connections given on the command line (None: not checked).
    """
    source = str(path)
    data = read_bounded(source)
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
    # This file is swarmctl/mission/parser.py: the checkout is above swarmctl/.
    places.append(Path(__file__).resolve().parents[2] / "missions")
    for prefix in dict.fromkeys([sysconfig.get_path("data"), sys.prefix, sys.base_prefix]):
        places.append(Path(prefix) / "share" / "swarmctl" / "missions")
    for place in places:
        if (place / marker).is_file():
            return place
    raise ConfigError(
        "cannot find the shipped missions (looked in " + ", ".join(str(p) for p in places) + f"); allowed: set "
        f"{SHIPPED_MISSIONS_ENV} to a directory holding them, or give the mission files on the command line"
    )


def parse_mission(text: str, source: str = "<string>", vehicles_available: int | None = None) -> Mission:
    """Validate mission YAML ``text``; ``source`` names it in error messages. See :func:`load_mission`."""
    if vehicles_available is not None and (
        isinstance(vehicles_available, bool)
        or not isinstance(vehicles_available, int)
        or vehicles_available < 1
    ):
        raise ConfigError(f"vehicles_available must be an integer >= 1 or None, got {vehicles_available!r}")
    reader = Reader(source)
    root = reader.compose(text)
    return MissionParser(reader, vehicles_available).parse(root)


def validate_command(
    path: str, vehicles_available: int | None = None, then: Callable[[Mission], int] | None = None
) -> int:
    """``swarmctl validate``: print ``<file>: ok (...)`` and return 0, or print the one-line error and return 2.

    ``then``, when given, is called with the valid mission after the first line, and its exit code is returned
    (the CLI's pre-flight prediction). That line then says "syntax and limits ok": the plan may still be
    refused."""
    try:
        mission = load_mission(path, vehicles_available=vehicles_available)
    except MissionError as exc:
        print(str(exc), file=sys.stderr)
        return exc.exit_code
    for warning in mission.warnings:
        print(warning, file=sys.stderr)
    checked = "ok" if then is None else "syntax and limits ok"
    print(f"{path}: {checked} ({mission.name}, {mission.vehicles} vehicles, {len(mission.steps)} steps)")
    return 0 if then is None else then(mission)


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
    "yaw",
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
_YAW_ALLOWED = "heading, or a number of degrees from -360 to 360 (0 north, 90 east)"


class MissionParser:
    """Walks the composed YAML tree top-down, handing each section to its parser; the first problem found ends
    the walk with a MissionError."""

    def __init__(self, reader: Reader, vehicles_available: int | None) -> None:
        self.r = reader
        self.vehicles_available = vehicles_available
        self.settings = SettingsSections(reader)
        self._top: dict[str, Entry] = {}

    def _get(self, key: str) -> yaml.Node | None:
        entry = self._top.get(key)
        return entry.value if entry is not None else None

    def parse(self, root: yaml.Node) -> Mission:
        r, get, settings = self.r, self._get, self.settings
        self._top = r.mapping(
            root, "mission", _TOP_KEYS, _REQUIRED_TOP_KEYS, what="a mapping with name, vehicles and steps"
        )
        name, description, vehicles = self._header()
        rate_node = get("rate_hz")
        rate_hz = (
            DEFAULT_RATE_HZ
            if rate_node is None
            else r.number(rate_node, "rate_hz", Range(MIN_RATE_HZ, MAX_RATE_HZ))
        )
        altitude_m = settings.number_or(get("altitude_m"), "altitude_m", ALTITUDE, DEFAULT_ALTITUDE_M)
        origin = settings.origin(get("origin"))
        leader = (0.0, 0.0) if (n := get("leader")) is None else r.point(n, "leader")
        controller_kind, controller_params = ControllerSection(r).parse(get("controller"), rate_node, rate_hz)
        repulsion = settings.repulsion(get("repulsion"))
        avoidance = "planned" if (n := get("avoidance")) is None else r.choice(n, "avoidance", AVOIDANCE_MODES, "an avoidance mode")
        yaw_deg = self._yaw(get("yaw"))
        expect_collisions = False if (n := get("expect_collisions")) is None else r.boolean(n, "expect_collisions")
        collision_distance_m = settings.number_or(
            get("collision_distance_m"),
            "collision_distance_m",
            Range(0.0, MAX_SPACING_M, low_open=True),
            DEFAULT_COLLISION_DISTANCE_M,
        )
        settle_tolerance_m, settle_dwell_s = settings.settle(get("settle"))
        wind = settings.wind(get("wind"))
        position_noise_std_m, estimator_drift_mps = settings.noise(get("noise"))
        spawn_layout, spawn_spacing_m = settings.spawn(
            get("spawn"), collision_distance_m, get("collision_distance_m")
        )
        seed = 0 if (n := get("seed")) is None else r.integer(n, "seed", Range(0, 2**32 - 1))
        context = StepContext(
            vehicles, altitude_m, collision_distance_m, avoidance, float(controller_params.u_max_xy)
        )
        steps = StepsParser(r, context).parse(self._top["steps"].value)
        highest = max([altitude_m, *(s.altitude_m for s in steps if isinstance(s, (TakeoffStep, AltitudeStep)))])
        connect_s, takeoff_s, land_s = settings.timeouts(get("timeouts"), highest)
        safety_section = SafetySection(r)
        safety, near_miss_node = safety_section.parse(get("safety"))
        near_miss_m = safety_section.near_miss(near_miss_node, vehicles, collision_distance_m, spawn_spacing_m, steps)
        if safety.geofence is not None:
            from swarmctl.vehicles.spawn import spawn_positions

            safety_section.check_fence(steps, safety.geofence, spawn_positions(vehicles, spawn_layout, spawn_spacing_m))
        faults = FaultsSection(r).parse(get("faults"), vehicles)

        return Mission(
            name=name, description=description, source=r.source, vehicles=vehicles, rate_hz=rate_hz,
            altitude_m=altitude_m, origin=origin, leader=leader, controller_kind=controller_kind,
            controller_params=controller_params, repulsion=repulsion, collision_distance_m=collision_distance_m,
            near_miss_m=near_miss_m, settle_tolerance_m=settle_tolerance_m, settle_dwell_s=settle_dwell_s,
            wind=wind, position_noise_std_m=position_noise_std_m, estimator_drift_mps=estimator_drift_mps,
            spawn_layout=spawn_layout, spawn_spacing_m=spawn_spacing_m, seed=seed, connect_timeout_s=connect_s,
            takeoff_timeout_s=takeoff_s, land_timeout_s=land_s, steps=steps, safety=safety, faults=faults,
            avoidance=avoidance, yaw_deg=yaw_deg, expect_collisions=expect_collisions, warnings=tuple(r.warnings),
        )

    def _yaw(self, node: yaml.Node | None) -> float | None:
        """``yaw``: the degrees every setpoint asks for (0 north, 90 east), or ``heading`` (None): face the
        formation's heading."""
        if node is None:
            return DEFAULT_YAW_DEG
        r = self.r
        value = r.scalar(node, "yaw")
        if value == "heading":
            return None
        if isinstance(value, str):
            r.fail(node, f"yaw: {shown(value)} is not heading or a number of degrees", _YAW_ALLOWED)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            r.fail(node, f"yaw: expected heading or a number, got {type_name(node, value)}", _YAW_ALLOWED)
        if not (math.isfinite(float(value)) and -360.0 <= float(value) <= 360.0):
            r.fail(node, f"yaw: {float(value):g} is out of range", _YAW_ALLOWED)
        return float(value)

    def _header(self) -> tuple[str, str, int]:
        """The mission's name and description (stripped), and its number of vehicles (within the connections)."""
        r, top = self.r, self._top
        name = r.string(top["name"].value, "name")
        if "\n" in name.strip():
            r.fail(top["name"].value, "name: must be one line", "a one-line string")
        description = r.string(d, "description", allow_empty=True) if (d := self._get("description")) else ""
        vehicles_node = top["vehicles"].value
        vehicles = r.integer(vehicles_node, "vehicles", Range(1, MAX_VEHICLES))
        if self.vehicles_available is not None and vehicles > self.vehicles_available:
            r.fail(
                vehicles_node,
                f"vehicles: the mission needs {vehicles} vehicles but only {self.vehicles_available} "
                f"connection{'s were' if self.vehicles_available != 1 else ' was'} given",
                f"at most {self.vehicles_available} vehicles, or one connection per vehicle",
            )
        return name.strip(), description.strip(), vehicles
