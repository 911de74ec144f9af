"""The ``steps:`` list: each step's kind, its place in the order a swarm can fly (takeoff first, nothing after
land, a formation before anything that keeps one), and its parameters, read into the typed steps of
:mod:`swarmctl.mission.model`."""

from __future__ import annotations

import math
from dataclasses import dataclass

import yaml

from swarmctl.mission.model import (
    DEFAULT_HOLD_TIMEOUT_S,
    DEFAULT_SPACING_M,
    MAX_DISTANCE_M,
    MAX_SPACING_M,
    MAX_SPEED_MPS,
    PLANNED_SPACING_MARGIN_M,
    STEP_KINDS,
    AltitudeStep,
    FormationStep,
    HoldStep,
    LandStep,
    MoveStep,
    Step,
    TakeoffStep,
    planned_spacing_error,
)
from swarmctl.mission.reader import (
    ALTITUDE,
    DURATION,
    Entry,
    Range,
    Reader,
    line_of,
    shown,
    suggestion,
    type_name,
)

STEP_USAGE = {
    "takeoff": "takeoff, or {takeoff: {altitude_m: 5}}",
    "formation": "{formation: {shape: wedge, spacing_m: 3}} or {formation: {slots: [[n, e], ...]}}"
    " or {formation: {polar: [[l_d, phi_deg], ...]}}",
    "hold": "{hold: {duration_s: 5}} or {hold: {until: settled, timeout_s: 30}}",
    "move": "{move: {to: [n, e], speed_mps: 1}} or {move: {waypoints: [[n, e], ...], speed_mps: 1}}",
    "altitude": "{altitude: {altitude_m: 8}}",
    "land": "land",
}
# Coincident slots: closer than this is the same point for any vehicle.
_COINCIDENT_M = 1e-6


@dataclass(frozen=True)
class StepContext:
    """What the steps are checked against: the mission's settings read before them."""

    vehicles: int
    altitude_m: float
    """The mission's flight altitude: a takeoff without ``altitude_m`` climbs to it."""
    collision_distance_m: float
    avoidance: str = "planned"
    u_max_xy: float = MAX_SPEED_MPS
    """The controller's horizontal command limit: no move may be faster."""


