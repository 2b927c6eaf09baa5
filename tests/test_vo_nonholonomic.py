"""The bundle's non-holonomic constraint: the factor against closed forms, and what it does to the VO."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from test_vo_bundle import K, observe
from test_vo_scenes import T_BODY_CAMERA, body_poses, curved_path

from dr_fg.frames import rot_zyx
from dr_fg.vo.bundle import FREE_SIGMA, SlidingWindowBundle, nonholonomic_factor
from dr_fg.vo.config import BundleConfig


def pose(R: np.ndarray, p) -> gtsam.Pose3:
    return gtsam.Pose3(gtsam.Rot3(R), np.asarray(p, dtype=float))


def arc_pose(radius_m: float, turn_rad: float, lever_x_m: float = 0.0) -> gtsam.Pose3:
    """Body pose after driving forward on a circular arc of ``radius_m`` through ``turn_rad`` (left
    positive) from the origin facing east, for a body origin ``lever_x_m`` ahead of the rear axle (the
    point that follows the arc)."""
    r = np.copysign(radius_m, turn_rad)  # signed radius: the centre is to the left for a left turn
    axle = r * np.array([np.sin(turn_rad), 1.0 - np.cos(turn_rad), 0.0])
    R = rot_zyx(turn_rad, 0.0, 0.0)
    start = np.array([lever_x_m, 0.0, 0.0])
    return pose(R, axle + R @ np.array([lever_x_m, 0.0, 0.0]) - start)


def error(factor: gtsam.BetweenFactorPose3, Ti: gtsam.Pose3, Tj: gtsam.Pose3) -> np.ndarray:
    values = gtsam.Values()
    values.insert(factor.keys()[0], Ti)
    values.insert(factor.keys()[1], Tj)
    return factor.unwhitenedError(values)


@pytest.mark.parametrize(("radius_m", "turn_deg"), [(10.0, 8.0), (5.0, 30.0), (200.0, 0.5), (12.0, -15.0)])
def test_a_constant_curvature_arc_of_the_rear_axle_satisfies_it_exactly(radius_m, turn_deg):
    f = nonholonomic_factor(1, 2, 0.01)
    e = error(f, gtsam.Pose3(), arc_pose(radius_m, np.radians(turn_deg)))
    np.testing.assert_allclose(e[4:], 0.0, atol=1e-12)
    # the free rows hold the arc's turn and length
    np.testing.assert_allclose(e[2], np.radians(turn_deg), atol=1e-12)
    np.testing.assert_allclose(e[3], radius_m * abs(np.radians(turn_deg)), rtol=1e-12)


def test_a_step_without_rotation_reduces_to_its_offset():
    f = nonholonomic_factor(1, 2, 0.01)
    e = error(f, gtsam.Pose3(), pose(np.eye(3), [2.0, 0.07, -0.03]))
    np.testing.assert_allclose(e[3:], [2.0, 0.07, -0.03], atol=1e-12)


def test_a_body_origin_ahead_of_the_axle_shows_its_lever_times_the_turn():
    # its body velocity is (v, L * yaw rate, 0), constant over the arc: v_y = L * dyaw
    turn = np.radians(20.0)
    e = error(nonholonomic_factor(1, 2, 0.01), gtsam.Pose3(), arc_pose(8.0, turn, lever_x_m=1.4))
    np.testing.assert_allclose(e[4], 1.4 * turn, rtol=1e-9)


def test_the_error_does_not_depend_on_where_the_pair_is_in_the_world():
    rng = np.random.default_rng(5)
    Ti = pose(rot_zyx(0.3, 0.02, -0.01), [3.0, -1.0, 0.5])
    Tj = Ti.compose(pose(rot_zyx(0.1, 0.01, 0.005), [2.5, 0.04, 0.02]))
    f = nonholonomic_factor(1, 2, 0.01)
    world = pose(rot_zyx(*rng.uniform(-np.pi, np.pi, 3)), rng.normal(0.0, 100.0, 3))
    np.testing.assert_allclose(error(f, world.compose(Ti), world.compose(Tj)), error(f, Ti, Tj), atol=1e-9)


def test_only_the_lateral_row_carries_weight():
    # a pitched body driving level (suspension pitch) has a vertical twist row, which must cost nothing
    f = nonholonomic_factor(1, 2, 0.02)
    Ti = pose(rot_zyx(0.0, np.radians(0.5), 0.0), [0.0, 0.0, 0.0])
    Tj = pose(rot_zyx(0.2, np.radians(0.5), 0.0), [5.0, 0.06, 0.0])
    values = gtsam.Values()
    values.insert(1, Ti)
    values.insert(2, Tj)
    e = error(f, Ti, Tj)
    free = np.delete(e, 4)
    assert abs(e[5]) > 0.04  # 5 m at 0.5 deg of pitch
    expected = 0.5 * (np.sum((free / FREE_SIGMA) ** 2) + (e[4] / 0.02) ** 2)
    np.testing.assert_allclose(f.error(values), expected, rtol=1e-12)
    assert np.sum((free / FREE_SIGMA) ** 2) < 1e-6 * (e[4] / 0.02) ** 2


@pytest.mark.parametrize("sigma_m", [0.0, -0.01, np.nan, np.inf])
def test_a_sigma_that_is_not_positive_and_finite_is_refused(sigma_m):
    with pytest.raises(ValueError, match="non-holonomic sigma"):
        nonholonomic_factor(1, 2, sigma_m)


def lateral_rms_m(turn_deg: float, nonholonomic: bool, seed: int = 0) -> float:
    """RMS lateral position error (m, in the true body frame) of 40 keyframes 1.5 m apart along a street
    with a ``turn_deg`` turn, from exact projections plus 0.5 px noise."""
    rng = np.random.default_rng(seed)
    s = np.arange(40) * 1.5
    p, yaw = curved_path(s, 20.0, 25.0, turn_deg)
    T = body_poses(p, yaw)
    along = rng.uniform(-5.0, s[-1] + 80.0, 1500)
    q, qyaw = curved_path(along, 20.0, 25.0, turn_deg)
    side = rng.choice([-1.0, 1.0], along.size) * rng.uniform(6.0, 15.0, along.size)
    height = rng.uniform(0.0, 30.0, along.size)
    pts = np.column_stack([q[:, 0] - np.sin(qyaw) * side, q[:, 1] + np.cos(qyaw) * side, height])
    ba = SlidingWindowBundle(K, T_BODY_CAMERA, T[0], BundleConfig(nonholonomic=nonholonomic))
    for k in range(s.size):
        ids, px = observe(T[k], pts, rng, 0.5)
        ba.add_keyframe(k, ids, px, s[k] - s[k - 1] if k else 0.0)
    _, T_est = ba.keyframe_poses()
    lateral = np.einsum("ni,ni->n", T_est[:, :3, 3] - T[:, :3, 3], T[:, :3, 1])
    return float(np.sqrt(np.mean(lateral**2)))


@pytest.mark.parametrize("turn_deg", [0.0, 30.0])
def test_the_constraint_removes_most_of_the_lateral_wander_and_does_not_bias_a_turn(turn_deg):
    free = lateral_rms_m(turn_deg, False)
    held = lateral_rms_m(turn_deg, True)
    assert held < 0.02
    assert held < 0.8 * free, (held, free)
