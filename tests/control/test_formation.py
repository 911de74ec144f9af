"""Formation slots: hand-computed shapes and numbering, properties, heading and altitude, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from swarmctl.control.formation import (
    SHAPES,
    custom_offsets,
    desired_positions,
    formation_offsets,
    polar_offsets,
)
from swarmctl.errors import ConfigError

C30 = math.cos(math.radians(30.0))


@pytest.mark.parametrize(
    ("shape", "n", "expected_xy"),
    [
        ("row", 4, [(0, -3), (0, -1), (0, 1), (0, 3)]),
        ("column", 4, [(3, 0), (1, 0), (-1, 0), (-3, 0)]),
        ("column", 3, [(2, 0), (0, 0), (-2, 0)]),
        # front slot 2 m ahead of the row (0,-2) (0,0) (0,2); centroid x = 0.5; numbered left to right,
        # front first where two share y = 0
        ("triangle", 4, [(-0.5, -2), (1.5, 0), (-0.5, 0), (-0.5, 2)]),
        # N = 3: front slot sqrt(3) ahead of the gap: equilateral; centroid x = sqrt(3)/3
        ("triangle", 3, [(-math.sqrt(3) / 3, -1), (2 * math.sqrt(3) / 3, 0), (-math.sqrt(3) / 3, 1)]),
        # even N: empty tip; rank k at k*2 m along arms at 30 deg: (-2k cos30, -+k); centroid x = -1.5*2*cos30
        ("wedge", 4, [(-C30, -2), (C30, -1), (C30, 1), (-C30, 2)]),
        # odd N: tip (0,0), rank 1 at (-2 cos30, -+1); centroid x = -4 cos30 / 3
        ("wedge", 3, [(-2 * C30 / 3, -1), (4 * C30 / 3, 0), (-2 * C30 / 3, 1)]),
        # radius 2/(2 sin 45) = sqrt(2), first slot ahead; numbered by y then front first
        ("circle", 4, [(0, -math.sqrt(2)), (math.sqrt(2), 0), (-math.sqrt(2), 0), (0, math.sqrt(2))]),
        # 2 per rank, 2 ranks (x = 0, -2), centred
        ("grid", 4, [(1, -1), (-1, -1), (1, 1), (-1, 1)]),
    ],
)
def test_shapes_by_hand(shape: str, n: int, expected_xy: list[tuple[float, float]]) -> None:
    offsets = formation_offsets(shape, n, 2.0)
    assert offsets.shape == (n, 3)
    assert_allclose(offsets[:, :2], np.array(expected_xy, dtype=float), atol=1e-12)
    assert_allclose(offsets[:, 2], 0.0)


@given(st.sampled_from(SHAPES), st.integers(2, 60), st.floats(0.5, 20.0))
def test_distinct_centred_slots_with_nearest_pair_exactly_spacing(shape: str, n: int, spacing: float) -> None:
    offsets = formation_offsets(shape, n, spacing)
    i, j = np.triu_indices(n, k=1)
    d = np.linalg.norm(offsets[j] - offsets[i], axis=1)
    assert d.min() == pytest.approx(spacing, rel=1e-9)  # hence N distinct slots
    assert_allclose(offsets.mean(axis=0), 0.0, atol=1e-9 * spacing * n)
    # the numbering rule: left to right, front first at equal lateral position
    y = np.round(offsets[:, 1], 6)
    assert (np.diff(y) >= 0).all()
    same = np.diff(y) == 0
    assert (np.diff(offsets[:, 0])[same] < 0).all()


def test_wedge_and_triangle_keep_the_paper_shape_for_any_n() -> None:
    for n in range(2, 12):
        wedge = formation_offsets("wedge", n, 1.0)
        front = wedge[:, 0].max()
        # a V opening backwards: the further out to the side, the further back
        assert_allclose(
            front - wedge[:, 0],
            np.abs(wedge[:, 1]) / math.tan(math.radians(30.0))
            - (0.0 if n % 2 else 0.5 / math.tan(math.radians(30.0))),
            atol=1e-9,
        )
        triangle = formation_offsets("triangle", n, 1.0)
        ahead = triangle[:, 0] > triangle[:, 0].min() + 1e-9
        assert ahead.sum() == 1  # one slot in front, the rest in one row behind


@given(
    st.sampled_from(SHAPES),
    st.integers(2, 20),
    st.floats(-720.0, 720.0),
    st.tuples(*[st.floats(-1e3, 1e3)] * 3),
)
def test_distances_invariant_under_heading_and_leader_translation(
    shape: str, n: int, heading: float, leader: tuple[float, float, float]
) -> None:
    offsets = formation_offsets(shape, n, 2.5)
    base = desired_positions(np.zeros(3), offsets)
    moved = desired_positions(np.array(leader), offsets, heading_deg=heading)
    i, j = np.triu_indices(n, k=1)
    assert_allclose(
        np.linalg.norm(moved[j] - moved[i], axis=1),
        np.linalg.norm(base[j] - base[i], axis=1),
        rtol=1e-9,
        atol=1e-9,
    )
    assert_allclose(moved.mean(axis=0), leader, atol=1e-6)


def test_heading_turns_forward_to_east_and_right_to_south() -> None:
    offsets = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    out = desired_positions(np.array([10.0, 20.0, -5.0]), offsets, heading_deg=90.0)
    assert_allclose(out, [[10.0, 21.0, -5.0], [9.0, 20.0, -5.0]], atol=1e-12)


def test_altitude_shared_or_per_slot() -> None:
    offsets = formation_offsets("row", 3, 2.0)
    shared = desired_positions(np.array([0.0, 0.0, -3.0]), offsets, altitude_m=10.0)
    assert_allclose(shared[:, 2], -10.0)
    per_slot = desired_positions(np.zeros(3), offsets, altitude_m=np.array([5.0, 6.0, 7.0]))
    assert_allclose(per_slot[:, 2], [-5.0, -6.0, -7.0])
    assert_allclose(per_slot[:, :2], shared[:, :2])
    with pytest.raises(ConfigError, match="altitude_m"):
        desired_positions(np.zeros(3), offsets, altitude_m=np.array([5.0, 6.0]))


def test_polar_offsets_eq2_by_hand() -> None:
    out = polar_offsets([2.0, 1.0, 3.0], [90.0, 180.0, 0.0])
    assert_allclose(out, [[0.0, 2.0, 0.0], [-1.0, 0.0, 0.0], [3.0, 0.0, 0.0]], atol=1e-12)
    with pytest.raises(ConfigError, match="same length"):
        polar_offsets([1.0], [0.0, 1.0])
    with pytest.raises(ConfigError, match="distances"):
        polar_offsets([-1.0], [0.0])


def test_custom_offsets_validation() -> None:
    assert_allclose(custom_offsets([[1.0, 2.0], [3.0, 4.0]]), [[1.0, 2.0, 0.0], [3.0, 4.0, 0.0]])
    with pytest.raises(ConfigError, match="slots 0 and 2"):
        custom_offsets([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    with pytest.raises(ConfigError, match="more than 2"):
        custom_offsets([[0.0, 0.0], [1.5, 0.0]], min_spacing_m=2.0)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (("hexagon", 4, 2.0), "shape"),
        (("row", 0, 2.0), "vehicles"),
        (("row", 4, 0.0), "spacing"),
        (("row", 4, float("nan")), "spacing"),
    ],
)
def test_bad_formation_arguments(args: tuple[str, int, float], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        formation_offsets(*args)


@pytest.mark.parametrize("shape", SHAPES)
def test_one_vehicle_of_any_shape_flies_on_the_leader(shape: str) -> None:
    np.testing.assert_array_equal(formation_offsets(shape, 1, 3.0), np.zeros((1, 3)))