class StepsParser:
    """Reads ``steps:`` in order; the first step that is wrong (where it stands, or in itself) ends the walk."""

    def __init__(self, reader: Reader, context: StepContext) -> None:
        self.r = reader
        self.context = context
        self.formations = FormationParser(reader, context)
        self._takeoff_line: int | None = None
        self._land_line: int | None = None
        self._formation_line: int | None = None

    def parse(self, node: yaml.Node) -> tuple[Step, ...]:
        r = self.r
        items = r.sequence(node, "steps", "a list of steps: takeoff, formation, hold, move, altitude, land")
        if not items:
            r.fail(node, "steps: the list is empty", "a list of steps starting with takeoff")
        steps: list[Step] = []
        for index, item in enumerate(items):
            path = f"steps[{index}]"
            kind, params = self._step_kind(item, path)
            path = f"{path}.{kind}"
            # Order first: a step that cannot be flown where it stands is wrong whatever its parameters are.
            self._check_order(item, path, kind, params)
            steps.append(self._step(kind, params, path, line_of(item)))
        last = steps[-1]
        if last.kind not in ("land", "hold"):
            r.fail(
                items[-1],
                f"steps[{len(steps) - 1}].{last.kind}: the mission ends in the air",
                "land as the last step (or hold, to leave the swarm hovering)",
            )
        return tuple(steps)

    def _check_order(self, item: yaml.Node, path: str, kind: str, params: yaml.Node | None) -> None:
        r = self.r
        if self._land_line is not None:
            r.fail(item, f"{path}: a step after land (line {self._land_line})", "land as the last step")
        if kind == "takeoff" and self._takeoff_line is not None:
            r.fail(
                item,
                f"{path}: the swarm is already airborne (takeoff at line {self._takeoff_line})",
                "one takeoff, as the first step",
            )
        if kind != "takeoff" and self._takeoff_line is None:
            r.fail(item, f"{path}: {kind} before takeoff", "takeoff as the first step")
        needs_formation = kind in ("move", "altitude") or (kind == "hold" and self._is_until(params))
        if needs_formation and self._formation_line is None:
            r.fail(
                item,
                f"{path}: {kind} before any formation step",
                "a formation step first, so that the swarm has slots to keep",
            )

    def _step(self, kind: str, params: yaml.Node | None, path: str, line: int) -> Step:
        """The step of ``kind`` from its parameters (its place in the order already checked)."""
        if kind == "takeoff":
            self._takeoff_line = line
            return self._takeoff(params, path, line)
        if kind == "land":
            if params is not None:
                self.r.mapping(params, path, (), what="no parameters: land")
            self._land_line = line
            return LandStep(line)
        assert params is not None  # _step_kind fails these steps when they come without parameters
        if kind == "formation":
            self._formation_line = line
            return self.formations.parse(params, path, line)
        if kind == "hold":
            return self._hold(params, path, line)
        if kind == "move":
            return self._move(params, path, line)
        return self._altitude(params, path, line)

    def _step_kind(self, item: yaml.Node, path: str) -> tuple[str, yaml.Node | None]:
        """A step is a bare name (takeoff, land) or a mapping with exactly one step name."""
        r = self.r
        usage = "one of " + ", ".join(STEP_KINDS) + ", as a name or {name: {parameters}}"
        if isinstance(item, yaml.ScalarNode):
            value = r.scalar(item, path)
            if not isinstance(value, str):
                r.fail(item, f"{path}: expected a step, got {type_name(item, value)}", usage)
            kind, params = value, None
        elif isinstance(item, yaml.MappingNode):
            r.check_tag(item, path)
            if len(item.value) != 1:
                names = ", ".join(str(k.value) for k, _ in item.value) or "none"
                r.fail(
                    item,
                    f"{path}: a step has exactly one step name, got {len(item.value)} ({names})",
                    "one step per list item (start each with '-')",
                )
            key_node, params = item.value[0]
            if not isinstance(key_node, yaml.ScalarNode):
                r.fail(key_node, f"{path}: expected a step name, got {type_name(key_node)}", usage)
            kind = str(key_node.value)
            if isinstance(params, yaml.ScalarNode) and r.scalar(params, path) is None:
                params = None  # `- land:` with nothing after the colon
        else:
            r.fail(item, f"{path}: expected a step, got a list", usage)
        if kind not in STEP_KINDS:
            r.fail(
                item,
                f"{path}: {shown(kind)} is not a step{suggestion(kind, STEP_KINDS)}",
                ", ".join(STEP_KINDS),
            )
        if params is None and kind not in ("takeoff", "land"):
            r.fail(item, f"{path}.{kind}: needs parameters", STEP_USAGE[kind])
        return kind, params

    def _is_until(self, params: yaml.Node | None) -> bool:
        return isinstance(params, yaml.MappingNode) and any(
            isinstance(k, yaml.ScalarNode) and k.value == "until" for k, _ in params.value
        )

    def _takeoff(self, params: yaml.Node | None, path: str, line: int) -> TakeoffStep:
        altitude_m = self.context.altitude_m
        if params is not None:
            m = self.r.mapping(params, path, ("altitude_m",), what=STEP_USAGE["takeoff"])
            if "altitude_m" in m:
                altitude_m = self.r.number(m["altitude_m"].value, f"{path}.altitude_m", ALTITUDE)
        return TakeoffStep(line, altitude_m)

    def _hold(self, params: yaml.Node, path: str, line: int) -> HoldStep:
        r = self.r
        m = r.mapping(params, path, ("duration_s", "until", "timeout_s"), what=STEP_USAGE["hold"])
        if "duration_s" in m and "until" in m:
            r.fail(m["until"].key_node, f"{path}: give duration_s or until, not both", STEP_USAGE["hold"])
        if "duration_s" in m:
            if "timeout_s" in m:
                r.fail(
                    m["timeout_s"].key_node,
                    f"{path}.timeout_s: applies only to until: settled",
                    STEP_USAGE["hold"],
                )
            return HoldStep(
                line, r.number(m["duration_s"].value, f"{path}.duration_s", DURATION), False, None
            )
        if "until" not in m:
            r.fail(params, f"{path}: needs duration_s or until", STEP_USAGE["hold"])
        r.choice(m["until"].value, f"{path}.until", ("settled",), "a hold condition")
        timeout = DEFAULT_HOLD_TIMEOUT_S
        if "timeout_s" in m:
            timeout = r.number(m["timeout_s"].value, f"{path}.timeout_s", DURATION)
        return HoldStep(line, None, True, timeout)

    def _move(self, params: yaml.Node, path: str, line: int) -> MoveStep:
        r = self.r
        m = r.mapping(
            params, path, ("to", "waypoints", "speed_mps"), required=("speed_mps",), what=STEP_USAGE["move"]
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
        speed = r.number(speed_node, f"{path}.speed_mps", Range(0.0, MAX_SPEED_MPS, low_open=True))
        u_max = self.context.u_max_xy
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
            params, path, ("altitude_m",), required=("altitude_m",), what=STEP_USAGE["altitude"]
        )
        return AltitudeStep(line, self.r.number(m["altitude_m"].value, f"{path}.altitude_m", ALTITUDE))


