"""The settings sections of a mission file (origin, repulsion, settle, wind, noise, spawn, timeouts), its
``safety:`` policy and geofence, and its ``faults:`` timeline: each read from its YAML node by a
:class:`~swarmctl.mission.reader.Reader`, which reports the first problem at its line."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import yaml

from swarmctl.control.dynamics import WindParams
from swarmctl.mission.model import (
    DEFAULT_CONNECT_TIMEOUT_S,
    DEFAULT_SETTLE_DWELL_S,
    DEFAULT_SETTLE_TOLERANCE_M,
    DEFAULT_SPAWN_SPACING_M,
    FAULT_KINDS,
    MAX_DISTANCE_M,
    MAX_DURATION_S,
    MAX_SPACING_M,
    MAX_SPEED_MPS,
    PX4_LAND_SPEED_MPS,
    PX4_TAKEOFF_SPEED_MPS,
    SPAWN_LAYOUTS,
    SPAWN_MARGIN_M,
    AltitudeStep,
    FaultSpec,
    FormationStep,
    GeoOrigin,
    MoveStep,
    Step,
    TakeoffStep,
    default_timeouts,
)
from swarmctl.mission.reader import ALTITUDE, DURATION, Range, Reader, line_of, shown, type_name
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
    import numpy as np

    from swarmctl.control.repulsion import RepulsionParams


class SettingsSections:
    """The sections that set up the flight: where (origin), how the swarm is modelled and flown (repulsion,
    settle, wind, noise, spawn) and how long each phase may take (timeouts)."""

    def __init__(self, reader: Reader) -> None:
        self.r = reader

    def number_or(self, node: yaml.Node | None, path: str, allowed: Range, default: float) -> float:
        return default if node is None else self.r.number(node, path, allowed)

    def origin(self, node: yaml.Node | None) -> GeoOrigin | None:
        if node is None:
            return None
        keys = ("lat", "lon", "alt")
        m = self.r.mapping(node, "origin", keys, keys, what="{lat: deg, lon: deg, alt: m AMSL}")
        return GeoOrigin(
            lat=self.r.number(m["lat"].value, "origin.lat", Range(-90.0, 90.0)),
            lon=self.r.number(m["lon"].value, "origin.lon", Range(-180.0, 180.0)),
            alt=self.r.number(m["alt"].value, "origin.alt", Range(-500.0, 9000.0)),
        )

    def repulsion(self, node: yaml.Node | None) -> RepulsionParams:
        from swarmctl.control.repulsion import RepulsionParams

        keys = ("enabled", "gain", "safe_distance_m", "max_speed_mps", "horizontal_only", "approach_filter")
        # Keys left out keep the parameter class's defaults.
        values: dict[str, Any] = {}
        if node is None:
            return self.r.build(lambda: RepulsionParams(**values), 1, "repulsion", "RepulsionParams")
        r = self.r
        m = r.mapping(
            node, "repulsion", keys, what="{enabled, gain, safe_distance_m, max_speed_mps, horizontal_only}"
        )
        for key, entry in m.items():
            path = f"repulsion.{key}"
            if key in ("enabled", "horizontal_only", "approach_filter"):
                values[key] = r.boolean(entry.value, path)
            elif key == "gain":
                values[key] = r.number(entry.value, path, Range(0.0, 100.0, low_open=True))
            elif key == "safe_distance_m":
                values[key] = r.number(entry.value, path, Range(0.0, MAX_SPACING_M, low_open=True))
            else:
                values[key] = r.optional_number(entry.value, path, Range(0.0, MAX_SPEED_MPS, low_open=True))
        return self.r.build(lambda: RepulsionParams(**values), node, "repulsion", "RepulsionParams")

    def settle(self, node: yaml.Node | None) -> tuple[float, float]:
        if node is None:
            return DEFAULT_SETTLE_TOLERANCE_M, DEFAULT_SETTLE_DWELL_S
        m = self.r.mapping(node, "settle", ("tolerance_m", "dwell_s"), what="{tolerance_m: m, dwell_s: s}")
        tolerance = DEFAULT_SETTLE_TOLERANCE_M
        dwell = DEFAULT_SETTLE_DWELL_S
        if "tolerance_m" in m:
            tolerance = self.r.number(
                m["tolerance_m"].value, "settle.tolerance_m", Range(0.0, 10.0, low_open=True)
            )
        if "dwell_s" in m:
            dwell = self.r.number(m["dwell_s"].value, "settle.dwell_s", Range(0.0, 60.0))
        return tolerance, dwell

    def wind(self, node: yaml.Node | None) -> WindParams:
        if node is None:
            return WindParams()
        keys = ("mean", "gust_std", "gust_tau_s")
        m = self.r.mapping(node, "wind", keys, what="{mean: [n, e, d], gust_std: m/s, gust_tau_s: s}")
        defaults = WindParams()
        mean = defaults.mean
        if "mean" in m:
            north, east, down = self.r.vector(
                m["mean"].value, "wind.mean", 3, "north, east, down", Range(-30.0, 30.0)
            )
            mean = (north, east, down)
        gust_std = defaults.gust_std
        if "gust_std" in m:
            gust_std = self.r.number(m["gust_std"].value, "wind.gust_std", Range(0.0, 10.0))
        gust_tau_s = defaults.gust_tau_s
        if "gust_tau_s" in m:
            gust_tau_s = self.r.number(
                m["gust_tau_s"].value, "wind.gust_tau_s", Range(0.0, 600.0, low_open=True)
            )
        return self.r.build(
            lambda: WindParams(mean=mean, gust_std=gust_std, gust_tau_s=gust_tau_s),
            node,
            "wind",
            "WindParams",
        )

    def noise(self, node: yaml.Node | None) -> tuple[float, float]:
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
            position = self.r.number(m["position_std_m"].value, "noise.position_std_m", Range(0.0, 10.0))
        if "estimator_drift_mps" in m:
            drift = self.r.number(m["estimator_drift_mps"].value, "noise.estimator_drift_mps", Range(0.0, 2.0))
        return position, drift

    def spawn(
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
                    spacing_node, "spawn.spacing_m", Range(0.0, MAX_SPACING_M, low_open=True)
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
            self.r.warn(
                spacing_node,
                f"spawn.spacing_m: {spacing:g} m leaves less "
                f"than {SPAWN_MARGIN_M:g} m above the collision distance; PX4 flies the takeoff on its own, "
                "before any formation control, and gusts push each vehicle its own way"
            )
        return layout, spacing

    def timeouts(self, node: yaml.Node | None, highest_m: float) -> tuple[float, float, float]:
        takeoff_s, land_s = default_timeouts(highest_m)
        values = {"connect_s": DEFAULT_CONNECT_TIMEOUT_S, "takeoff_s": takeoff_s, "land_s": land_s}
        if node is not None:
            m = self.r.mapping(
                node, "timeouts", tuple(values), what="{connect_s: s, takeoff_s: s, land_s: s}"
            )
            for key, entry in m.items():
                values[key] = self.r.number(entry.value, f"timeouts.{key}", DURATION)
                # A timeout shorter than PX4 needs at its own speed can only fail the flight.
                speed = {"takeoff_s": PX4_TAKEOFF_SPEED_MPS, "land_s": PX4_LAND_SPEED_MPS}.get(key)
                if speed is not None and values[key] < highest_m / speed:
                    verb = "climb to" if key == "takeoff_s" else "land from"
                    least = math.ceil(highest_m / speed * 100.0) / 100.0  # the limit itself, rounded up to 0.01 s
                    self.r.fail(
                        entry.value,
                        f"timeouts.{key}: {values[key]:g} s is too short to {verb} {highest_m:g} m at PX4's "
                        f"{speed:g} m/s",
                        f"at least {least:g} s, or leave it out (default here: "
                        f"{takeoff_s if key == 'takeoff_s' else land_s:g} s)",
                    )
        return values["connect_s"], values["takeoff_s"], values["land_s"]


class SafetySection:
    """``safety:``: the policy for lost vehicles, separation and refused commands, the geofence (checked against
    the steps), and the near-miss distance (resolved against the spacings the steps ask for)."""

    def __init__(self, reader: Reader) -> None:
        self.r = reader
        self._fence_node: yaml.Node | None = None

    def parse(self, node: yaml.Node | None) -> tuple[SafetyPolicy, yaml.Node | None]:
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
                self._fence_node = entry.value
            else:
                values[key] = r.number(entry.value, path, Range(0.0, 60.0, low_open=key == "stale_s"))
        return self.r.build(lambda: SafetyPolicy(**values), node, "safety", "SafetyPolicy"), near_miss_node

    def near_miss(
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
        near_miss_m = self.r.number(node, "safety.near_miss_m", Range(0.0, MAX_SPACING_M, low_open=True))
        if near_miss_m <= collision_distance_m:
            self.r.fail(
                node,
                f"safety.near_miss_m: {near_miss_m:g} m is not above the collision distance "
                f"({collision_distance_m:g} m)",
                f"a distance > collision_distance_m ({collision_distance_m:g} m) and <= {MAX_SPACING_M:g}",
            )
        if near_miss_m >= tightest:
            # Still safe to fly, only noisy: every pair held at that spacing is one long near miss.
            self.r.warn(
                node,
                f"safety.near_miss_m: {near_miss_m:g} m is not below "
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
                values[key] = r.number(entry.value, path, ALTITUDE)
            elif key == "radius_m":
                values[key] = r.number(entry.value, path, Range(0.0, MAX_DISTANCE_M, low_open=True))
            elif key == "return_speed_mps":  # sent to PX4 as it is: no faster than any other horizontal command
                values[key] = r.number(entry.value, path, Range(0.0, MAX_SPEED_MPS, low_open=True))
            else:
                values[key] = r.number(entry.value, path, Range(0.0, 60.0, low_open=True))
        if ("radius_m" in values) == ("polygon" in values):
            r.fail(node, "safety.geofence: give exactly one of radius_m or polygon", "{radius_m: m} or {polygon: ...}")
        return self.r.build(lambda: Geofence(**values), node, "safety.geofence", "Geofence")

    def check_fence(self, steps: Sequence[Step], fence: Geofence, spawn: np.ndarray | None = None) -> None:
        """A spawn outside the mission's own geofence, and steps that would fly the swarm out of it, contradict
        it: refused at the fence's line or the step's. ``spawn``: the vehicles' ground positions (N, 3)."""
        import numpy as np

        if spawn is not None and len(spawn) and self._fence_node is not None:
            above = spawn + np.array([0.0, 0.0, -min(fence.ceiling_m, 1.0)])  # the fence's floor is the ground
            outside = np.nonzero(~fence.inside(above))[0]
            if len(outside):
                k = int(outside[0])
                self.r.fail(
                    self._fence_node,
                    f"safety.geofence: {len(outside)} of the {len(spawn)} spawn points lie outside it (vehicle "
                    f"{k + 1} at [{spawn[k, 0] + 0.0:.1f}, {spawn[k, 1] + 0.0:.1f}] m from the origin); the fence would act "
                    "on them from the takeoff",
                    "a fence around every spawn point (see spawn: layout and spacing_m)",
                )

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
                        self.r.warn(
                            step.line,
                            f"{path}: the leader leaves the geofence at "
                            f"[{north:g}, {east:g}]; the fence will hold the vehicles back"
                        )
                        break



