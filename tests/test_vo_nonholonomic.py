"""The bundle's non-holonomic constraint (factors.nonholonomic_factor) on synthetic streets: what it does
to the keyframes' lateral wander, in a turn, and with a camera whose mounting yaw is off."""

from __future__ import annotations

import numpy as np
import pytest
from test_vo_bundle import K, observe
from test_vo_scenes import T_BODY_CAMERA, body_poses, curved_path

from dr_fg.frames import rot_zyx
from dr_fg.vo.bundle import SlidingWindowBundle
from dr_fg.vo.config import BundleConfig


def street_run(turn_deg: float, config: BundleConfig, mount_yaw_deg: float = 0.0, seed: int = 0):
    """40 keyframes 1.5 m apart along a street with a ``turn_deg`` turn, observed through the true
    camera mounting with 0.5 px noise and adjusted with the mounting yawed by ``mount_yaw_deg``.

    Returns the RMS lateral error (m, in the true body frame) of the keyframe positions after the yaw
    about the first position that fits them best (a misaligned mounting turns the whole trajectory
    about its start), and the bundle.
    """
    rng = np.random.default_rng(seed)
    s = np.arange(40) * 1.5
    p, yaw = curved_path(s, 20.0, 25.0, turn_deg)
    T = body_poses(p, yaw)
    along = rng.uniform(-5.0, s[-1] + 80.0, 1500)
    q, qyaw = curved_path(along, 20.0, 25.0, turn_deg)
    side = rng.choice([-1.0, 1.0], along.size) * rng.uniform(6.0, 15.0, along.size)
    height = rng.uniform(0.0, 30.0, along.size)
    pts = np.column_stack([q[:, 0] - np.sin(qyaw) * side, q[:, 1] + np.cos(qyaw) * side, height])
    mounting = T_BODY_CAMERA.copy()
    mounting[:3, :3] = rot_zyx(np.radians(mount_yaw_deg), 0.0, 0.0) @ T_BODY_CAMERA[:3, :3]
    ba = SlidingWindowBundle(K, mounting, T[0], config)
    for k in range(s.size):
        ids, px = observe(T[k], pts, rng, 0.5)
        ba.add_keyframe(k, ids, px, s[k] - s[k - 1] if k else 0.0)
    _, T_est = ba.keyframe_poses()
    est, true = T_est[:, :2, 3] - T_est[0, :2, 3], T[:, :2, 3] - T[0, :2, 3]
    a = np.arctan2(np.sum(est[:, 0] * true[:, 1] - est[:, 1] * true[:, 0]), np.sum(est * true))
    aligned = est @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
    lateral = np.einsum("ni,ni->n", aligned - true, T[:, :2, 1])
    return float(np.sqrt(np.mean(lateral**2))), ba


@pytest.mark.parametrize("turn_deg", [0.0, 30.0])
def test_the_constraint_removes_most_of_the_lateral_wander_and_does_not_bias_a_turn(turn_deg):
    free, _ = street_run(turn_deg, BundleConfig(nonholonomic=False))
    held, ba = street_run(turn_deg, BundleConfig(nonholonomic=True))
    assert held < 0.02
    assert held < 0.8 * free, (held, free)
    assert abs(np.degrees(ba.crab_rad)) < 0.1


def test_a_camera_mounted_1_deg_off_is_taken_up_by_the_crab_angle():
    held, ba = street_run(30.0, BundleConfig(nonholonomic=True), mount_yaw_deg=1.0)
    # T_body_camera says the camera looks 1 deg left of where it does: body x is 1 deg right of the
    # car's axis, and the body poses travel at +1 deg against it
    np.testing.assert_allclose(np.degrees(ba.crab_rad), 1.0, atol=0.15)
    free, _ = street_run(30.0, BundleConfig(nonholonomic=False), mount_yaw_deg=1.0)
    assert held < 0.02 and held < free, (held, free)
    # a constraint held along body x (the crab angle kept at 0) fights the images instead
    along_x, _ = street_run(30.0, BundleConfig(nonholonomic=True, crab_walk_deg=1e-6), mount_yaw_deg=1.0)
    assert along_x > 2.0 * held, (along_x, held)
