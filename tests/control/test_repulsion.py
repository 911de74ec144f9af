"""Repulsion (eq. 17-18): hand values, the sign, properties, KD-tree == all-pairs, separations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from numpy.testing import assert_allclose, assert_array_equal

from swarmctl.control.repulsion import (
    KDTREE_MIN_VEHICLES,
    RepulsionParams,
    pairs_closer_than,
    repulsion_velocity,
    separations,
)
from swarmctl.errors import ConfigError

P = RepulsionParams(gain=1.5, safe_distance_m=2.0)
P3D = RepulsionParams(gain=1.5, safe_distance_m=2.0, horizontal_only=False)


def test_two_vehicles_by_hand_push_apart() -> None:
    x = np.array([[0.0, 0.0, -10.0], [1.0, 0.0, -10.0]])
    # l_01 = x1 - x0 = (1, 0, 0); f_01 = (1 - 2)*(1, 0, 0)/1 = (-1, 0, 0); v0 = 1.5*f_01
    assert_allclose(repulsion_velocity(x, P), [[-1.5, 0.0, 0.0], [1.5, 0.0, 0.0]], rtol=1e-12)


def test_three_collinear_vehicles_by_hand() -> None:
    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.5, 0.0, 0.0]])
    # pairs: (0,1) d = 1 -> magnitude 1; (1,2) d = 1.5 -> 0.5; (0,2) d = 2.5 >= L -> 0
    # v0 = G*(-1); v1 = G*(+1 - 0.5); v2 = G*(+0.5)
    assert_allclose(repulsion_velocity(x, P)[:, 0], [-1.5, 0.75, 0.75], rtol=1e-12)


def test_zero_at_and_beyond_the_safe_distance() -> None:
    at = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    beyond = np.array([[0.0, 0.0, 0.0], [0.0, 3.0, 0.0]])
    assert_array_equal(repulsion_velocity(at, P), 0.0)
    assert_array_equal(repulsion_velocity(beyond, P), 0.0)


def test_horizontal_only_uses_3d_distance_and_pushes_horizontally() -> None:
    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, -1.0]])  # 3-D distance sqrt(2)
    magnitude = 1.5 * (2.0 - math.sqrt(2.0))
    assert_allclose(repulsion_velocity(x, P), [[-magnitude, 0.0, 0.0], [magnitude, 0.0, 0.0]], rtol=1e-12)
    unit = np.array([1.0, 0.0, -1.0]) / math.sqrt(2.0)
    assert_allclose(repulsion_velocity(x, P3D), [-magnitude * unit, magnitude * unit], rtol=1e-12)
    stacked_far = np.array([[0.0, 0.0, -10.0], [0.0, 0.0, -13.0]])
    assert_array_equal(repulsion_velocity(stacked_far, P), 0.0)


def test_coincident_pair_gets_a_deterministic_opposite_push() -> None:
    x = np.array([[5.0, 5.0, -10.0], [5.0, 5.0, -10.0], [50.0, 0.0, -10.0]])
    v = repulsion_velocity(x, P)
    assert_allclose(v[0], -v[1], atol=1e-15)
    assert np.linalg.norm(v[0]) == pytest.approx(1.5 * 2.0)  # G*L at contact
    assert v[0, 2] == 0.0
    assert_array_equal(v[2], 0.0)
    assert_array_equal(repulsion_velocity(x, P), v)


def test_speed_cap_limits_each_vehicles_norm() -> None:
    x = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, 0.5, 0.0]])
    capped = RepulsionParams(gain=1.5, safe_distance_m=2.0, max_speed_mps=1.0)
    free = repulsion_velocity(x, P)
    v = repulsion_velocity(x, capped)
    assert (np.linalg.norm(free, axis=1) > 1.0).all()
    assert_allclose(np.linalg.norm(v, axis=1), 1.0, rtol=1e-12)
    assert_allclose(v / np.linalg.norm(v, axis=1)[:, None], free / np.linalg.norm(free, axis=1)[:, None])


def test_inactive_vehicles_get_nothing_but_still_repel() -> None:
    x = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    v = repulsion_velocity(x, P, active=np.array([False, True]))
    assert_allclose(v, [[0.0, 0.0, 0.0], [1.5, 0.0, 0.0]], rtol=1e-12)


def test_disabled_gives_zeros() -> None:
    x = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]])
    assert_array_equal(repulsion_velocity(x, RepulsionParams(enabled=False)), 0.0)


positions = st.integers(2, 25).flatmap(
    lambda n: arrays(np.float64, (n, 3), elements=st.floats(-6.0, 6.0, allow_nan=False, width=32))
)


@settings(max_examples=60, deadline=None)
@given(positions, st.booleans())
def test_properties_antisymmetric_pairwise_sum_zero_beyond_and_apart(x: np.ndarray, horizontal: bool) -> None:
    params = RepulsionParams(gain=1.5, safe_distance_m=2.0, horizontal_only=horizontal)
    v = repulsion_velocity(x, params)
    n = len(x)
    total = np.zeros_like(v)
    coincident = False
    for i in range(n):
        for j in range(i + 1, n):
            pair = repulsion_velocity(x[[i, j]], params)
            assert_allclose(pair[0], -pair[1], atol=1e-12)  # f_ij = -f_ji
            d = np.linalg.norm(x[j] - x[i])
            if d >= 2.0:
                assert_array_equal(pair, 0.0)
            else:
                # pushes apart: the relative velocity points along x_j - x_i, horizontally if so configured
                l_ij = x[j] - x[i]
                if horizontal:
                    l_ij[2] = 0.0
                if np.linalg.norm(l_ij) > 1e-3:
                    assert np.dot(pair[1] - pair[0], l_ij) > 0
                else:
                    coincident = True
                assert np.linalg.norm(pair[0]) == pytest.approx(1.5 * (2.0 - d), rel=1e-9)
            total[i] += pair[0]
            total[j] += pair[1]
    if (
        not coincident
    ):  # a coincident pair's direction depends on its indices, which differ in the sub-problem
        assert_allclose(v, total, atol=1e-9)  # eq. 18: the sum over pairs
    assert_allclose(v.sum(axis=0), 0.0, atol=1e-9)
    if horizontal:
        assert_array_equal(v[:, 2], 0.0)


@settings(max_examples=40, deadline=None)
@given(
    st.integers(2, 120).flatmap(
        lambda n: arrays(np.float64, (n, 3), elements=st.floats(-8.0, 8.0, allow_nan=False, width=16))
    )
)
def test_kdtree_and_all_pairs_give_identical_results(x: np.ndarray) -> None:
    all_pairs = repulsion_velocity(x, P, method="all_pairs")
    assert_array_equal(repulsion_velocity(x, P, method="kdtree"), all_pairs)
    assert_array_equal(repulsion_velocity(x, P), all_pairs)


def test_kdtree_and_all_pairs_identical_for_a_large_swarm_with_duplicates() -> None:
    rng = np.random.default_rng(7)
    x = rng.uniform(-20.0, 20.0, size=(600, 3)) * np.array([1.0, 1.0, 0.1])
    x[10] = x[11]  # a coincident pair
    assert len(x) >= KDTREE_MIN_VEHICLES
    assert_array_equal(
        repulsion_velocity(x, P, method="kdtree"), repulsion_velocity(x, P, method="all_pairs")
    )


def test_compiled_all_pairs_search_finds_what_its_python_source_and_numpy_do() -> None:
    from swarmctl.control import repulsion

    rng = np.random.default_rng(2)
    x = rng.uniform(-6.0, 6.0, size=(30, 3))
    x[4] = x[9]  # a coincident pair
    x[12] = x[3] + [2.0, 0.0, 0.0]  # exactly at the distance: not closer
    compiled = repulsion._pairs_closer(x, 2.0)
    assert_array_equal(compiled, repulsion._pairs_closer_python(x, 2.0))
    i, j = np.triu_indices(len(x), 1)
    close = np.linalg.norm(x[j] - x[i], axis=1) < 2.0
    assert_array_equal(compiled, np.stack([i[close], j[close]], axis=1))
    assert [4, 9] in compiled.tolist() and [3, 12] not in compiled.tolist()
    assert repulsion._pairs_closer(x[:1], 2.0).shape == (0, 2)


def test_separations_and_close_pairs_by_hand() -> None:
    x = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [3.0, 0.5, 0.0], [10.0, 0.0, 0.0]])
    assert separations(x) == (pytest.approx(0.5), (1, 2))
    assert pairs_closer_than(x, 3.01) == [(0, 1), (1, 2)]
    assert pairs_closer_than(x, 0.5) == []  # strictly closer
    assert separations(x[:1]) == (math.inf, (-1, -1))


def test_separations_large_n_matches_brute_force() -> None:
    rng = np.random.default_rng(3)
    x = rng.uniform(-50.0, 50.0, size=(300, 3))
    x[123] = x[45]  # coincident: distance 0
    d, pair = separations(x)
    assert d == 0.0 and pair == (45, 123)
    x[123] += 0.01
    i, j = np.triu_indices(len(x), k=1)
    brute = np.linalg.norm(x[j] - x[i], axis=1)
    k = int(np.argmin(brute))
    assert separations(x) == (pytest.approx(brute[k]), (int(i[k]), int(j[k])))


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"gain": 0.0}, "gain"),
        ({"safe_distance_m": -1.0}, "safe_distance_m"),
        ({"safe_distance_m": float("inf")}, "safe_distance_m"),
        ({"max_speed_mps": 0.0}, "max_speed_mps"),
        ({"enabled": 1}, "enabled"),
    ],
)
def test_bad_parameters_raise(kw: dict[str, object], field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        RepulsionParams(**kw)  # type: ignore[arg-type]


def test_bad_inputs_raise() -> None:
    with pytest.raises(ConfigError, match="positions"):
        repulsion_velocity(np.zeros((3, 2)), P)
    with pytest.raises(ConfigError, match="active"):
        repulsion_velocity(np.zeros((3, 3)), P, active=np.ones(2, dtype=bool))
    with pytest.raises(ConfigError, match="method"):
        repulsion_velocity(np.zeros((3, 3)), P, method="octree")
