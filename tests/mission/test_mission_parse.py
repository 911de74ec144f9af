"""Mission parsing: the shipped missions, defaults, every step form, line numbers, and robustness to any input."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmctl.control.dynamics import WindParams
from swarmctl.errors import MissionError
from swarmctl.mission import (
    AltitudeStep,
    FormationStep,
    GeoOrigin,
    HoldStep,
    LandStep,
    Mission,
    MoveStep,
    TakeoffStep,
    load_mission,
    parse_mission,
    validate_command,
)

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
SHIPPED = sorted(MISSIONS.glob("*.yaml"))
PAPER_SHAPES = {"row", "column", "triangle", "wedge"}

MINIMAL = """\
name: minimal
vehicles: 4
steps:
  - takeoff
  - land
"""


def parse(body: str, vehicles_available: int | None = None) -> Mission:
    return parse_mission(body, source="m.yaml", vehicles_available=vehicles_available)


def error_of(body: str, vehicles_available: int | None = None) -> str:
    with pytest.raises(MissionError) as caught:
        parse(body, vehicles_available)
    return str(caught.value)


def with_steps(*steps: str, header: str = "name: t\nvehicles: 4\n") -> str:
    return header + "steps:\n" + "".join(f"  - {s}\n" for s in steps)


# ---------------------------------------------------------------------------------------------- shipped missions


def test_the_paper_experiments_and_the_tour_are_shipped() -> None:
    names = {p.stem for p in SHIPPED}
    assert {
        "fig09-row-keeping",
        "fig10-triangle-to-wedge",
        "fig11-wedge-to-column",
        "fig12-wedge-to-column-repulsion",
        "tour",
        "wind-gusts",
    } <= names


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_mission_parses_and_has_the_standard_shape(path: Path) -> None:
    mission = load_mission(path, vehicles_available=4)
    assert mission.name == path.stem
    assert mission.source == str(path)
    assert mission.vehicles == 4
    kinds = [step.kind for step in mission.steps]
    assert kinds[0] == "takeoff" and kinds[-1] == "land"
    assert kinds[1] == "formation"
    # Every formation step is followed at once by a hold until settled (with a timeout).
    for index, step in enumerate(mission.steps):
        if isinstance(step, FormationStep):
            following = mission.steps[index + 1]
            assert isinstance(following, HoldStep) and following.until_settled and following.timeout_s > 0
            assert 2.0 <= step.spacing_m <= 3.0
    # Lines point into the file: the step's line holds the step's name.
    lines = path.read_text().splitlines()
    for step in mission.steps:
        assert step.kind in lines[step.line - 1]


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_validate_command_accepts_shipped_missions(path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert validate_command(str(path)) == 0
    out, err = capsys.readouterr()
    mission = load_mission(path)
    assert out == f"{path}: ok ({mission.name}, 4 vehicles, {len(mission.steps)} steps)\n"
    assert err == ""


def formations(mission: Mission) -> list[FormationStep]:
    return [s for s in mission.steps if isinstance(s, FormationStep)]


def test_fig09_keeps_a_row_around_a_fixed_leader() -> None:
    mission = load_mission(MISSIONS / "fig09-row-keeping.yaml")
    assert [f.shape for f in formations(mission)] == ["row"]
    assert mission.leader == (0.0, 0.0)
    assert not any(isinstance(s, MoveStep) for s in mission.steps)


@pytest.mark.parametrize(
    ("stem", "shapes", "repulsion"),
    [
        ("fig10-triangle-to-wedge", ["triangle", "wedge"], False),
        ("fig11-wedge-to-column", ["wedge", "column"], False),
        ("fig12-wedge-to-column-repulsion", ["wedge", "column"], True),
    ],
)
def test_transformation_missions_match_the_paper(stem: str, shapes: list[str], repulsion: bool) -> None:
    mission = load_mission(MISSIONS / f"{stem}.yaml")
    assert [f.shape for f in formations(mission)] == shapes
    assert all(f.assignment == "fixed" for f in formations(mission))
    assert mission.avoidance == "paper"  # the paper's method exactly, pinned by the mission
    assert mission.expect_collisions is (stem == "fig11-wedge-to-column")
    assert mission.repulsion.enabled is repulsion
    assert mission.leader == (0.0, 0.0)
    assert not any(isinstance(s, MoveStep) for s in mission.steps)


def test_fig11_and_fig12_differ_only_in_repulsion_and_timing() -> None:
    fig11 = load_mission(MISSIONS / "fig11-wedge-to-column.yaml")
    fig12 = load_mission(MISSIONS / "fig12-wedge-to-column-repulsion.yaml")

    def geometry(f: FormationStep) -> tuple[str, float, float, str]:
        return (f.shape, f.spacing_m, f.heading_deg, f.assignment)

    assert [geometry(f) for f in formations(fig11)] == [geometry(f) for f in formations(fig12)]
    # Repulsion acts before two vehicles get within the collision distance, and not between settled slots.
    assert fig12.collision_distance_m < fig12.repulsion.safe_distance_m < formations(fig12)[0].spacing_m
    assert fig12.repulsion.gain > 0


def test_tour_flies_all_four_formations_with_a_moving_leader() -> None:
    mission = load_mission(MISSIONS / "tour.yaml")
    assert {f.shape for f in formations(mission)} == PAPER_SHAPES
    assert all(f.assignment == "optimal" for f in formations(mission))
    assert mission.repulsion.enabled
    moves = [s for s in mission.steps if isinstance(s, MoveStep)]
    assert len(moves) >= 3
    assert moves[-1].waypoints[-1] == mission.leader  # back home before landing


def test_wind_gusts_flies_in_1_mps_wind_with_gusts() -> None:
    mission = load_mission(MISSIONS / "wind-gusts.yaml")
    assert math.hypot(*mission.wind.mean[:2]) == pytest.approx(1.0)
    assert mission.wind.gust_std > 0
    assert [f.shape for f in formations(mission)] == ["row"]


# ---------------------------------------------------------------------------------------------- defaults, values


def test_minimal_mission_gets_every_default() -> None:
    from swarmctl.control import law
    from swarmctl.control.repulsion import RepulsionParams

    mission = parse(MINIMAL)
    assert mission.name == "minimal" and mission.description == "" and mission.source == "m.yaml"
    assert mission.rate_hz == 20.0 and mission.period_s == pytest.approx(0.05)
    assert mission.altitude_m == 5.0
    assert mission.origin is None
    assert mission.leader == (0.0, 0.0)
    assert mission.controller_kind == "adrc"
    assert mission.controller_params == law.default_params("adrc")
    assert isinstance(mission.repulsion, RepulsionParams)
    assert mission.collision_distance_m == 1.0
    assert (mission.settle_tolerance_m, mission.settle_dwell_s) == (0.3, 1.0)
    assert mission.wind == WindParams()
    assert mission.position_noise_std_m == 0.0
    assert (mission.spawn_layout, mission.spawn_spacing_m) == ("grid", 3.0)
    assert mission.seed == 0
    assert (mission.connect_timeout_s, mission.takeoff_timeout_s, mission.land_timeout_s) == (
        30.0,
        60.0,
        90.0,
    )
    assert mission.steps == (TakeoffStep(line=4, altitude_m=5.0), LandStep(line=5))


def test_every_section_is_read() -> None:
    mission = parse(
        "name: '  full  '\n"
        "description: a test\n"
        "vehicles: 3\n"
        "rate_hz: 25\n"
        "altitude_m: 7.5\n"
        "origin: {lat: 47.397742, lon: 8.545594, alt: 488.0}\n"
        "leader: [1, -2]\n"
        "repulsion: {enabled: false, gain: 0.5, safe_distance_m: 1.8, max_speed_mps: null, horizontal_only: false}\n"
        "collision_distance_m: 0.8\n"
        "settle: {tolerance_m: 0.2, dwell_s: 2}\n"
        "wind: {mean: [1.0, -0.5, 0.1], gust_std: 0.4, gust_tau_s: 3}\n"
        "noise: {position_std_m: 0.05}\n"
        "spawn: {layout: column, spacing_m: 2.5}\n"
        "seed: 123\n"
        "timeouts: {connect_s: 1e2, takeoff_s: 45, land_s: 120}\n"
        "steps: [takeoff, land]\n"
    )
    assert mission.name == "full" and mission.description == "a test" and mission.vehicles == 3
    assert mission.rate_hz == 25.0 and mission.altitude_m == 7.5
    assert mission.origin == GeoOrigin(lat=47.397742, lon=8.545594, alt=488.0)
    assert mission.leader == (1.0, -2.0)
    r = mission.repulsion
    assert (r.enabled, r.gain, r.safe_distance_m, r.max_speed_mps, r.horizontal_only) == (
        False,
        0.5,
        1.8,
        None,
        False,
    )
    assert mission.collision_distance_m == 0.8
    assert (mission.settle_tolerance_m, mission.settle_dwell_s) == (0.2, 2.0)
    assert mission.wind == WindParams(mean=(1.0, -0.5, 0.1), gust_std=0.4, gust_tau_s=3.0)
    assert mission.position_noise_std_m == 0.05
    assert (mission.spawn_layout, mission.spawn_spacing_m) == ("column", 2.5)
    assert mission.seed == 123
    # 1e2 (no dot) is a string to YAML 1.1; the format reads it as the number a user means.
    assert (mission.connect_timeout_s, mission.takeoff_timeout_s, mission.land_timeout_s) == (
        100.0,
        45.0,
        120.0,
    )


def test_repulsion_keys_left_out_keep_their_defaults() -> None:
    default = parse(MINIMAL).repulsion
    mission = parse(MINIMAL.replace("steps:", "repulsion: {gain: 2.5}\nsteps:"))
    assert mission.repulsion == dataclasses.replace(default, gain=2.5)


def test_controller_overrides_go_through_the_params_dataclass() -> None:
    from swarmctl.control import law

    mission = parse(MINIMAL.replace("steps:", "controller: {kind: adrc, m: 2.0, w0: [10, 10, 5]}\nsteps:"))
    expected = dataclasses.replace(law.default_params("adrc"), m=2.0, w0=(10.0, 10.0, 5.0))
    assert mission.controller_params == expected


@pytest.mark.parametrize("kind", ["p", "pid"])
def test_baseline_controllers(kind: str) -> None:
    from swarmctl.control import law

    mission = parse(MINIMAL.replace("steps:", f"controller: {{kind: {kind}, kp: 0.7}}\nsteps:"))
    assert mission.controller_kind == kind
    assert mission.controller_params == dataclasses.replace(law.default_params(kind), kp=0.7)


def test_controller_value_refused_by_the_params_class_is_reported_at_its_line() -> None:
    message = error_of("name: t\nvehicles: 4\ncontroller:\n  kind: adrc\n  m: -1\nsteps: [takeoff, land]\n")
    assert message.startswith("m.yaml:5: controller.m: ")


def test_mission_is_frozen() -> None:
    mission = parse(MINIMAL)
    with pytest.raises(dataclasses.FrozenInstanceError):
        mission.vehicles = 5  # type: ignore[misc]


def test_near_miss_distance_defaults_to_half_a_metre_beyond_the_collision_distance() -> None:
    assert parse(MINIMAL).near_miss_m == 1.5  # 1 m + 0.5 m: the spawn spacing (3 m) leaves room for it
    shipped = {p.stem: load_mission(p).near_miss_m for p in SHIPPED}
    assert shipped["fig11-wedge-to-column"] == 1.5  # 2.5 m formations: halfway would be 1.75 m
    loose = parse("name: t\nvehicles: 4\ncollision_distance_m: 2.0\nspawn: {spacing_m: 10}\n"
                  "steps: [takeoff, {formation: {shape: row, spacing_m: 8}}, land]\n")
    assert loose.near_miss_m == 2.5


@pytest.mark.parametrize(
    "header, formation, expected",
    [
        ("", "{shape: row, spacing_m: 1.4}", 1.2),  # halfway between 1 m and the row's 1.4 m
        ("spawn: {spacing_m: 1.6}\n", "{shape: wedge, spacing_m: 3}", 1.3),  # the spawn is the tightest
        ("", "{slots: [[0, 0], [0, 1.2], [0, 4], [0, 8]]}", 1.1),  # custom slots: their closest pair
        ("", "{polar: [[0, 0], [1.6, 0], [5, 90], [5, -90]]}", 1.3),
        ("collision_distance_m: 0.5\n", "{shape: row, spacing_m: 0.9}", 0.7),
    ],
)
def test_near_miss_distance_stays_below_the_tightest_spacing_the_mission_asks_for(
    header: str, formation: str, expected: float
) -> None:
    # Formations this tight are the paper's method's only: avoidance planned refuses them (the next test).
    mission = parse("name: t\nvehicles: 4\navoidance: paper\n" + header + "steps:\n  - takeoff\n"
                    f"  - formation: {{shape: row, spacing_m: 3}}\n  - formation: {formation}\n  - land\n")
    assert mission.near_miss_m == pytest.approx(expected)
    assert mission.near_miss_m > mission.collision_distance_m


@pytest.mark.parametrize(
    "header, formation, where",
    [
        ("", "{shape: row, spacing_m: 1.4}", "steps[2].formation.spacing_m: closest slots 1.4 m apart"),
        ("", "{slots: [[0, 0], [0, 1.2], [0, 4], [0, 8]]}", "steps[2].formation.slots: closest slots 1.2 m"),
        ("", "{polar: [[0, 0], [1.49, 0], [5, 90], [5, -90]]}", "steps[2].formation.polar: closest slots 1.49 m"),
        ("collision_distance_m: 2\n", "{shape: grid, spacing_m: 2.4}", "within 0.5 m of the collision distance (2 m)"),
    ],
)
def test_planned_avoidance_refuses_slots_within_half_a_metre_of_the_collision_distance(
    header: str, formation: str, where: str
) -> None:
    text = ("name: t\nvehicles: 4\n" + header + "spawn: {spacing_m: 4}\nsteps:\n  - takeoff\n"
            f"  - formation: {{shape: row, spacing_m: 3}}\n  - formation: {formation}\n  - land\n")
    with pytest.raises(MissionError) as caught:
        parse(text)
    message = str(caught.value)
    assert where in message and "\n" not in message
    assert message.startswith(f"m.yaml:{7 + header.count(chr(10))}: ") and "or avoidance: paper" in message
    # the same formation flies under the paper's method, and at the margin itself under planned
    assert parse(text.replace("vehicles: 4\n", "vehicles: 4\navoidance: paper\n")).avoidance == "paper"
    edge = parse("name: t\nvehicles: 4\nsteps: [takeoff, {formation: {shape: row, spacing_m: 1.5}}, land]\n")
    assert edge.avoidance == "planned" and edge.steps[1].spacing_m == 1.5


def test_one_vehicle_has_no_pair_to_space() -> None:
    mission = parse("name: t\nvehicles: 1\nsteps: [takeoff, {formation: {slots: [[0, 0]]}}, land]\n")
    assert mission.near_miss_m == 1.5


def test_an_explicit_near_miss_distance_is_kept() -> None:
    mission = parse("name: t\nvehicles: 4\nsafety: {near_miss_m: 2.2, on_separation: hold}\n"
                    "steps: [takeoff, {formation: {shape: row, spacing_m: 2.5}}, land]\n")
    assert mission.near_miss_m == 2.2 and mission.safety.on_separation == "hold" and mission.warnings == ()
    # at or above the tightest spacing: still flown, but every pair in its slots is a near miss, and it says so
    wide = parse("name: t\nvehicles: 4\nsafety:\n  near_miss_m: 2.5\n"
                 "steps: [takeoff, {formation: {shape: row, spacing_m: 2.5}}, land]\n")
    assert wide.near_miss_m == 2.5
    assert wide.warnings == (
        ("m.yaml:4: warning: safety.near_miss_m: 2.5 m is not below the smallest spacing the mission asks for "
         "(2.5 m): vehicles held in their slots count as near misses"),
    )


@pytest.mark.parametrize(
    "value, message",
    [
        ("1.0", ("m.yaml:5: safety.near_miss_m: 1 m is not above the collision distance (1 m); allowed: a distance "
                 "> collision_distance_m (1 m) and <= 100")),
        ("0.5", "m.yaml:5: safety.near_miss_m: 0.5 m is not above the collision distance (1 m); allowed:"),
        ("-1", "m.yaml:5: safety.near_miss_m: -1 is out of range; allowed:"),
        ("near", "m.yaml:5: safety.near_miss_m: expected a number, got the string 'near'; allowed:"),
    ],
)
def test_a_near_miss_distance_not_above_the_collision_distance_is_refused_at_its_line(value: str, message: str) -> None:
    error = error_of(f"name: t\nvehicles: 4\ncollision_distance_m: 1.0\nsafety:\n  near_miss_m: {value}\n"
                     "steps: [takeoff, land]\n")
    assert error.startswith(message) and "\n" not in error


# ---------------------------------------------------------------------------------------------- steps


def test_every_step_form_with_lines_and_descriptions() -> None:
    mission = parse(
        with_steps(
            "takeoff: {altitude_m: 8}",  # line 4
            "formation: {shape: wedge, spacing_m: 2.5, heading_deg: 45, assignment: optimal}",
            "hold: {until: settled}",
            "hold: {duration_s: 5}",
            "move: {to: [10, 0], speed_mps: 1.5}",
            "move: {waypoints: [[10, 10], [0, 10]], speed_mps: 2}",
            "altitude: {altitude_m: 9}",
            "hold: {until: settled, timeout_s: 12}",
            "land:",
        )
    )
    assert mission.steps == (
        TakeoffStep(4, 8.0),
        FormationStep(5, "wedge", 2.5, 45.0, "optimal", None),
        HoldStep(6, None, True, 60.0),
        HoldStep(7, 5.0, False, None),
        MoveStep(8, ((10.0, 0.0),), 1.5),
        MoveStep(9, ((10.0, 10.0), (0.0, 10.0)), 2.0),
        AltitudeStep(10, 9.0),
        HoldStep(11, None, True, 12.0),
        LandStep(12),
    )
    assert [s.kind for s in mission.steps] == [
        "takeoff",
        "formation",
        "hold",
        "hold",
        "move",
        "move",
        "altitude",
        "hold",
        "land",
    ]
    assert [s.describe() for s in mission.steps] == [
        "takeoff to 8 m",
        "wedge formation, spacing 2.5 m, heading 45 deg, optimal assignment",
        "hold until settled (timeout 60 s)",
        "hold 5 s",
        "move leader to (10, 0) at 1.5 m/s",
        "move leader along 2 waypoints to (0, 10) at 2 m/s",
        "altitude 9 m",
        "hold until settled (timeout 12 s)",
        "land",
    ]


def test_named_formation_defaults() -> None:
    # Planned avoidance (the default) plans each change with the optimal assignment; the paper keeps slot k
    # with vehicle k.
    step = parse(with_steps("takeoff", "formation: {shape: circle}", "land")).steps[1]
    assert step == FormationStep(5, "circle", 3.0, 0.0, "optimal", None)
    paper = parse(with_steps("takeoff", "formation: {shape: circle}", "land", header="name: t\nvehicles: 4\navoidance: paper\n"))
    assert paper.avoidance == "paper"
    assert paper.steps[1] == FormationStep(6, "circle", 3.0, 0.0, "fixed", None)


def test_avoidance_and_expected_collisions_are_read_and_checked() -> None:
    mission = parse(with_steps("takeoff", "land", header="name: t\nvehicles: 2\nexpect_collisions: true\n"))
    assert (mission.avoidance, mission.expect_collisions) == ("planned", True)
    with pytest.raises(MissionError, match=r"m.yaml:3: avoidance: 'paperr' is not an avoidance mode .*allowed: planned, paper"):
        parse(with_steps("takeoff", "land", header="name: t\nvehicles: 2\navoidance: paperr\n"))
    with pytest.raises(MissionError, match=r"m.yaml:3: expect_collisions"):
        parse(with_steps("takeoff", "land", header="name: t\nvehicles: 2\nexpect_collisions: 3\n"))


def test_polar_slots_follow_eq_2() -> None:
    step = parse(
        with_steps("takeoff", "formation: {polar: [[3, 0], [3, 90], [3, 180], [2, -90]]}", "land")
    ).steps[1]
    assert isinstance(step, FormationStep) and step.shape == "custom" and step.offsets is not None
    expected = [(3.0, 0.0), (0.0, 3.0), (-3.0, 0.0), (0.0, -2.0)]
    for (north, east), (want_n, want_e) in zip(step.offsets, expected):
        assert north == pytest.approx(want_n, abs=1e-12) and east == pytest.approx(want_e, abs=1e-12)
    # The closest pair: (0, 3) and (3, 0) or (-3, 0), 3 * sqrt(2) apart; (0, -2) to (±3, 0) is sqrt(13).
    assert step.spacing_m == pytest.approx(math.sqrt(13.0))
    assert step.describe() == "custom formation of 4 slots, heading 0 deg, optimal assignment"


def test_cartesian_slots_are_kept_as_given() -> None:
    step = parse(
        with_steps(
            "takeoff", "formation: {slots: [[3, 0], [0, 3], [-3, 0], [0, -3]], heading_deg: 90}", "land"
        )
    ).steps[1]
    assert step == FormationStep(
        5,
        "custom",
        pytest.approx(3 * math.sqrt(2)),
        90.0,
        "optimal",  # the default under planned avoidance
        ((3.0, 0.0), (0.0, 3.0), (-3.0, 0.0), (0.0, -3.0)),
    )


def test_a_mission_may_end_with_a_hold() -> None:
    mission = parse(with_steps("takeoff", "formation: {shape: row}", "hold: {duration_s: 3}"))
    assert mission.steps[-1] == HoldStep(6, 3.0, False, None)


def test_hold_duration_without_a_formation_is_allowed_after_takeoff() -> None:
    assert parse(with_steps("takeoff", "hold: {duration_s: 2}", "land")).steps[1].kind == "hold"


@pytest.mark.parametrize(
    ("typo", "meant"),
    [("wege", "wedge"), ("colum", "column"), ("triangel", "triangle"), ("rows", "row"), ("circel", "circle")],
)
def test_shape_typos_get_a_suggestion(typo: str, meant: str) -> None:
    message = error_of(with_steps("takeoff", f"formation: {{shape: {typo}}}", "land"))
    assert message.startswith("m.yaml:5: steps[1].formation.shape: ")
    assert f"did you mean '{meant}'?" in message
    assert message.endswith("allowed: row, column, triangle, wedge, circle, grid")


# ---------------------------------------------------------------------------------------------- connections, files


def test_vehicles_against_connections() -> None:
    assert parse(MINIMAL, vehicles_available=4).vehicles == 4
    assert parse(MINIMAL, vehicles_available=6).vehicles == 4
    message = error_of(MINIMAL, vehicles_available=3)
    assert (
        message.startswith("m.yaml:2: vehicles: ") and "needs 4 vehicles" in message and "only 3" in message
    )


def test_unreadable_file_is_one_line(tmp_path: Path) -> None:
    missing = tmp_path / "nope.yaml"
    with pytest.raises(MissionError) as caught:
        load_mission(missing)
    message = str(caught.value)
    assert message.startswith(f"{missing}: cannot read mission file") and "\n" not in message


def test_validate_command_on_a_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert validate_command(str(tmp_path / "nope.yaml")) == 2
    assert capsys.readouterr().err.count("\n") == 1


# ---------------------------------------------------------------------------------------------- any input

VALID = """\
name: fuzz
vehicles: 4
rate_hz: 20
altitude_m: 5.0
leader: [0.0, 0.0]
repulsion: {enabled: true, gain: 1.0, safe_distance_m: 2.0}
settle: {tolerance_m: 0.3, dwell_s: 1.0}
wind: {mean: [1.0, 0.0, 0.0], gust_std: 0.2, gust_tau_s: 2.0}
steps:
  - takeoff
  - formation: {shape: wedge, spacing_m: 3.0, heading_deg: 0, assignment: fixed}
  - hold: {until: settled, timeout_s: 30}
  - formation: {slots: [[3, 0], [0, 3], [-3, 0], [0, -3]]}
  - move: {waypoints: [[10, 0], [10, 10]], speed_mps: 1.0}
  - hold: {duration_s: 5}
  - land
