"""The wheel-distance motion prior against closed-form geometry of arcs, slips and turns."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_vo_scenes import body_poses

from dr_fg.vo.config import BundleConfig
from dr_fg.vo.geometry import rotation_aligning
from dr_fg.vo.motion_prior import disagrees, displacement_error_m, on_wheel_path, rotation_deg

CONFIG = BundleConfig()  # 0.1 m or 10 % of the distance; 3 deg + 12 deg per metre


def on_circle(radius_m: float, s_m: np.ndarray) -> np.ndarray:
    """Body poses (N, 4, 4) at arc lengths ``s_m`` along a left-hand circle starting east from the origin."""
    yaw = s_m / radius_m
    p = np.column_stack([radius_m * np.sin(yaw), radius_m * (1.0 - np.cos(yaw)), np.zeros(s_m.size)])
    return body_poses(p, yaw)


@pytest.mark.parametrize("radius_m", [5.0, 12.0, 80.0])
def test_an_arc_misses_the_wheel_displacement_only_by_the_chord_shortening(radius_m):
    T = on_circle(radius_m, np.array([3.0, 5.0]))
    d = 2.0
    # The chord of an arc is along the mean heading, 2 R sin(d / 2R) long.
    chord = 2.0 * radius_m * np.sin(d / (2.0 * radius_m))
    assert displacement_error_m(T[0], T[1], d) == pytest.approx(d - chord, abs=1e-12)
    assert displacement_error_m(T[1], T[0], -d) == pytest.approx(d - chord, abs=1e-12)  # reversing
    assert rotation_deg(T[0], T[1]) == pytest.approx(np.degrees(d / radius_m), abs=1e-9)
    # A 5 m turning circle is about the tightest a car drives: 2 m of it (23 deg) is allowed.
    assert not disagrees(T[0], T[1], d, CONFIG)


def test_side_slip_wrong_distance_and_impossible_turns_disagree():
    T = on_circle(1e6, np.array([0.0, 1.0]))  # straight ahead, 1 m
    slip = T[1].copy()
    slip[:3, 3] += 0.3 * T[1][:3, 1]
    assert displacement_error_m(T[0], slip, 1.0) == pytest.approx(0.3, abs=1e-6)
    assert disagrees(T[0], slip, 1.0, CONFIG)
    assert not disagrees(T[0], T[1], 1.05, CONFIG)  # a 5 % wheel-scale error is tolerated
    assert disagrees(T[0], T[1], 1.2, CONFIG)
    assert disagrees(T[0], T[1], -1.0, CONFIG)  # the wheel says reversing
    half_turn = on_circle(0.5, np.array([0.0, 0.5 * np.pi]))  # 180 deg: the mirrored-pose failure
    assert rotation_deg(half_turn[0], half_turn[1]) == pytest.approx(180.0, abs=1e-6)
    assert disagrees(half_turn[0], half_turn[1], 1.0, CONFIG)
    swing = on_circle(1.0, np.array([0.0, 0.3]))  # 17 deg in 0.3 m; the limit is 3 + 3.6 deg
    assert disagrees(swing[0], swing[1], 0.3, CONFIG)


def test_tolerances_at_a_stop_and_the_slack_factor():
    T = np.tile(np.eye(4), (3, 1, 1))
    T[1, :3, 3] = [0.05, 0.05, 0.0]  # 7 cm of noise while stopped: within the 0.1 m floor
    T[2, :3, 3] = [0.15, 0.0, 0.0]
    d = np.zeros(2)
    np.testing.assert_array_equal(disagrees(T[[0, 0]], T[[1, 2]], d, CONFIG), [False, True])
    np.testing.assert_array_equal(disagrees(T[[0, 0]], T[[1, 2]], d, CONFIG, slack=2.0), [False, False])


def test_on_wheel_path_keeps_the_attitude_and_takes_the_wheel_displacement():
    a, b = on_circle(12.0, np.array([0.0, 1.5]))
    b_off = b.copy()
    b_off[:3, 3] += [0.3, -0.2, 0.1]  # a biased visual position
    placed = on_wheel_path(a, b_off, 1.5)
    np.testing.assert_array_equal(placed[:3, :3], b[:3, :3])
    # On a circle the chord of 1.5 m of arc is 1.5 m along the mean x axis, less the chord shortening
    chord = 2 * 12.0 * np.sin(1.5 / 24.0)
    np.testing.assert_allclose(on_wheel_path(a, b_off, chord)[:3, 3], b[:3, 3], atol=1e-12)
    assert displacement_error_m(a, placed, 1.5) < 1e-12
    assert displacement_error_m(a, on_wheel_path(a, b_off, -0.7), -0.7) < 1e-12  # reversing


def test_rotation_aligning_bearings_matches_scipy_and_recovers_an_exact_rotation():
    rng = np.random.default_rng(4)
    R = Rotation.from_rotvec(rng.normal(0, 0.5, 3)).as_matrix()
    a = rng.normal(size=(40, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    np.testing.assert_allclose(rotation_aligning(a, a @ R.T), R, atol=1e-12)
    noisy = a @ R.T + rng.normal(0, 0.01, a.shape)
    noisy /= np.linalg.norm(noisy, axis=1, keepdims=True)
    scipy_R = Rotation.align_vectors(noisy, a)[0].as_matrix()
    np.testing.assert_allclose(rotation_aligning(a, noisy), scipy_R, atol=1e-9)
    # two bearings related by a reflection only: the result is still a proper rotation
    assert np.linalg.det(rotation_aligning(a[:2], -a[:2])) == pytest.approx(1.0)
