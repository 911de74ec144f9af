"""Local NED <-> geodetic conversion exactly as PX4 does it (azimuthal equidistant projection on a sphere).

PX4's ``MapProjection`` (lib/geo) projects around a reference point with ``CONSTANTS_RADIUS_OF_EARTH`` =
6 371 000 m, so a ground station that converts GLOBAL_POSITION_INT back with the same projection recovers the
simulated local position to the precision of the 1e-7 degree integers. Vectorised over (..., 3) arrays.
"""

from __future__ import annotations

import numpy as np

__all__ = ["EARTH_RADIUS_M", "geodetic_to_ned", "ned_to_geodetic"]

EARTH_RADIUS_M = 6_371_000.0


def ned_to_geodetic(origin: tuple[float, float, float] | np.ndarray, ned: np.ndarray) -> np.ndarray:
    """(lat_deg, lon_deg, alt_m) of local NED points (..., 3) around ``origin`` = (lat_deg, lon_deg, alt_m), or
    around one origin each (an array (..., 3) of them: every vehicle of a swarm in its own frame at once)."""
    ned = np.asarray(ned, dtype=float)
    origin = np.asarray(origin, dtype=float)
    lat0, lon0 = np.radians(origin[..., 0]), np.radians(origin[..., 1])
    x = ned[..., 0] / EARTH_RADIUS_M
    y = ned[..., 1] / EARTH_RADIUS_M
    c = np.hypot(x, y)
    sin_c, cos_c = np.sin(c), np.cos(c)
    safe_c = np.where(c > 0.0, c, 1.0)
    # At c = 0 both terms below reduce to the origin; the where() avoids 0/0.
    lat = np.where(
        c > 0.0,
        np.arcsin(np.clip(cos_c * np.sin(lat0) + x * sin_c * np.cos(lat0) / safe_c, -1.0, 1.0)),
        lat0,
    )
    lon = np.where(
        c > 0.0,
        lon0 + np.arctan2(y * sin_c, safe_c * np.cos(lat0) * cos_c - x * np.sin(lat0) * sin_c),
        lon0,
    )
    alt = origin[..., 2] - ned[..., 2]
    return np.stack([np.degrees(lat), np.degrees(lon), alt], axis=-1)


def geodetic_to_ned(origin: tuple[float, float, float], lla: np.ndarray) -> np.ndarray:
    """Local NED (..., 3) around ``origin`` of geodetic points (lat_deg, lon_deg, alt_m) (..., 3)."""
    lla = np.asarray(lla, dtype=float)
    lat0, lon0 = np.radians(origin[0]), np.radians(origin[1])
    lat, lon = np.radians(lla[..., 0]), np.radians(lla[..., 1])
    cos_dlon = np.cos(lon - lon0)
    arg = np.clip(np.sin(lat0) * np.sin(lat) + np.cos(lat0) * np.cos(lat) * cos_dlon, -1.0, 1.0)
    c = np.arccos(arg)
    k = np.where(np.abs(c) > 0.0, c / np.where(np.abs(c) > 0.0, np.sin(c), 1.0), 1.0)
    north = k * (np.cos(lat0) * np.sin(lat) - np.sin(lat0) * np.cos(lat) * cos_dlon) * EARTH_RADIUS_M
    east = k * np.cos(lat) * np.sin(lon - lon0) * EARTH_RADIUS_M
    down = origin[2] - lla[..., 2]
    return np.stack([north, east, down], axis=-1)
