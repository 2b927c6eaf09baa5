"""Frame conversions: WGS-84 geodetic, ECEF, local ENU, and the body attitude convention.

Attitude is ``R_enu_body = Rz(yaw) Ry(pitch) Rx(roll)``; yaw is the body x axis from east,
counter-clockwise positive (REP-103 axes: x forward, y left, z up).
"""

from __future__ import annotations

import numpy as np
import pymap3d

from dr_fg.io.containers import Origin


def R_ecef_enu(lat_deg: float, lon_deg: float) -> np.ndarray:
    """Rotation (3, 3) whose columns are the east, north and up unit vectors in ECEF."""
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    sl, cl, sp, cp = np.sin(lon), np.cos(lon), np.sin(lat), np.cos(lat)
    return np.array([[-sl, -sp * cl, cp * cl], [cl, -sp * sl, cp * sl], [0.0, cp, sp]])


def ecef_to_enu(p_ecef_m: np.ndarray, origin: Origin) -> np.ndarray:
    """ECEF positions (..., 3) in metres to ENU (..., 3) about ``origin``."""
    p = np.asarray(p_ecef_m, dtype=float)
    e, n, u = pymap3d.ecef2enu(
        p[..., 0], p[..., 1], p[..., 2], origin.lat_deg, origin.lon_deg, origin.height_m
    )
    return np.stack([e, n, u], axis=-1)


def enu_to_ecef(p_enu_m: np.ndarray, origin: Origin) -> np.ndarray:
    """ENU positions (..., 3) about ``origin`` to ECEF (..., 3), metres."""
    p = np.asarray(p_enu_m, dtype=float)
    x, y, z = pymap3d.enu2ecef(
        p[..., 0], p[..., 1], p[..., 2], origin.lat_deg, origin.lon_deg, origin.height_m
    )
    return np.stack([x, y, z], axis=-1)


def lla_to_enu(lat_deg, lon_deg, height_m, origin: Origin) -> np.ndarray:
    """Geodetic coordinates (arrays, degrees and metres) to ENU (N, 3) about ``origin``."""
    e, n, u = pymap3d.geodetic2enu(
        lat_deg, lon_deg, height_m, origin.lat_deg, origin.lon_deg, origin.height_m
    )
    return np.stack([np.asarray(e), np.asarray(n), np.asarray(u)], axis=-1)


def enu_to_lla(p_enu_m: np.ndarray, origin: Origin) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ENU (..., 3) about ``origin`` to geodetic (lat_deg, lon_deg, height_m)."""
    p = np.asarray(p_enu_m, dtype=float)
    return pymap3d.enu2geodetic(
        p[..., 0], p[..., 1], p[..., 2], origin.lat_deg, origin.lon_deg, origin.height_m
    )


def rot_zyx(yaw_rad, pitch_rad, roll_rad) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` for arrays of angles: returns (..., 3, 3)."""
    y, p, r = (np.asarray(a, dtype=float) for a in (yaw_rad, pitch_rad, roll_rad))
    cy, sy, cp, sp, cr, sr = np.cos(y), np.sin(y), np.cos(p), np.sin(p), np.cos(r), np.sin(r)
    R = np.empty(np.broadcast(y, p, r).shape + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def yaw_pitch_roll(R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`rot_zyx` for (..., 3, 3) rotations: (yaw, pitch, roll) in radians."""
    R = np.asarray(R, dtype=float)
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    pitch = -np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0))
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    return yaw, pitch, roll


def rotation_angle_rad(R: np.ndarray) -> np.ndarray:
    """Angle of (..., 3, 3) rotations about their axes, rad in [0, pi]."""
    R = np.asarray(R, dtype=float)
    return np.arccos(np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0))


def mounting_change(T_prior: np.ndarray, T_est: np.ndarray) -> dict:
    """A body-to-camera mounting found by an estimator against the dataset's (both (4, 4)
    ``T_body_camera``), JSON-ready: the estimate (row-major), the angle of the rotation between them
    (deg), its yaw about body z with ``R_est = Rz(yaw) ... R_prior`` (deg; a VO's crab angle is that with
    the opposite sign) and the lever arm's change (m)."""
    D = T_est[:3, :3] @ T_prior[:3, :3].T
    return {
        "T_body_camera": T_est.tolist(),
        "mounting_rotation_change_deg": float(np.degrees(rotation_angle_rad(D))),
        "mounting_yaw_change_deg": float(np.degrees(yaw_pitch_roll(D)[0])),
        "mounting_lever_change_m": float(np.linalg.norm(T_est[:3, 3] - T_prior[:3, 3])),
    }


def wrap_angle(a):
    """Wrap angles (radians) into [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi
