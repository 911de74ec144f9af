"""Geodetic <-> common NED: closed forms, real PX4 data, round trips."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmctl.errors import ConfigError
from swarmctl.frames import EARTH_RADIUS_M, GeoPoint, geodetic_to_ned, ned_to_geodetic, ned_to_geopoints

ZURICH = GeoPoint(47.397742, 8.545594, 488.0)
METRES_PER_DEG = 2 * math.pi * EARTH_RADIUS_M / 360.0  # 111 194.93 m


def test_origin_maps_to_zero() -> None:
    np.testing.assert_allclose(geodetic_to_ned(ZURICH, ZURICH), [0.0, 0.0, 0.0], atol=1e-9)


def test_one_millidegree_of_latitude_is_111_m_north() -> None:
    point = GeoPoint(ZURICH.lat_deg + 1e-3, ZURICH.lon_deg, ZURICH.alt_m)
    north, east, down = geodetic_to_ned(point, ZURICH)
    assert north == pytest.approx(111.195, abs=1e-3)
    assert east == pytest.approx(0.0, abs=1e-6)
    assert down == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("lat_deg", [0.0, 30.0, 47.4, 60.0, -75.0])
def test_east_scales_with_cos_latitude(lat_deg: float) -> None:
    origin = GeoPoint(lat_deg, 8.0, 0.0)
    point = GeoPoint(lat_deg, 8.0 + 1e-3, 0.0)
    north, east, _ = geodetic_to_ned(point, origin)
    assert east == pytest.approx(1e-3 * METRES_PER_DEG * math.cos(math.radians(lat_deg)), rel=1e-6)
    # Same latitude but the parallel curves away from the great circle: north = east^2 tan(lat) / 2R to 2nd order.
    assert north == pytest.approx(east**2 * math.tan(math.radians(lat_deg)) / (2 * EARTH_RADIUS_M), abs=1e-7)


def test_down_is_altitude_difference() -> None:
    above = GeoPoint(ZURICH.lat_deg, ZURICH.lon_deg, ZURICH.alt_m + 5.0)
    np.testing.assert_allclose(geodetic_to_ned(above, ZURICH), [0.0, 0.0, -5.0], atol=1e-9)
    # Level flight far away keeps the same down (no tangent-plane drop of d^2 / 2R = 8 cm at 1 km).
    far = GeoPoint(ZURICH.lat_deg + 0.009, ZURICH.lon_deg, ZURICH.alt_m)
    assert geodetic_to_ned(far, ZURICH)[2] == 0.0


def test_px4_four_instances_relative_positions() -> None:
    # GLOBAL_POSITION_INT on the ground of four PX4 SITL instances, and the offsets from sysid 1 that were measured.
    sysid1 = GeoPoint(47.3977437, 8.5455921, 487.621)
    others = [
        GeoPoint(47.3978417, 8.5455940, 488.150),
        GeoPoint(47.3977427, 8.5457443, 488.059),
        GeoPoint(47.3978420, 8.5457437, 489.918),
    ]
    measured_north_east = np.array([[10.90, 0.14], [-0.11, 11.46], [10.93, 11.41]])
    ned = geodetic_to_ned(others, sysid1)
    assert ned.shape == (3, 3)
    np.testing.assert_allclose(ned[:, :2], measured_north_east, atol=0.01)
    np.testing.assert_allclose(
        ned[:, 2], [487.621 - 488.150, 487.621 - 488.059, 487.621 - 489.918], atol=1e-9
    )


def test_distance_from_origin_is_the_great_circle_distance() -> None:
    # Azimuthal equidistant: |(north, east)| equals the haversine distance from the origin, however far.
    rng = np.random.default_rng(7)
    lat = rng.uniform(-60, 60, 50)
    lon = rng.uniform(-170, 170, 50)
    origin = GeoPoint(20.0, 10.0, 0.0)
    points = np.column_stack([lat, lon, np.zeros(50)])
    ned = geodetic_to_ned(points, origin)
    phi1, phi2 = math.radians(origin.lat_deg), np.radians(lat)
    d_phi, d_lambda = phi2 - phi1, np.radians(lon - origin.lon_deg)
    hav = np.sin(d_phi / 2) ** 2 + math.cos(phi1) * np.cos(phi2) * np.sin(d_lambda / 2) ** 2
    great_circle = 2 * EARTH_RADIUS_M * np.arcsin(np.sqrt(hav))
    np.testing.assert_allclose(np.hypot(ned[:, 0], ned[:, 1]), great_circle, rtol=1e-9)


def test_ned_to_geodetic_known_point() -> None:
    lat, lon, alt = ned_to_geodetic([111.19493, 0.0, -10.0], ZURICH)
    assert lat == pytest.approx(ZURICH.lat_deg + 1e-3, abs=1e-9)
    assert lon == pytest.approx(ZURICH.lon_deg, abs=1e-12)
    assert alt == pytest.approx(498.0)


@settings(max_examples=200, deadline=None)
@given(
    origin_lat=st.floats(-85, 85),
    origin_lon=st.floats(-180, 180),
    north=st.floats(-5000, 5000),
    east=st.floats(-5000, 5000),
    down=st.floats(-500, 500),
)
def test_round_trip_ned_geodetic_ned(
    origin_lat: float, origin_lon: float, north: float, east: float, down: float
) -> None:
    origin = GeoPoint(origin_lat, origin_lon, 100.0)
    geodetic = ned_to_geodetic(np.array([[north, east, down]]), origin)
    back = geodetic_to_ned(geodetic, origin)
    np.testing.assert_allclose(back, [[north, east, down]], atol=1e-6)


@settings(max_examples=200, deadline=None)
@given(
    lat=st.floats(-80, 80),
    lon=st.floats(-179, 179),
    d_lat=st.floats(-0.05, 0.05),
    d_lon=st.floats(-0.05, 0.05),
    alt=st.floats(-100, 3000),
)
def test_round_trip_geodetic_ned_geodetic(
    lat: float, lon: float, d_lat: float, d_lon: float, alt: float
) -> None:
    origin = GeoPoint(lat, lon, 0.0)
    point = GeoPoint(lat + d_lat, lon + d_lon, alt)
    ned = geodetic_to_ned(point, origin)
    (back,) = ned_to_geopoints(ned[None, :], origin)
    assert back.lat_deg == pytest.approx(point.lat_deg, abs=1e-10)
    assert back.lon_deg == pytest.approx(point.lon_deg, abs=1e-10)
    assert back.alt_m == pytest.approx(point.alt_m, abs=1e-9)


def test_shapes_and_bad_input() -> None:
    assert geodetic_to_ned(ZURICH, ZURICH).shape == (3,)
    assert geodetic_to_ned(np.zeros((4, 3)) + ZURICH.as_array(), ZURICH).shape == (4, 3)
    with pytest.raises(ConfigError, match="shape"):
        geodetic_to_ned(np.zeros((4, 2)), ZURICH)
    with pytest.raises(ConfigError, match="shape"):
        ned_to_geodetic(np.zeros(2), ZURICH)
    with pytest.raises(ConfigError, match="lat_deg"):
        GeoPoint(91.0, 0.0, 0.0)
    with pytest.raises(ConfigError, match="lon_deg"):
        GeoPoint(0.0, float("nan"), 0.0)


def test_parse() -> None:
    assert GeoPoint.parse("47.39,8.54,488") == GeoPoint(47.39, 8.54, 488.0)
    with pytest.raises(ConfigError, match="LAT,LON,ALT"):
        GeoPoint.parse("47.39,8.54")
    with pytest.raises(ConfigError, match="LAT,LON,ALT"):
        GeoPoint.parse("a,b,c")