"""
TOKEN = r"[A-Za-z_0-9.\-]+"
REPLACEMENTS = st.one_of(
    st.sampled_from(
        [
            "",
            "-1",
            "0",
            "1e9",
            ".nan",
            "null",
            "true",
            "[]",
            "{}",
            "[1, 2]",
            "'x'",
            ":",
            "- a",
            "{a: 1}",
            "!!python/none ''",
            "&a 1",
            "*a",
            "\t",
            "'",
            "[",
            "{shape: row}",
            "2.5",
        ]
    ),
    st.text(alphabet=st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=6),
)


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_any_mutation_gives_a_mission_or_one_line_error(data: st.DataObject) -> None:
    import re

    tokens = list(re.finditer(TOKEN, VALID))
    text = VALID
    for _ in range(data.draw(st.integers(1, 3))):
        tokens = list(re.finditer(TOKEN, text)) or tokens
        match = data.draw(st.sampled_from(tokens))
        text = text[: match.start()] + data.draw(REPLACEMENTS) + text[match.end() :]
    try:
        parse_mission(text, source="fuzz.yaml")
    except MissionError as exc:
        message = str(exc)
        assert "\n" not in message and "\r" not in message
        found = re.match(r"fuzz\.yaml:(\d+): .+; allowed: .+", message)
        assert found, message
        # Lines as YAML counts them: \r, \x85, \u2028 and \u2029 break lines too.
        lines = len(re.split("\r\n|[\r\n\x85\u2028\u2029]", text))
        assert 1 <= int(found[1]) <= lines + 1


def test_a_no_answer_fault_names_its_command_and_how_many_times() -> None:
    mission = parse_mission(MINIMAL + "faults: [{at_s: 5, vehicle: uav2, kind: no_answer, command: land, times: 3}]\n")
    (fault,) = mission.faults
    assert (fault.kind, fault.vehicle, fault.command, fault.times) == ("no_answer", 1, "land", 3)
    assert fault.describe() == "no_answer land x3 on vehicle 2 at 5 s"


def test_a_spawn_close_to_the_collision_distance_is_flown_with_a_warning() -> None:
    mission = parse(with_steps("takeoff", "land", header="name: t\nvehicles: 4\nspawn: {layout: grid, spacing_m: 1.5}\n"))
    assert mission.spawn_spacing_m == 1.5
    assert len(mission.warnings) == 1
    assert mission.warnings[0].startswith("m.yaml:3: warning: spawn.spacing_m: 1.5 m leaves less than 1 m above")
    roomy = parse(with_steps("takeoff", "land", header="name: t\nvehicles: 4\nspawn: {layout: grid, spacing_m: 2.0}\n"))
    assert roomy.warnings == ()


@pytest.mark.parametrize(("line", "expected"), [("", 0.0), ("yaw: heading\n", None), ("yaw: -90\n", -90.0), ("yaw: 45.5\n", 45.5)])
def test_yaw_is_north_by_default_a_number_of_degrees_or_the_formation_heading(line: str, expected: float | None) -> None:
    mission = parse(f"name: t\nvehicles: 2\n{line}steps:\n  - takeoff\n  - formation: {{shape: row}}\n  - land\n")
    assert mission.yaw_deg == expected
