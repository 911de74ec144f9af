"""PX4 numbers and the geodetic projection, against hand-computed values and the recorded trace."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmctl.sim.geo import EARTH_RADIUS_M, geodetic_to_ned, ned_to_geodetic
from swarmctl.sim.px4 import (
    MAV,
    Px4Mode,
    base_mode_for,
    custom_mode_for,
    decode_param_value,
    encode_param_value,
    mode_from_custom,
)
from swarmctl.sim.swarm import spawn_offsets

HOME = (47.397742, 8.545594, 488.0)


def test_custom_and_base_modes_match_the_trace() -> None:
    assert custom_mode_for(Px4Mode.HOLD) == 50593792
    assert custom_mode_for(Px4Mode.TAKEOFF) == 33816576
    assert custom_mode_for(Px4Mode.OFFBOARD) == 393216
    assert custom_mode_for(Px4Mode.RETURN_TO_LAUNCH) == 84148224
    assert custom_mode_for(Px4Mode.LAND) == 100925440
    assert base_mode_for(Px4Mode.HOLD, armed=False) == 29
    assert base_mode_for(Px4Mode.TAKEOFF, armed=True) == 157
    assert base_mode_for(Px4Mode.OFFBOARD, armed=True) == 145


def test_do_set_mode_numbers_as_mavsdk_sends_them() -> None:
    assert mode_from_custom(6, 0) is Px4Mode.OFFBOARD  # offboard.start(): DO_SET_MODE(129, 6, 0)
    assert mode_from_custom(4, 3) is Px4Mode.HOLD  # offboard.stop() / hold(): DO_SET_MODE(129, 4, 3)
    assert mode_from_custom(4, 0) is Px4Mode.MISSION  # PX4 reads AUTO without sub mode as MISSION
    assert mode_from_custom(4, 99) is None


@given(st.integers(min_value=-(2**20), max_value=2**20))
def test_int_params_are_encoded_bytewise(value: int) -> None:
    raw = encode_param_value(value, MAV.MAV_PARAM_TYPE_INT32)
    assert decode_param_value(raw, MAV.MAV_PARAM_TYPE_INT32) == value


def test_int_param_bytes_are_the_int_bytes() -> None:
    # 5 as int32 is the float with bit pattern 0x00000005, a denormal (what MAVSDK memcpy's back).
    assert encode_param_value(5, MAV.MAV_PARAM_TYPE_INT32) == 5 * 2.0**-149
    assert encode_param_value(5.0, MAV.MAV_PARAM_TYPE_REAL32) == 5.0


def test_one_ten_thousandth_degree_north_is_11_12_m() -> None:
    ned = geodetic_to_ned(HOME, np.array([HOME[0] + 1e-4, HOME[1], HOME[2] - 2.0]))
    assert np.allclose(ned, [EARTH_RADIUS_M * math.radians(1e-4), 0.0, 2.0], atol=1e-6)
    assert abs(ned[0] - 11.1195) < 1e-3


def test_east_offset_shrinks_with_cos_latitude() -> None:
    lla = ned_to_geodetic(HOME, np.array([0.0, 100.0, 0.0]))
    expected = math.degrees(100.0 / (EARTH_RADIUS_M * math.cos(math.radians(HOME[0]))))
    assert abs((lla[1] - HOME[1]) - expected) < 1e-9
    assert abs(lla[0] - HOME[0]) < 1e-6  # the projection bends a tiny bit poleward, far below 1e-7 deg


@settings(max_examples=200)
@given(
    st.floats(-2000, 2000),
    st.floats(-2000, 2000),
    st.floats(-500, 100),
    st.floats(-80, 80),
    st.floats(-179, 179),
)
def test_projection_round_trip(n: float, e: float, d: float, lat0: float, lon0: float) -> None:
    origin = (lat0, lon0, 100.0)
    back = geodetic_to_ned(origin, ned_to_geodetic(origin, np.array([n, e, d])))
    assert np.allclose(back, [n, e, d], atol=1e-6)


def test_every_vehicle_projected_at_once_each_about_its_own_origin() -> None:
    # The simulator projects all vehicles in one call per tick: the same as one vehicle at a time.
    rng = np.random.default_rng(3)
    origins = np.column_stack([rng.uniform(-60, 60, 20), rng.uniform(-170, 170, 20), rng.uniform(0, 900, 20)])
    ned = rng.uniform(-500, 500, (20, 3))
    together = ned_to_geodetic(origins, ned)
    one_by_one = np.array([ned_to_geodetic(tuple(o), p) for o, p in zip(origins, ned, strict=True)])
    assert together.shape == (20, 3)
    assert np.allclose(together, one_by_one, rtol=0.0, atol=1e-12)


def test_spawn_grid_like_the_recorded_four_instances() -> None:
    # Instance 1 north of 0, instance 2 east of 0, instance 3 north-east (px4_multi_instance_frames.txt).
    assert np.array_equal(spawn_offsets(4, 11.0), [[0, 0, 0], [11, 0, 0], [0, 11, 0], [11, 11, 0]])
    grid = spawn_offsets(10, 5.0)
    distances = np.linalg.norm(grid[:, None] - grid[None], axis=-1)
    assert distances[~np.eye(10, dtype=bool)].min() == 5.0
