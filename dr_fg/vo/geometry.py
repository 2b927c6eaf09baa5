"""Vectorised multi-view geometry used by the bundle adjustment: projection, triangulation, ray angles.

Poses are 4x4 homogeneous transforms ``T_a_b`` that map points in frame ``b`` into frame ``a``. The world
frame is the VO's own (ENU-aligned at the initial body pose); cameras follow OpenCV (x right, y down,
z along the optical axis). Pixel coordinates are undistorted pixels of a pinhole camera ``K``.
"""

from __future__ import annotations

import numpy as np


def invert(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4)."""
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def to_camera(T_camera_world: np.ndarray, p_world_m: np.ndarray) -> np.ndarray:
    """Points (N, 3) in the world into their cameras: ``T_camera_world`` (N, 4, 4) -> (N, 3), metres."""
    return np.einsum("nij,nj->ni", T_camera_world[:, :3, :3], p_world_m) + T_camera_world[:, :3, 3]


def project(K: np.ndarray, p_camera_m: np.ndarray) -> np.ndarray:
    """Pinhole projection of camera-frame points (N, 3) to pixels (N, 2); z <= 0 gives NaN."""
    z = p_camera_m[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.where(z > 0, p_camera_m[:, 0] / z, np.nan)
        y = np.where(z > 0, p_camera_m[:, 1] / z, np.nan)
    return np.stack([K[0, 0] * x + K[0, 1] * y + K[0, 2], K[1, 1] * y + K[1, 2]], axis=1)


def bearings(K: np.ndarray, px: np.ndarray) -> np.ndarray:
    """Unit bearing vectors (N, 3) in the camera frame for undistorted pixels (N, 2)."""
    y = (px[:, 1] - K[1, 2]) / K[1, 1]
    x = (px[:, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
    b = np.stack([x, y, np.ones_like(x)], axis=1)
    return b / np.linalg.norm(b, axis=1, keepdims=True)


def rotation_aligning(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation R (3, 3) minimising sum |R a_i - b_i|^2 over unit vectors a, b (N, 3), N >= 2 and not
    all parallel (Kabsch / Wahba, by SVD)."""
    U, _, Vt = np.linalg.svd(a.T @ b)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    return Vt.T @ D @ U.T


def triangulate_two_view(
    K: np.ndarray,
    T_camera_world_a: np.ndarray,
    px_a: np.ndarray,
    T_camera_world_b: np.ndarray,
    px_b: np.ndarray,
) -> np.ndarray:
    """Linear (DLT) triangulation of N points, each seen by its own pair of cameras.

    Parameters
    ----------
    K : (3, 3) pinhole intrinsics, pixels.
    T_camera_world_a, T_camera_world_b : (N, 4, 4) world-to-camera transforms of the two views.
    px_a, px_b : (N, 2) undistorted pixel observations in the two views.

    Returns
    -------
    (N, 3) world points, metres (NaN where the two rays are parallel).
    """
    Kinv = np.linalg.inv(K)

    def rows(T: np.ndarray, px: np.ndarray) -> np.ndarray:
        xn = np.einsum("ij,nj->ni", Kinv, np.column_stack([px, np.ones(len(px))]))
        P = T[:, :3, :]
        return np.stack([xn[:, 0, None] * P[:, 2] - P[:, 0], xn[:, 1, None] * P[:, 2] - P[:, 1]], axis=1)

    A = np.concatenate([rows(T_camera_world_a, px_a), rows(T_camera_world_b, px_b)], axis=1)
    _, _, Vt = np.linalg.svd(A)
    X = Vt[:, -1, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        p = X[:, :3] / X[:, 3:4]
    p[np.abs(X[:, 3]) < 1e-12] = np.nan
    return p


def ray_angle_rad(
    K: np.ndarray,
    T_world_camera_a: np.ndarray,
    px_a: np.ndarray,
    T_world_camera_b: np.ndarray,
    px_b: np.ndarray,
) -> np.ndarray:
    """Angle (N,) in radians between the world rays of two observations of each point."""
    ra = np.einsum("nij,nj->ni", T_world_camera_a[:, :3, :3], bearings(K, px_a))
    rb = np.einsum("nij,nj->ni", T_world_camera_b[:, :3, :3], bearings(K, px_b))
    return np.arccos(np.clip(np.sum(ra * rb, axis=1), -1.0, 1.0))
