"""Geodetic (latitude, longitude, altitude AMSL) <-> the swarm's common NED frame about one origin.

Every vehicle reports its position in its own way (PX4's local frame starts at each vehicle's own spawn point and
its home moves at arming and after landing), so the swarm's common frame is built from *global* positions only,
against one mission origin: north and east in metres, down = origin altitude - altitude.

Projection: the azimuthal equidistant projection on a sphere of radius 6 371 000 m about the origin, exactly
PX4's own ``MapProjection`` (``lib/geo``), which is also how PX4 turns GPS into its local frame. So a vehicle whose
EKF origin coincides with the mission origin reports the same north/east in LOCAL_POSITION_NED as here.

Accuracy (documented, tested where it can fail):

- Distance and bearing from the origin are exact on the sphere (the defining property of the projection);
  between two points away from the origin the distortion is about (d/R)^2 / 6, under 1e-6 relative at 10 km.
- Against the WGS-84 ellipsoid the sphere has a scale error R/M - 1 northward and R/N - 1 eastward (M, N: radii
  of curvature), at most +0.56 % north (equator) and -0.45 % (poles); at 47 deg latitude about +0.02 % north and
  -0.29 % east, i.e. under 3 cm across a 10 m formation. PX4 makes the same error in its own local frame.
- Down is the difference of altitudes, not the tangent plane's down: a vehicle flying level stays at constant
  down however far it goes (the tangent plane would drop by d^2 / 2R, 8 cm at 1 km).

Pure: numpy only, vectorised over arrays of shape (N, 3).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from swarmctl.errors import ConfigError
from swarmctl.settings import REQUIRED, check_limits, limited

__all__ = ["EARTH_RADIUS_M", "GeoPoint", "geodetic_to_ned", "ned_to_geodetic", "ned_to_geopoints"]

EARTH_RADIUS_M = 6_371_000.0
"""PX4's CONSTANTS_RADIUS_OF_EARTH: the sphere both PX4 and this module project on."""


@dataclass(frozen=True)
class GeoPoint:
    """A geodetic position: latitude and longitude in degrees (WGS-84), altitude in metres above mean sea level."""

    lat_deg: float = limited(REQUIRED, -90.0, 90.0)
    lon_deg: float = limited(REQUIRED, -180.0, 180.0)
    alt_m: float = limited(REQUIRED)

    def __post_init__(self) -> None:
        check_limits(self, "GeoPoint.")

    def as_array(self) -> np.ndarray:
        """``[lat_deg, lon_deg, alt_m]`` as a float array of shape (3,)."""
        return np.array([self.lat_deg, self.lon_deg, self.alt_m], dtype=float)

    @classmethod
    def parse(cls, text: str) -> GeoPoint:
        """Parse ``"LAT,LON,ALT"`` (the command-line form); raises ConfigError naming what is wrong."""
        parts = text.split(",")
        if len(parts) != 3:
            raise ConfigError(
                f"a position must be LAT,LON,ALT (three numbers separated by commas), got {text!r}"
            )
        try:
            lat, lon, alt = (float(part) for part in parts)
        except ValueError:
            raise ConfigError(f"a position must be LAT,LON,ALT with numbers, got {text!r}") from None
        return cls(lat, lon, alt)


def _as_geodetic_array(points: GeoPoint | Sequence[GeoPoint] | np.ndarray) -> np.ndarray:
    if isinstance(points, GeoPoint):
        return points.as_array()
    if isinstance(points, Sequence) and len(points) > 0 and all(isinstance(p, GeoPoint) for p in points):
        return np.stack([p.as_array() for p in points])
    array = np.asarray(points, dtype=float)
    if array.shape[-1:] != (3,) or array.ndim > 2:
        raise ConfigError(
            f"points must be a GeoPoint, a list of GeoPoints or an array of shape (3,) or (N, 3) "
            f"[lat_deg, lon_deg, alt_m], got shape {array.shape}"
        )
    return array


def geodetic_to_ned(points: GeoPoint | Sequence[GeoPoint] | np.ndarray, origin: GeoPoint) -> np.ndarray:
    """North, east, down in metres of ``points`` about ``origin``.

    ``points``: a GeoPoint (returns shape (3,)), a list of GeoPoints or an array (N, 3) of
    ``[lat_deg, lon_deg, alt_m]`` (returns shape (N, 3)).
    """
    geodetic = _as_geodetic_array(points)
    lat = np.radians(geodetic[..., 0])
    d_lon = np.radians(geodetic[..., 1] - origin.lon_deg)
    ref_lat = np.radians(origin.lat_deg)
    sin_lat, cos_lat = np.sin(lat), np.cos(lat)
    sin_ref, cos_ref = np.sin(ref_lat), np.cos(ref_lat)
    cos_d_lon = np.cos(d_lon)

    cos_c = np.clip(sin_ref * sin_lat + cos_ref * cos_lat * cos_d_lon, -1.0, 1.0)
    c = np.arccos(cos_c)
    sin_c = np.sin(c)
    # k = c / sin(c) -> 1 at the origin; guard the 0/0 there.
    near_origin = np.abs(sin_c) < 1e-12
    k = np.where(near_origin, 1.0, c / np.where(near_origin, 1.0, sin_c))

    north = k * (cos_ref * sin_lat - sin_ref * cos_lat * cos_d_lon) * EARTH_RADIUS_M
    east = k * cos_lat * np.sin(d_lon) * EARTH_RADIUS_M
    down = origin.alt_m - geodetic[..., 2]
    return np.stack([north, east, down], axis=-1)


def ned_to_geodetic(
    ned: np.ndarray | Sequence[float] | Sequence[Sequence[float]], origin: GeoPoint
) -> np.ndarray:
    """Inverse of :func:`geodetic_to_ned`: ``[lat_deg, lon_deg, alt_m]`` of shape (3,) or (N, 3)."""
    ned_array = np.asarray(ned, dtype=float)
    if ned_array.shape[-1:] != (3,) or ned_array.ndim > 2:
        raise ConfigError(
            f"ned must have shape (3,) or (N, 3) [north, east, down], got shape {ned_array.shape}"
        )
    x = ned_array[..., 0] / EARTH_RADIUS_M
    y = ned_array[..., 1] / EARTH_RADIUS_M
    ref_lat = np.radians(origin.lat_deg)
    ref_lon = np.radians(origin.lon_deg)
    sin_ref, cos_ref = np.sin(ref_lat), np.cos(ref_lat)

    c = np.hypot(x, y)
    sin_c, cos_c = np.sin(c), np.cos(c)
    at_origin = c < 1e-15
    safe_c = np.where(at_origin, 1.0, c)
    lat = np.where(
        at_origin,
        ref_lat,
        np.arcsin(np.clip(cos_c * sin_ref + x * sin_c * cos_ref / safe_c, -1.0, 1.0)),
    )
    lon = np.where(
        at_origin,
        ref_lon,
        ref_lon + np.arctan2(y * sin_c, c * cos_ref * cos_c - x * sin_ref * sin_c),
    )
    # Keep longitudes in [-180, 180) when a frame straddles the antimeridian.
    lon_deg = (np.degrees(lon) + 180.0) % 360.0 - 180.0
    alt = origin.alt_m - ned_array[..., 2]
    return np.stack([np.degrees(lat), lon_deg, alt], axis=-1)


def ned_to_geopoints(ned: np.ndarray | Sequence[Sequence[float]], origin: GeoPoint) -> list[GeoPoint]:
    """:func:`ned_to_geodetic` for an (N, 3) array, as a list of GeoPoints."""
    geodetic = np.atleast_2d(ned_to_geodetic(ned, origin))
    return [GeoPoint(float(lat), float(lon), float(alt)) for lat, lon, alt in geodetic]
