"""Receiver-to-satellite geometry: line of sight, local ENU axes, elevation and azimuth."""

from __future__ import annotations

import numpy as np


def line_of_sight(rx_pos_ecef_m: np.ndarray, sat_pos_ecef_m: np.ndarray) -> np.ndarray:
    """Unit vectors (..., 3) from the receiver to the satellite, ECEF (inputs broadcast, metres)."""
    d = np.asarray(sat_pos_ecef_m, dtype=np.float64) - np.asarray(rx_pos_ecef_m, dtype=np.float64)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


_WGS84_A_M = 6_378_137.0
_WGS84_F = 1.0 / 298.257223563
_WGS84_B_M = _WGS84_A_M * (1.0 - _WGS84_F)
_WGS84_E2 = _WGS84_F * (2.0 - _WGS84_F)
_WGS84_EP2 = _WGS84_E2 / (1.0 - _WGS84_E2)


def geodetic_lat_lon(p_ecef_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """WGS-84 geodetic latitude and longitude (radians) of ECEF points (..., 3), m.

    Bowring's closed form: below 1e-10 rad of the exact latitude from the ground to aircraft heights,
    and no iteration, so it is cheap on large batches.
    """
    p = np.asarray(p_ecef_m, dtype=np.float64)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    rho = np.hypot(x, y)
    theta = np.arctan2(z * _WGS84_A_M, rho * _WGS84_B_M)
    lat = np.arctan2(
        z + _WGS84_EP2 * _WGS84_B_M * np.sin(theta) ** 3, rho - _WGS84_E2 * _WGS84_A_M * np.cos(theta) ** 3
    )
    return lat, np.arctan2(y, x)


def R_enu_ecef(rx_pos_ecef_m: np.ndarray) -> np.ndarray:
    """Rotations (..., 3, 3) whose rows are the east, north and up unit vectors (ECEF) of the WGS-84
    geodetic frame at each receiver position (..., 3), m. They map ECEF vectors into local ENU."""
    lat, lon = geodetic_lat_lon(rx_pos_ecef_m)
    sp, cp, sl, cl = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    zero = np.zeros_like(lat)
    east = np.stack([-sl, cl, zero], axis=-1)
    north = np.stack([-sp * cl, -sp * sl, cp], axis=-1)
    up = np.stack([cp * cl, cp * sl, sp], axis=-1)
    return np.stack([east, north, up], axis=-2)


def apply_rotation(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``R @ v`` for rotations (..., 3, 3) and vectors (..., 3), broadcasting the batch shapes."""
    return np.matmul(R, np.asarray(v)[..., None])[..., 0]


def elevation_azimuth(rx_pos_ecef_m: np.ndarray, sat_pos_ecef_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Elevation and azimuth (radians) of the satellites seen from the receivers.

    Parameters
    ----------
    rx_pos_ecef_m
        (..., 3) receiver positions, m, ECEF (broadcast against the satellites, e.g. (E, 1, 3)).
    sat_pos_ecef_m
        (..., 3) satellite positions, m, ECEF.

    Returns
    -------
    (el_rad, az_rad): elevation above the local WGS-84 horizon; azimuth from north, clockwise, in [0, 2 pi).
    """
    los = line_of_sight(rx_pos_ecef_m, sat_pos_ecef_m)
    return elevation_azimuth_of_los(R_enu_ecef(rx_pos_ecef_m), los)


def elevation_azimuth_of_los(
    R_enu_ecef_rx: np.ndarray, los_ecef: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Elevation and azimuth (radians, as :func:`elevation_azimuth`) of unit lines of sight (..., 3), ECEF,
    given the receivers' ENU rotations (..., 3, 3) from :func:`R_enu_ecef` (broadcast)."""
    enu = apply_rotation(R_enu_ecef_rx, los_ecef)
    el = np.arcsin(np.clip(enu[..., 2], -1.0, 1.0))
    az = np.mod(np.arctan2(enu[..., 0], enu[..., 1]), 2.0 * np.pi)
    return el, az