class FormationParser:
    """Reads a formation step: a named shape with its spacing, or custom slots (``slots`` in north, east or
    ``polar`` in distance, angle), each checked against the collision distance and the avoidance mode."""

    def __init__(self, reader: Reader, context: StepContext) -> None:
        self.r = reader
        self.context = context

    def parse(self, params: yaml.Node, path: str, line: int) -> FormationStep:
        from swarmctl.control import assignment as assignment_module

        r = self.r
        assignments = tuple(assignment_module.ASSIGNMENTS)
        keys = ("shape", "spacing_m", "heading_deg", "assignment", "slots", "polar")
        m = r.mapping(params, path, keys, what=STEP_USAGE["formation"])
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
            heading = r.number(m["heading_deg"].value, f"{path}.heading_deg", Range(-360.0, 360.0))
        # Planned transitions are collision-free by construction with the optimal assignment; the paper's
        # method keeps slot k with vehicle k.
        assignment = "optimal" if self.context.avoidance == "planned" else "fixed"
        if "assignment" in m:
            assignment = r.choice(m["assignment"].value, f"{path}.assignment", assignments, "an assignment")
        if "shape" in m:
            shape, spacing = self._named(params, m, path)
            return FormationStep(line, shape, spacing, heading, assignment, None)
        if "spacing_m" in m:
            r.fail(
                m["spacing_m"].key_node,
                f"{path}.spacing_m: spacing applies to named shapes only",
                "spacing_m with shape; slots and polar give the positions themselves",
            )
        offsets, smallest_gap = self._custom(m[given[0]].value, f"{path}.{given[0]}", given[0])
        return FormationStep(line, "custom", smallest_gap, heading, assignment, offsets)

    def _named(self, params: yaml.Node, m: dict[str, Entry], path: str) -> tuple[str, float]:
        """A named shape and its spacing, checked against the collision distance (and the shape's own limits)."""
        from swarmctl.control import formation as formation_module

        r = self.r
        vehicles, collision_distance_m = self.context.vehicles, self.context.collision_distance_m
        shape = r.choice(m["shape"].value, f"{path}.shape", tuple(formation_module.SHAPES), "a formation")
        spacing = DEFAULT_SPACING_M
        spacing_node = m["spacing_m"].value if "spacing_m" in m else params
        if "spacing_m" in m:
            spacing = r.number(
                spacing_node, f"{path}.spacing_m", Range(0.0, MAX_SPACING_M, low_open=True)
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
            self._check_planned_spacing(spacing_node, f"{path}.spacing_m", spacing)
        # The shape itself may refuse this many vehicles.
        r.build(
            lambda: formation_module.formation_offsets(shape, vehicles, spacing),
            m["shape"].value,
            f"{path}.shape",
            "a named formation of this many vehicles (or custom slots)",
        )
        return shape, spacing

    def _custom(
        self, slots_node: yaml.Node, path: str, key: str
    ) -> tuple[tuple[tuple[float, float], ...], float]:
        """Custom slots, one per vehicle, none within the collision distance of another; and the smallest gap."""
        r = self.r
        vehicles, collision_distance_m = self.context.vehicles, self.context.collision_distance_m
        noun = "[north, east]" if key == "slots" else "[l_d, phi_deg]"
        items = r.sequence(slots_node, path, f"a list of {vehicles} {noun} pairs, one per vehicle")
        if len(items) != vehicles:
            r.fail(
                slots_node,
                f"{path}: {len(items)} slots for {vehicles} vehicles",
                f"exactly {vehicles} slots, one per vehicle",
            )
        offsets: list[tuple[float, float]] = []
        for i, item in enumerate(items):
            item_path = f"{path}[{i}]"
            offsets.append(r.point(item, item_path) if key == "slots" else self._polar(item, item_path))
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
            self._check_planned_spacing(slots_node, path, smallest_gap)
        return tuple(offsets), smallest_gap

    def _polar(self, item: yaml.Node, item_path: str) -> tuple[float, float]:
        """A ``[l_d, phi_deg]`` slot as (north, east)."""
        r = self.r
        items_i = r.sequence(item, item_path, "[l_d, phi_deg]")
        if len(items_i) != 2:
            r.fail(item, f"{item_path}: expected 2 numbers, got {len(items_i)}", "[l_d, phi_deg]")
        distance = r.number(items_i[0], f"{item_path}[0]", Range(0.0, MAX_DISTANCE_M))
        angle = math.radians(r.number(items_i[1], f"{item_path}[1]", Range(-360.0, 360.0)))
        # Paper eq. 2: x = l_d cos(phi_d), y = l_d sin(phi_d), x north and y east.
        return (distance * math.cos(angle), distance * math.sin(angle))

    def _check_planned_spacing(self, node: yaml.Node, path: str, spacing_m: float) -> None:
        collision_distance_m = self.context.collision_distance_m
        if self.context.avoidance != "planned" or (
            why := planned_spacing_error(spacing_m, collision_distance_m)
        ) is None:
            return
        least = collision_distance_m + PLANNED_SPACING_MARGIN_M
        self.r.fail(
            node,
            f"{path}: {why}",
            f"slots at least {least:g} m apart (collision_distance_m + {PLANNED_SPACING_MARGIN_M:g}), "
            "or avoidance: paper",
        )
