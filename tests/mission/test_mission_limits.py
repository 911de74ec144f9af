"""Bounds of what a mission file may ask: its size, nesting, kind of file, parameter ranges, and limits that must
agree with each other (move speed against the command limit, timeouts against altitude)."""

from __future__ import annotations

import dataclasses
import os
import threading
from pathlib import Path

import pytest

from swarmctl.control import law
from swarmctl.errors import MissionError
from swarmctl.mission import (
    CONTROLLER_BOUNDS,
    MAX_ALTITUDE_M,
    MAX_FILE_BYTES,
    PX4_LAND_SPEED_MPS,
    PX4_TAKEOFF_SPEED_MPS,
    load_mission,
    parse_mission,
)

SMALL = "name: limits\nvehicles: 2\nsteps:\n  - takeoff\n  - land\n"


def test_a_fifo_is_refused_without_waiting_for_a_writer(tmp_path: Path) -> None:
    fifo = tmp_path / "mission.yaml"
    os.mkfifo(fifo)
    result: list[BaseException | None] = []

    def load() -> None:
        try:
            load_mission(fifo)
        except BaseException as exc:  # noqa: BLE001 - handed to the test thread
            result.append(exc)
        else:
            result.append(None)

    worker = threading.Thread(target=load, daemon=True)
    worker.start()
    worker.join(30.0)
    if worker.is_alive():  # unblock the reader so the thread ends, then fail
        with open(fifo, "w"):
            pass
        pytest.fail("loading a FIFO blocked")
    assert isinstance(result[0], MissionError)
    assert str(result[0]) == (
        f"{fifo}: cannot read mission file (it is a FIFO, not a regular file); allowed: a readable YAML file"
    )


@pytest.mark.parametrize("path", ["/dev/zero", "/dev/null"])
def test_devices_are_refused(path: str) -> None:
    with pytest.raises(MissionError, match="not a regular file"):
        load_mission(path)


def test_an_oversized_file_is_refused_before_it_is_parsed(tmp_path: Path) -> None:
    big = tmp_path / "big.yaml"
    big.write_text(SMALL + "# " + "x" * MAX_FILE_BYTES + "\n")
    with pytest.raises(MissionError) as caught:
        load_mission(big)
    assert str(caught.value).startswith(f"{big}: the mission file is larger than 512 KiB; allowed: ")
    with pytest.raises(MissionError, match="longer than 512 KiB"):
        parse_mission(SMALL + "#" + "x" * MAX_FILE_BYTES)


def test_deep_nesting_is_one_line_not_a_recursion_error() -> None:
    text = "name: x\nvehicles: 2\nsteps: " + "[" * 5000 + "]" * 5000 + "\n"
    with pytest.raises(MissionError) as caught:
        parse_mission(text, source="deep.yaml")
    assert str(caught.value).startswith("deep.yaml:3: the YAML is nested more than 32 levels deep")


@pytest.mark.parametrize("kind", law.CONTROLLER_KINDS)
def test_every_numeric_controller_parameter_has_a_physical_range(kind: str) -> None:
    defaults = law.default_params(kind)
    for field in dataclasses.fields(defaults):
        value = getattr(defaults, field.name)
        if isinstance(value, bool) or not isinstance(value, (int, float, tuple)):
            continue
        assert field.name in CONTROLLER_BOUNDS, f"{type(defaults).__name__}.{field.name} has no bound"
        bounds = CONTROLLER_BOUNDS[field.name]
        assert bounds.high < float("inf")
        for v in value if isinstance(value, tuple) else (value,):
            assert bounds.contains(v), f"the default {field.name} = {v} is outside its own range"