class FaultsSection:
    """``faults:``: the failures to inject into simulated vehicles, at their times."""

    def __init__(self, reader: Reader) -> None:
        self.r = reader

    def parse(self, node: yaml.Node | None, vehicles: int) -> tuple[FaultSpec, ...]:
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
            at_s = r.number(m["at_s"].value, f"{path}.at_s", Range(0.0, MAX_DURATION_S))
            vnode = m["vehicle"].value
            raw = r.scalar(vnode, f"{path}.vehicle")
            names = [f"uav{k + 1}" for k in range(vehicles)]
            allowed = f"a vehicle name uav1..uav{vehicles} or its number 1..{vehicles}"
            if isinstance(raw, str) and raw in names:
                vehicle = names.index(raw)
            elif isinstance(raw, bool) or not isinstance(raw, (str, int)):
                r.fail(vnode, f"{path}.vehicle: expected a vehicle, got {type_name(vnode, raw)}", allowed)
            elif isinstance(raw, str) or not 1 <= raw <= vehicles:
                r.fail(vnode, f"{path}.vehicle: {shown(raw)} is not a vehicle of this mission "
                       f"({vehicles} vehicle{'s' if vehicles != 1 else ''})", allowed)
            else:
                vehicle = raw - 1
            kind = r.choice(m["kind"].value, f"{path}.kind", FAULT_KINDS, "a fault")
            duration = r.number(m["duration_s"].value, f"{path}.duration_s", DURATION) if "duration_s" in m else None
            command = times = velocity = None
            if kind in ("refuse", "no_answer"):
                if "command" not in m:
                    r.fail(item, f"{path}: a {kind} fault needs a command", ", ".join(COMMANDS))
                command = r.choice(m["command"].value, f"{path}.command", COMMANDS, "a command")
                if "times" in m:
                    times = r.integer(m["times"].value, f"{path}.times", Range(1, 1000))
            else:
                for key in ("command", "times"):
                    if key in m:
                        r.fail(m[key].key_node, f"{path}.{key}: only a refuse or no_answer fault takes {key}",
                               "kind: refuse or no_answer")
            if kind == "gust":
                north, east, down = (3.0, 0.0, 0.0) if "velocity" not in m else r.vector(
                    m["velocity"].value, f"{path}.velocity", 3, "north, east, down", Range(-30.0, 30.0)
                )
                velocity = (north, east, down)
            elif "velocity" in m:
                r.fail(m["velocity"].key_node, f"{path}.velocity: only a gust fault takes a velocity", "kind: gust")
            faults.append(FaultSpec(line_of(item), at_s, vehicle, kind, duration, command, times, velocity))
        return tuple(faults)
