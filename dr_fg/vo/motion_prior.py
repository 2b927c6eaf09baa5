"""Wheel-odometry motion prior that every new visual-odometry pose must agree with.

A road vehicle moves along its own x axis (no side slip at the speeds of urban driving). Between two body
poses a and b the displacement is then the signed wheel distance d along the mean of the two body x axes
(exactly the chord of an arc of constant curvature), and the attitude turns by no more than the tightest
turning circle allows over d. A pose from PnP, the essential matrix or the bundle adjustment that
disagrees by far with this is an outlier (a mirrored PnP solution, a diverged optimisation), whatever its
reprojection error says. No gyro is used: the prior is the wheel distance and the vehicle's kinematics.

Poses are ``T_world_body`` (..., 4, 4) in the VO's world frame; distances in metres, angles in degrees.
"""

from __future__ import annotations

import numpy as np

from dr_fg.vo.config import BundleConfig


def displacement_error_m(T_world_body_a: np.ndarray, T_world_body_b: np.ndarray, distance_m) -> np.ndarray:
    """Distance (...,) in metres between the displacement a -> b and the wheel displacement, ``distance_m``
    (signed, negative when reversing) along the mean body x axis of a and b."""
    x = T_world_body_a[..., :3, 0] + T_world_body_b[..., :3, 0]
    norm = np.linalg.norm(x, axis=-1, keepdims=True)
    # Opposite x axes (a half turn) have no mean direction: any displacement disagrees then.
    x = np.where(norm > 1e-9, x / np.maximum(norm, 1e-9), np.nan)
    step = T_world_body_b[..., :3, 3] - T_world_body_a[..., :3, 3]
    return np.linalg.norm(step - np.asarray(distance_m, dtype=float)[..., None] * x, axis=-1)


def rotation_deg(T_world_body_a: np.ndarray, T_world_body_b: np.ndarray) -> np.ndarray:
    """Angle (...,) in degrees of the attitude change from a to b."""
    R = np.einsum("...ji,...jk->...ik", T_world_body_a[..., :3, :3], T_world_body_b[..., :3, :3])
    c = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def on_wheel_path(T_world_body_a: np.ndarray, T_world_body_b: np.ndarray, distance_m: float) -> np.ndarray:
    """Pose (4, 4) with b's attitude at the wheel displacement from a: ``distance_m`` (signed, m) along
    the mean body x axis of a and b."""
    x = T_world_body_a[:3, 0] + T_world_body_b[:3, 0]
    out = T_world_body_b.copy()
    out[:3, 3] = T_world_body_a[:3, 3] + distance_m * x / np.linalg.norm(x)
    return out


def turns_too_far(
    T_world_body_a: np.ndarray,
    T_world_body_b: np.ndarray,
    distance_m,
    config: BundleConfig,
    slack: float = 1.0,
) -> np.ndarray:
    """True (...,) where the attitude turns from a to b by more than ``slack * (prior_rotation_floor_deg +
    prior_turn_deg_per_m * |d|)``: more than the tightest turning circle allows over the wheel distance."""
    d = np.abs(np.asarray(distance_m, dtype=float))
    tol_deg = slack * (config.prior_rotation_floor_deg + config.prior_turn_deg_per_m * d)
    return ~(rotation_deg(T_world_body_a, T_world_body_b) <= tol_deg)


def misses_wheel(
    T_world_body_a: np.ndarray,
    T_world_body_b: np.ndarray,
    distance_m,
    config: BundleConfig,
    slack: float = 1.0,
) -> np.ndarray:
    """True (...,) where the displacement a -> b misses the wheel displacement by more than ``slack *
    max(prior_distance_floor_m, prior_distance_ratio * |d|)``."""
    d = np.abs(np.asarray(distance_m, dtype=float))
    tol_m = slack * np.maximum(config.prior_distance_floor_m, config.prior_distance_ratio * d)
    return ~(displacement_error_m(T_world_body_a, T_world_body_b, distance_m) <= tol_m)


def disagrees(
    T_world_body_a: np.ndarray,
    T_world_body_b: np.ndarray,
    distance_m,
    config: BundleConfig,
    slack: float = 1.0,
) -> np.ndarray:
    """True (...,) where the motion a -> b contradicts the wheel distance ``distance_m`` (m): its
    displacement misses the wheel displacement by more than ``slack * max(prior_distance_floor_m,
    prior_distance_ratio * |d|)``, or its attitude turns by more than ``slack *
    (prior_rotation_floor_deg + prior_turn_deg_per_m * |d|)``."""
    args = (T_world_body_a, T_world_body_b, distance_m, config, slack)
    return misses_wheel(*args) | turns_too_far(*args)
