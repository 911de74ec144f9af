"""The settings limits: declared once per field, checked in field order, with the messages of the classes."""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass

import numpy as np
import pytest

from swarmctl.errors import ConfigError
from swarmctl.settings import (
    REQUIRED,
    Gain,
    Limit,
    check_limits,
    flag,
    gain,
    limited,
    ned_axes,
    non_negative,
    one_of,
    positive,
    speed,
)


@dataclass(frozen=True)
class Example:
    rate: float = positive(2.0)
    delay: float = non_negative(0.0)
    share: float = limited(0.5, 0.0, 1.0, low_open=True)
    cap: float | None = limited(None, 0.0, low_open=True, optional=True, rule="None or a finite speed > 0")
    sweeps: int = limited(6, 1, 100, integer=True, rule="an integer 1..100")
    k: Gain = gain(1.0)
    ki: Gain = gain((0.4, 0.4, 2.0), zero=True)
    alpha: Gain = gain(0.75, 0.0, 1.0)
    top: float = speed(3.0)
    on: bool = flag(True)
    mode: str = one_of("hold", ("hold", "land"))
    plain: float = 1.0

    def __post_init__(self) -> None:
        check_limits(self, "Example.")


def test_defaults_pass_and_each_limit_sits_in_its_fields_metadata() -> None:
    Example()
    limits = {f.name: f.metadata.get("swarmctl.limit") for f in dataclasses.fields(Example)}
    assert limits["plain"] is None
    assert limits["rate"] == Limit("number", 0.0, low_open=True)
    assert limits["mode"] == Limit("choice", allowed=("hold", "land"))


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"rate": 0.0}, "Example.rate must be a finite number > 0, got 0.0"),
        ({"rate": True}, "Example.rate must be a finite number > 0, got True"),
        ({"rate": "2"}, "Example.rate must be a finite number > 0, got '2'"),
        ({"delay": -0.1}, "Example.delay must be a finite number >= 0, got -0.1"),
        ({"delay": float("inf")}, "Example.delay must be a finite number >= 0, got inf"),
        ({"share": 1.5}, "Example.share must be a finite number > 0 and <= 1, got 1.5"),
        ({"cap": 0.0}, "Example.cap must be None or a finite speed > 0, got 0.0"),
        ({"sweeps": 2.0}, "Example.sweeps must be an integer 1..100, got 2.0"),
        ({"sweeps": 101}, "Example.sweeps must be an integer 1..100, got 101"),
        ({"k": 0.0}, "Example.k must be finite and > 0 on every axis, got 0.0"),
        ({"k": (1.0, 1.0)}, "Example.k must be a number or a 3-tuple (north, east, down), got (1.0, 1.0)"),
        ({"ki": (0.0, 0.0, -1.0)}, "Example.ki must be finite and >= 0 on every axis, got (0.0, 0.0, -1.0)"),
        ({"alpha": 1.0}, "Example.alpha must be finite and > 0 and < 1 on every axis, got 1.0"),
        ({"top": "3"}, "Example.top must be a number (m/s), got '3'"),
        ({"top": 0}, "Example.top must be a finite speed > 0 m/s, got 0"),
        ({"on": 1}, "Example.on must be true or false, got 1"),
        ({"mode": "stay"}, "Example.mode 'stay' is not allowed; use one of hold, land"),
    ],
)
def test_a_value_outside_its_limit_is_refused_with_the_fields_message(
    changes: dict[str, object], message: str
) -> None:
    with pytest.raises(ConfigError) as caught:
        Example(**changes)  # type: ignore[arg-type]
    assert str(caught.value) == message


def test_numpy_numbers_and_gains_within_limits_pass() -> None:
    Example(rate=np.float32(1.0), sweeps=np.int64(3), k=(1.0, 2.0, 3.0), cap=2.0)  # type: ignore[arg-type]


def test_the_first_field_out_of_its_limit_is_the_one_reported() -> None:
    with pytest.raises(ConfigError, match=r"^Example\.rate "):
        Example(rate=0.0, delay=-1.0)


def test_plain_wording_and_a_whole_message() -> None:
    @dataclass(frozen=True)
    class Fence:
        radius_m: float = positive(1.0)
        lookahead_s: float = positive(1.0, message="{prefix}lookahead_s must be > 0")

        def __post_init__(self) -> None:
            check_limits(self, "fence.", plain=True)

    with pytest.raises(ConfigError, match=r"^fence\.radius_m must be > 0, got -1\.0$"):
        Fence(radius_m=-1.0)
    with pytest.raises(ConfigError, match=r"^fence\.lookahead_s must be > 0$"):
        Fence(lookahead_s=0.0)


