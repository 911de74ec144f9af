"""Slot assignment: fixed keeps indices, optimal is the exact minimum of total squared travel."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from numpy.testing import assert_array_equal

from swarmctl.control.assignment import assign_slots, total_squared_travel
from swarmctl.control.formation import desired_positions, formation_offsets
from swarmctl.errors import ConfigError


def test_fixed_keeps_slot_k_with_vehicle_k() -> None:
    x = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    slots = np.array([[10.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    assert_array_equal(assign_slots(x, slots, "fixed"), [0, 1])
    assert_array_equal(assign_slots(x, slots, "optimal"), [1, 0])


def test_optimal_with_more_slots_than_vehicles() -> None:
    x = np.array([[0.0, 0.0, 0.0], [9.0, 0.0, 0.0]])
    slots = np.array([[100.0, 0.0, 0.0], [10.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    assert_array_equal(assign_slots(x, slots, "optimal"), [2, 1])


@settings(max_examples=60, deadline=None)
@given(
    st.integers(1, 6).flatmap(
        lambda n: st.tuples(
            arrays(np.float64, (n, 3), elements=st.floats(-50, 50, width=32)),
            arrays(np.float64, (n, 3), elements=st.floats(-50, 50, width=32)),
        )
    )
)
def test_optimal_is_the_brute_force_minimum(data: tuple[np.ndarray, np.ndarray]) -> None:
    x, slots = data
    got = assign_slots(x, slots, "optimal")
    assert sorted(got.tolist()) == list(range(len(x)))
    best = min(
        total_squared_travel(x, slots, np.array(perm)) for perm in itertools.permutations(range(len(x)))
    )
    assert total_squared_travel(x, slots, got) == pytest.approx(best, rel=1e-9, abs=1e-9)


def test_optimal_wedge_to_column_beats_fixed() -> None:
    lead = np.array([0.0, 0.0, -10.0])
    wedge = desired_positions(lead, formation_offsets("wedge", 4, 2.5))
    column = desired_positions(lead, formation_offsets("column", 4, 2.5))
    fixed = total_squared_travel(wedge, column, assign_slots(wedge, column, "fixed"))
    optimal = total_squared_travel(wedge, column, assign_slots(wedge, column, "optimal"))
    assert optimal < fixed
    # the front pair takes the front of the column, the rear pair its back
    assert set(assign_slots(wedge, column, "optimal")[[1, 2]].tolist()) == {0, 1}


def test_bad_arguments_raise() -> None:
    x = np.zeros((3, 3))
    with pytest.raises(ConfigError, match="assignment"):
        assign_slots(x, x, "greedy")
    with pytest.raises(ConfigError, match="at least as many slots"):
        assign_slots(x, x[:2], "optimal")
    with pytest.raises(ConfigError, match="slots"):
        assign_slots(x, np.zeros((3, 2)), "fixed")
