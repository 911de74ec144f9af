"""The setpoints' yaw turns to a new formation heading at a bounded rate, the shorter way round."""

from __future__ import annotations

import pytest

from swarmctl.fleet.state import yaw_towards


@pytest.mark.parametrize(
    ("yaw", "heading", "turn", "expected"),
    [
        (0.0, 90.0, 2.25, 2.25),  # a step towards it
        (89.0, 90.0, 2.25, 90.0),  # the last bit: onto the heading, not past it
        (90.0, -45.0, 2.25, 87.75),  # 135 degrees the short way (down through 0), not 225 up
        (170.0, -170.0, 2.25, 172.25),  # across +-180: 20 degrees on, not 340 back
        (-175.0, 175.0, 2.25, -177.25),
        (179.0, -179.0, 5.0, -179.0),  # arrives across the wrap, in [-180, 180)
        (10.0, 370.0, 5.0, 10.0),  # a heading beyond 360 is the same heading
        (30.0, 30.0, 0.0, 30.0),
    ],
)
def test_yaw_turns_the_shorter_way_by_at_most_the_turn(yaw, heading, turn, expected):
    assert yaw_towards(yaw, heading, turn) == pytest.approx(expected)


def test_a_half_turn_ends_on_the_heading_and_every_step_is_bounded():
    yaw, steps = 0.0, []
    for _ in range(200):
        new = yaw_towards(yaw, 180.0, 2.25)
        steps.append(abs((new - yaw + 180.0) % 360.0 - 180.0))
        yaw = new
    assert yaw == pytest.approx(-180.0) and max(steps) == pytest.approx(2.25)
    assert sum(steps) == pytest.approx(180.0)