def test_ned_axes_repeats_the_horizontal_value() -> None:
    assert ned_axes(1.8, 4.0).tolist() == [1.8, 1.8, 4.0]


def test_required_fields_unbounded_numbers_integers_and_enum_choices() -> None:
    class Mode(enum.Enum):
        HOLD = "HOLD"
        LAND = "LAND"
        RTL = "RTL"

    @dataclass(frozen=True)
    class Point:
        x: float = limited(REQUIRED, -1.0, 1.0)
        alt: float = limited(REQUIRED)
        tries: int = limited(1, 0, integer=True)
        action: Mode = one_of(Mode.HOLD, (Mode.HOLD, Mode.LAND))

        def __post_init__(self) -> None:
            check_limits(self, "Point.")

    with pytest.raises(TypeError):
        Point()  # type: ignore[call-arg]
    assert Point(0.5, 10.0).tries == 1
    with pytest.raises(ConfigError, match=r"^Point\.alt must be a finite number, got nan$"):
        Point(0.0, float("nan"))
    with pytest.raises(ConfigError, match=r"^Point\.x must be a finite number >= -1 and <= 1, got 2\.0$"):
        Point(2.0, 0.0)
    with pytest.raises(ConfigError, match=r"^Point\.tries must be an integer >= 0, got 1\.5$"):
        Point(0.0, 0.0, tries=1.5)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"^Point\.action <Mode\.RTL: 'RTL'> is not allowed; use one of Mode\.HOLD, "):
        Point(0.0, 0.0, action=Mode.RTL)


def _settings(name: str) -> type:
    from swarmctl.fleet.state import FleetSettings
    from swarmctl.frames import GeoPoint
    from swarmctl.sim.swarm import SimConfig
    from swarmctl.vehicles.mavsdk.timeouts import MavsdkTimeouts
    from swarmctl.vehicles.mock import MockSettings

    classes: dict[str, type] = {
        "GeoPoint": GeoPoint,
        "SimConfig": SimConfig,
        "FleetSettings": FleetSettings,
        "MockSettings": MockSettings,
        "MavsdkTimeouts": MavsdkTimeouts,
    }
    return classes[name]


GOOD = {"GeoPoint": {"lat_deg": 47.0, "lon_deg": 8.0, "alt_m": 488.0}, "SimConfig": {"n": 4}}


