"""Non-holonomic factor: Jacobians, arc-geometry oracles, BetweenFactorPose3 reduction, invariance."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from test_factors_tools import (
    N_STATES,
    assert_jacobians_match,
    assert_linearization_matches,
    random_pose,
    random_yaws,
)

from factors import nonholonomic, nonholonomic_factor

XI, XJ, C = 1, 2, 3
NOISE = gtsam.noiseModel.Isotropic.Sigma(1, 0.01)


def values_for(T_i: gtsam.Pose3, T_j: gtsam.Pose3, crab_rad: float) -> gtsam.Values:
    v = gtsam.Values()
    v.insert(XI, T_i)
    v.insert(XJ, T_j)
    v.insert(C, crab_rad)
    return v


def pose_residual(T_i, T_j, crab_rad, jacobians=True):
    """The residual of one pair, its arrays with the pair axis dropped."""
    out = nonholonomic.residual(
        T_i.rotation().matrix()[None],
        T_i.translation()[None],
        T_j.rotation().matrix()[None],
        T_j.translation()[None],
        crab_rad,
        jacobians,
    )
    return tuple(None if a is None else a[0] for a in out)


def states(seed: int):
    """Pose pairs a few metres apart in any attitude (yaw near +-pi included), crab angles to 5 deg."""
    rng = np.random.default_rng(seed)
    for yaw in random_yaws(rng, N_STATES):
        T_i = random_pose(rng, yaw)
        T_j = gtsam.Pose3(random_pose(rng).rotation(), T_i.translation() + rng.normal(0.0, 3.0, 3))
        yield T_i, T_j, rng.uniform(-1.0, 1.0) * np.radians(5.0)


def arc_poses(radius_m: float, turn_rad: float, lever_x_m: float = 0.0, frame_yaw_rad: float = 0.0):
    """Body poses before and after driving forward on a circular arc of the rear axle (``radius_m``,
    ``turn_rad`` left positive, from the origin facing east), for a body origin ``lever_x_m`` ahead of
    the axle and a body frame turned ``frame_yaw_rad`` against the car."""
    r = np.copysign(radius_m, turn_rad)  # the centre is to the left for a left turn
    axle = r * np.array([np.sin(turn_rad), 1.0 - np.cos(turn_rad), 0.0])
    lever = np.array([lever_x_m, 0.0, 0.0])

    def pose(yaw: float, axle_p: np.ndarray) -> gtsam.Pose3:
        return gtsam.Pose3(gtsam.Rot3.Rz(yaw + frame_yaw_rad), axle_p + gtsam.Rot3.Rz(yaw).matrix() @ lever)

    return pose(0.0, np.zeros(3)), pose(turn_rad, axle)


def test_pure_jacobians_match_numerical_derivatives():
    for T_i, T_j, c in states(1):
        e, J_i, J_j, J_c = pose_residual(T_i, T_j, c)
        np.testing.assert_array_equal(pose_residual(T_i, T_j, c, jacobians=False)[0], e)
        assert_jacobians_match(pose_residual, (T_i, T_j, c), (J_i, J_j, J_c))


def test_factor_linearization_matches_finite_differences():
    for T_i, T_j, c in states(2):
        assert_linearization_matches(nonholonomic_factor([XI, XJ], C, NOISE), values_for(T_i, T_j, c))


def test_a_chain_is_the_sum_of_its_pairs():
    rng = np.random.default_rng(6)
    poses = [random_pose(rng)]
    for _ in range(4):
        step = gtsam.Pose3(gtsam.Rot3.Ypr(*rng.normal(0.0, 0.05, 3)), rng.normal([2.0, 0.0, 0.0], 0.1))
        poses.append(poses[-1].compose(step))
    values = gtsam.Values()
    for k, T in enumerate(poses):
        values.insert(10 + k, T)
    values.insert(C, 0.01)
    sigmas = np.array([0.01, 0.02, 0.015, 0.03])
    chain = nonholonomic_factor(range(10, 15), C, gtsam.noiseModel.Diagonal.Sigmas(sigmas))
    pairs = [
        nonholonomic_factor([10 + k, 11 + k], C, gtsam.noiseModel.Isotropic.Sigma(1, sigmas[k]))
        for k in range(4)
    ]
    np.testing.assert_allclose(chain.unwhitenedError(values), [f.unwhitenedError(values)[0] for f in pairs])
    np.testing.assert_allclose(chain.error(values), sum(f.error(values) for f in pairs), rtol=1e-12)
    assert_linearization_matches(chain, values)


@pytest.mark.parametrize(("radius_m", "turn_deg"), [(10.0, 8.0), (5.0, 60.0), (200.0, 0.5), (12.0, -25.0)])
def test_a_constant_curvature_arc_of_the_rear_axle_has_no_lateral_travel(radius_m, turn_deg):
    T_i, T_j = arc_poses(radius_m, np.radians(turn_deg))
    np.testing.assert_allclose(pose_residual(T_i, T_j, 0.0)[0], 0.0, atol=1e-12)


@pytest.mark.parametrize("frame_yaw_deg", [1.0, -2.5])
def test_a_body_frame_turned_against_the_car_travels_at_its_crab_angle(frame_yaw_deg):
    # a VO body frame from a camera whose mounting yaw is off: the car travels at -frame_yaw against it
    T_i, T_j = arc_poses(15.0, np.radians(20.0), frame_yaw_rad=np.radians(frame_yaw_deg))
    np.testing.assert_allclose(pose_residual(T_i, T_j, -np.radians(frame_yaw_deg))[0], 0.0, atol=1e-12)
    # taken as crab-free it shows the chord times the sine of the misalignment
    chord = np.linalg.norm(T_j.translation() - T_i.translation())
    expected = chord * np.cos(np.radians(10.0)) * np.sin(-np.radians(frame_yaw_deg))
    np.testing.assert_allclose(pose_residual(T_i, T_j, 0.0)[0], expected, rtol=1e-9)


def test_a_body_origin_ahead_of_the_axle_shows_its_lever_times_the_sine_of_the_turn():
    # that point moves on a circle at atan(L / R) to body x: the averaged chord's lateral row is L sin(dyaw)
    turn = np.radians(35.0)
    T_i, T_j = arc_poses(8.0, turn, lever_x_m=1.4)
    np.testing.assert_allclose(pose_residual(T_i, T_j, 0.0)[0], 1.4 * np.sin(turn), rtol=1e-9)


def test_without_rotation_it_is_the_lateral_row_of_between_factor_pose3():
    rng = np.random.default_rng(4)
    between = gtsam.BetweenFactorPose3(XI, XJ, gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, 1.0))
    for _ in range(10):
        T_i = random_pose(rng)
        T_j = gtsam.Pose3(T_i.rotation(), T_i.translation() + rng.normal(0.0, 2.0, 3))
        # the twist of a pure translation is that translation in body i
        lateral = between.unwhitenedError(values_for(T_i, T_j, 0.0))[4]
        np.testing.assert_allclose(pose_residual(T_i, T_j, 0.0)[0], lateral, atol=1e-12)


def test_the_residual_does_not_depend_on_where_the_pair_is_in_the_world():
    rng = np.random.default_rng(5)
    for T_i, T_j, c in states(3):
        world = gtsam.Pose3(gtsam.Rot3.Ypr(*rng.uniform(-np.pi, np.pi, 3)), rng.normal(0.0, 100.0, 3))
        np.testing.assert_allclose(
            pose_residual(world.compose(T_i), world.compose(T_j), c)[0],
            pose_residual(T_i, T_j, c)[0],
            atol=1e-9,
        )


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (([XI, XI], C, NOISE), "distinct"),
        (([XI, XJ], -1, NOISE), "crab"),
        (([XI], C, NOISE), "at least two poses"),
        (([XI, XJ], C, gtsam.noiseModel.Isotropic.Sigma(2, 0.01)), "dimension 2"),
        (([XI, XJ], C, 0.01), "noise model"),
    ],
)
def test_bad_keys_and_noise_models_are_refused(args, match):
    with pytest.raises(ValueError, match=match):
        nonholonomic_factor(*args)
