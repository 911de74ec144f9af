"""The settings limits: declared once per field, checked in field order, with the messages of the classes."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pytest

from swarmctl.errors import ConfigError
from swarmctl.settings import (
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