@pytest.mark.parametrize(
    ("owner", "changes", "message"),
    [
        # a bounded number, an unbounded finite number, a string where a number belongs
        ("GeoPoint", {"lat_deg": 91.0}, "GeoPoint.lat_deg must be a finite number >= -90 and <= 90, got 91.0"),
        ("GeoPoint", {"lon_deg": float("nan")}, "GeoPoint.lon_deg must be a finite number >= -180 and <= 180, got nan"),
        ("GeoPoint", {"alt_m": float("inf")}, "GeoPoint.alt_m must be a finite number, got inf"),
        ("GeoPoint", {"alt_m": "488"}, "GeoPoint.alt_m must be a finite number, got '488'"),
        # an integer range, > 0, >= 0, a closed range, a choice; CLI flags named where the value comes from one
        ("SimConfig", {"n": 0}, "--vehicles must be an integer from 1 to 250, got 0"),
        ("SimConfig", {"n": 2.0}, "--vehicles must be an integer from 1 to 250, got 2.0"),
        ("SimConfig", {"n": True}, "--vehicles must be an integer from 1 to 250, got True"),
        ("SimConfig", {"spacing_m": 0.0}, "--spacing must be a finite number > 0, got 0.0"),
        ("SimConfig", {"speed_factor": float("inf")}, "--speed-factor must be a finite number > 0, got inf"),
        ("SimConfig", {"physics_rate_hz": 0.0}, "physics_rate_hz must be a finite number > 0, got 0.0"),
        ("SimConfig", {"boot_delay_s": -1.0}, "boot_delay_s must be a finite number >= 0, got -1.0"),
        ("SimConfig", {"position_noise_m": -0.1}, "position_noise_m must be a finite number >= 0, got -0.1"),
        ("SimConfig", {"estimator_drift_mps": 2.5}, "--estimator-drift must be from 0 to 2 m/s, got 2.5"),
        ("SimConfig", {"layout": "spiral"}, "--layout 'spiral' is not allowed; use one of grid, row, column, rows"),
        ("SimConfig", {"n": 10, "base_port": 65530}, "--base-port must leave room for 10 ports below 65536, got 65530"),
        ("SimConfig", {"home": (90.0, 0.0, 0.0)}, "--home must be LAT,LON,ALT with |LAT| < 90 and |LON| <= 180"),
        # a range with a unit, > 0, >= 0, integers, optional values, and the rule relating two fields
        ("FleetSettings", {"rate_hz": 500.0}, "rate_hz must be a finite number >= 1 and <= 50 Hz, got 500.0"),
        ("FleetSettings", {"collision_distance_m": 0.0}, "collision_distance_m must be a finite number > 0, got 0.0"),
        ("FleetSettings", {"settle_tolerance_m": -0.3}, "settle_tolerance_m must be a finite number > 0, got -0.3"),
        ("FleetSettings", {"settle_dwell_s": -1.0}, "settle_dwell_s must be a finite number >= 0, got -1.0"),
        ("FleetSettings", {"command_retries": -1}, "command_retries must be an integer >= 0, got -1"),
        ("FleetSettings", {"command_retries": 1.5}, "command_retries must be an integer >= 0, got 1.5"),
        ("FleetSettings", {"retry_backoff_s": -0.5}, "retry_backoff_s must be a finite number >= 0, got -0.5"),
        ("FleetSettings", {"offboard_confirm_s": 0}, "offboard_confirm_s must be a finite number > 0, got 0"),
        ("FleetSettings", {"send_timeout_s": float("nan")}, "send_timeout_s must be a finite number > 0, got nan"),
        ("FleetSettings", {"command_concurrency": 0}, "command_concurrency must be None or an integer >= 1, got 0"),
        ("FleetSettings", {"near_miss_m": float("inf")}, "near_miss_m must be None or a finite number > 0, got inf"),
        ("FleetSettings", {"near_miss_m": 0.5}, "near_miss_m must be above the collision distance (1 m), got 0.5"),
        # > 0, >= 0, a choice of flight modes
        ("MockSettings", {"physics_rate_hz": 0.0}, "MockSettings.physics_rate_hz must be a finite number > 0, got 0.0"),
        ("MockSettings", {"latency_s": -0.1}, "MockSettings.latency_s must be a finite number >= 0, got -0.1"),
        ("MockSettings", {"offboard_loss_action": "RTL"}, (
            "MockSettings.offboard_loss_action 'RTL' is not allowed; use one of FlightMode.HOLD, FlightMode.LAND"
        )),
        # > 0, an integer >= 1
        ("MavsdkTimeouts", {"poll_s": 0.0}, "MavsdkTimeouts.poll_s must be a finite number > 0, got 0.0"),
        ("MavsdkTimeouts", {"offboard_attempts": 0}, "MavsdkTimeouts.offboard_attempts must be an integer >= 1, got 0"),
        ("MavsdkTimeouts", {"offboard_attempts": 1.5}, (
            "MavsdkTimeouts.offboard_attempts must be an integer >= 1, got 1.5"
        )),
    ],
)
def test_each_settings_class_refuses_a_value_outside_each_kind_of_limit_naming_the_field(
    owner: str, changes: dict[str, object], message: str
) -> None:
    cls = _settings(owner)
    cls(**GOOD.get(owner, {}))  # the defaults (and the given values) pass
    with pytest.raises(ConfigError) as caught:
        cls(**{**GOOD.get(owner, {}), **changes})
    assert str(caught.value).startswith(message), str(caught.value)


def test_the_converted_classes_declare_a_limit_on_every_numeric_field() -> None:
    """Each limit sits in its field's metadata (SimConfig's ports and home are checked in __post_init__)."""
    unchecked = {"SimConfig": {"base_port", "home", "seed", "local_base_port"}}
    for owner in ("GeoPoint", "SimConfig", "FleetSettings", "MockSettings", "MavsdkTimeouts"):
        for item in dataclasses.fields(_settings(owner)):
            numeric = item.type in ("int", "float", "int | None", "float | None", "FlightMode")
            if numeric and item.name not in unchecked.get(owner, set()):
                assert "swarmctl.limit" in item.metadata, f"{owner}.{item.name}"