@pytest.mark.parametrize(
    "kind, key, value",
    [("adrc", "r", "1e300"), ("adrc", "m", "1e300"), ("adrc", "w0", "1e6"), ("adrc", "b", "1e-9"),
     ("adrc", "u_max_z", "50"), ("pid", "ki", "1e300"), ("pid", "kd", "1e300"), ("p", "kp", "1e300"),
     ("p", "u_max_xy", "1e9")],
)
def test_controller_parameters_out_of_their_range_are_refused_at_their_line(kind: str, key: str, value: str) -> None:
    text = f"name: x\nvehicles: 2\ncontroller:\n  kind: {kind}\n  {key}: {value}\nsteps: [takeoff, land]\n"
    with pytest.raises(MissionError) as caught:
        parse_mission(text, source="m.yaml")
    assert str(caught.value).startswith(f"m.yaml:5: controller.{key}: "), caught.value
    assert "out of range; allowed: a number" in str(caught.value)


def test_default_timeouts_follow_the_altitude() -> None:
    low = parse_mission(SMALL)
    assert (low.takeoff_timeout_s, low.land_timeout_s) == (60.0, 90.0)
    high = parse_mission(SMALL.replace("- takeoff", f"- takeoff: {{altitude_m: {MAX_ALTITUDE_M:g}}}"))
    assert high.takeoff_timeout_s >= 2 * MAX_ALTITUDE_M / PX4_TAKEOFF_SPEED_MPS
    assert high.land_timeout_s >= 1.5 * MAX_ALTITUDE_M / PX4_LAND_SPEED_MPS
    # An altitude step later in the mission counts too.
    text = ("name: x\nvehicles: 2\nsteps:\n  - takeoff\n  - formation: {shape: row}\n"
            "  - altitude: {altitude_m: 100}\n  - land\n")
    assert parse_mission(text).land_timeout_s >= 1.5 * 100 / PX4_LAND_SPEED_MPS


def test_a_move_slower_than_the_command_limit_is_accepted_and_a_raised_limit_allows_faster() -> None:
    text = ("name: x\nvehicles: 2\ncontroller: {u_max_xy: 8}\nsteps:\n  - takeoff\n  - formation: {shape: row}\n"
            "  - move: {to: [50, 0], speed_mps: 8}\n  - land\n")
    assert parse_mission(text).steps[2].speed_mps == 8.0  # type: ignore[union-attr]
    with pytest.raises(MissionError, match="faster than the controller's command limit u_max_xy"):
        parse_mission(text.replace("u_max_xy: 8", "u_max_xy: 3"))


def test_a_named_shape_of_one_vehicle_is_well_defined() -> None:
    text = "name: one\nvehicles: 1\nsteps:\n  - takeoff\n  - formation: {shape: triangle}\n  - land\n"
    assert parse_mission(text).steps[1].shape == "triangle"  # type: ignore[union-attr]


@pytest.mark.parametrize("vehicle", ["uav9", "9", "0", "drone2"])
def test_a_fault_on_a_vehicle_that_does_not_exist_names_the_allowed_forms(vehicle: str) -> None:
    text = (f"name: x\nvehicles: 4\nsteps: [takeoff, land]\nfaults:\n  - {{at_s: 1, vehicle: {vehicle}, "
            "kind: kill}\n")
    with pytest.raises(MissionError) as caught:
        parse_mission(text, source="f.yaml")
    message = str(caught.value)
    assert message.startswith("f.yaml:5: faults[0].vehicle: ") and "is not a vehicle of this mission" in message
    assert message.endswith("allowed: a vehicle name uav1..uav4 or its number 1..4")


def test_a_move_out_of_the_geofence_is_a_warning_since_the_fence_holds_the_vehicles(capsys) -> None:
    text = ("name: x\nvehicles: 2\nsafety: {geofence: {radius_m: 9, ceiling_m: 10}}\nsteps:\n  - takeoff\n"
            "  - formation: {shape: row}\n  - move: {to: [12, 0], speed_mps: 2}\n  - land\n")
    mission = parse_mission(text, source="w.yaml")
    assert mission.warnings == (
        ("w.yaml:7: warning: steps[2].move: the leader leaves the geofence at [12, 0]; the fence will hold the "
        "vehicles back"),
    )
    assert parse_mission(text.replace("[12, 0]", "[5, 0]")).warnings == ()
