"""Gyro propagation factor: Jacobians, Rot3.ypr and planar-motion oracles, angle-wrap invariance."""

from __future__ import annotations

from functools import partial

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

import factors
from factors import gyro

XI, XJ, B = 1, 2, 3


def values_for(T_i, T_j, bias):
    v = gtsam.Values()
    v.insert(XI, T_i)
    v.insert(XJ, T_j)
    v.insert(B, bias)
    return v


def wrap(a):
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def states(seed: int):
    """Pose pairs with yaw near +-pi, pitch to 20 deg, a small yaw change, bias and step."""
    rng = np.random.default_rng(seed)
    for yaw in random_yaws(rng, N_STATES):
        T_i = random_pose(rng, yaw)
        ypr_i = T_i.rotation().ypr()
        turn = rng.normal(0.0, 0.3)
        T_j = gtsam.Pose3(
            gtsam.Rot3.Ypr(
                ypr_i[0] + turn, ypr_i[1] + rng.normal(0.0, 0.02), ypr_i[2] + rng.normal(0.0, 0.02)
            ),
            rng.normal(0.0, 50.0, 3),
        )
        dt = rng.uniform(0.01, 1.0)
        bias = rng.normal(0.0, 0.02)
        yield T_i, T_j, bias, turn + rng.normal(0.0, 0.05), dt


def pose_residual(meas, T_i, T_j, bias, jacobians=True):
    return gyro.residual(meas, T_i.rotation().matrix(), T_j.rotation().matrix(), bias, jacobians)


def test_pure_jacobians_match_numerical_derivatives():
    for T_i, T_j, b, dpsi, dt in states(1):
        residual = partial(pose_residual, gyro.measurement(dpsi, dt))
        e, J_i, J_j, J_b = residual(T_i, T_j, b)
        np.testing.assert_array_equal(residual(T_i, T_j, b, jacobians=False)[0], e)
        assert_jacobians_match(residual, (T_i, T_j, b), (J_i, J_j, J_b))


def test_factor_linearization_matches_finite_differences():
    noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.001, 0.02, 0.02]))
    for T_i, T_j, b, dpsi, dt in states(2):
        f = factors.gyro_propagation_factor(XI, XJ, B, dpsi, dt, noise)
        assert_linearization_matches(f, values_for(T_i, T_j, b))


def test_residual_matches_gtsam_yaw_pitch_roll():
    """Independent angles: gtsam's Rot3.ypr() (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    noise = gtsam.noiseModel.Unit.Create(3)
    for T_i, T_j, b, dpsi, dt in states(3):
        e = factors.gyro_propagation_factor(XI, XJ, B, dpsi, dt, noise).unwhitenedError(
            values_for(T_i, T_j, b)
        )
        yi, pi, ri = T_i.rotation().ypr()
        yj, pj, rj = T_j.rotation().ypr()
        np.testing.assert_allclose(e, [wrap(yj - yi - (dpsi - b * dt)), pj - pi, wrap(rj - ri)], atol=1e-9)


def test_zero_residual_on_consistent_planar_motion():
    """A simulated planar drive with a biased gyro: the integrated biased rates explain every yaw change."""
    rng = np.random.default_rng(4)
    bias, dt = np.radians(0.5), 0.05
    yaw_rate = 0.1 + np.convolve(rng.normal(0.0, 0.3, 400), np.ones(20) / 20.0, mode="same")
    yaw = np.pi - 0.5 + np.concatenate([[0.0], np.cumsum(yaw_rate * dt)])
    poses = [gtsam.Pose3(gtsam.Rot3.Ypr(y, 0.0, 0.0), np.zeros(3)) for y in yaw]
    noise = gtsam.noiseModel.Unit.Create(3)
    for k, w in enumerate(yaw_rate):
        f = factors.gyro_propagation_factor(XI, XJ, B, (w + bias) * dt, dt, noise)
        np.testing.assert_allclose(
            f.unwhitenedError(values_for(poses[k], poses[k + 1], bias)), 0.0, atol=1e-12
        )
    assert np.ptp(wrap(yaw)) > np.pi  # the drive crosses the +-pi seam, where wrapping matters


def test_a_full_turn_changes_nothing():
    """Adding 2 pi to a pose's yaw or to the measured yaw change leaves residual and Jacobians alone."""
    noise = gtsam.noiseModel.Isotropic.Sigma(3, 0.01)
    for T_i, T_j, b, dpsi, dt in states(5):
        yj, pj, rj = T_j.rotation().ypr()
        T_j_turned = gtsam.Pose3(gtsam.Rot3.Ypr(yj + 2.0 * np.pi, pj, rj), T_j.translation())
        A, b_vec = (
            factors.gyro_propagation_factor(XI, XJ, B, dpsi, dt, noise)
            .linearize(values_for(T_i, T_j, b))
            .jacobian()
        )
        for f, vals in [
            (
                factors.gyro_propagation_factor(XI, XJ, B, dpsi + 2.0 * np.pi, dt, noise),
                values_for(T_i, T_j, b),
            ),
            (factors.gyro_propagation_factor(XI, XJ, B, dpsi, dt, noise), values_for(T_i, T_j_turned, b)),
        ]:
            A2, b2 = f.linearize(vals).jacobian()
            np.testing.assert_allclose(b2, b_vec, atol=1e-7)
            np.testing.assert_allclose(A2, A, atol=1e-8)


G = 4


def scaled_values(T_i, T_j, bias, g):
    v = values_for(T_i, T_j, bias)
    v.insert(G, g)
    return v


def scaled_residual(meas, T_i, T_j, bias, g, jacobians=True):
    """The residual with its scale-correction Jacobian appended (``meas.J_scale``)."""
    e, J_i, J_j, J_b = gyro.residual(
        meas, T_i.rotation().matrix(), T_j.rotation().matrix(), bias, jacobians, g
    )
    return e, J_i, J_j, J_b, meas.J_scale if jacobians else None


def test_scale_correction_jacobians_and_linearization():
    noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.001, 0.02, 0.02]))
    rng = np.random.default_rng(6)
    for T_i, T_j, b, dpsi, dt in states(6):
        g = rng.normal(0.0, 0.02)
        meas = gyro.measurement(dpsi, dt)

        residual = partial(scaled_residual, meas)
        e, J_i, J_j, J_b, J_g = residual(T_i, T_j, b, g)
        assert_jacobians_match(residual, (T_i, T_j, b, g), (J_i, J_j, J_b, J_g))
        f = factors.gyro_propagation_factor(XI, XJ, B, dpsi, dt, noise, scale_i=G)
        assert_linearization_matches(f, scaled_values(T_i, T_j, b, g))


def test_scale_correction_matches_scaled_rate_and_reduces_to_plain():
    """Independent form: the yaw row is the yaw change minus (1 + G) dpsi - B dt; at G = 0 the 4-key
    factor is the 3-key one, and a gyro reading 1 % high is explained exactly by G = 1/1.01 - 1."""
    noise = gtsam.noiseModel.Unit.Create(3)
    for T_i, T_j, b, dpsi, dt in states(7):
        plain = factors.gyro_propagation_factor(XI, XJ, B, dpsi, dt, noise)
        scaled = factors.gyro_propagation_factor(XI, XJ, B, dpsi, dt, noise, scale_i=G)
        np.testing.assert_allclose(
            scaled.unwhitenedError(scaled_values(T_i, T_j, b, 0.0)),
            plain.unwhitenedError(values_for(T_i, T_j, b)),
            atol=1e-12,
        )
        g = 0.013
        yi, pi, ri = T_i.rotation().ypr()
        yj, pj, rj = T_j.rotation().ypr()
        np.testing.assert_allclose(
            scaled.unwhitenedError(scaled_values(T_i, T_j, b, g)),
            [wrap(yj - yi - ((1 + g) * dpsi - b * dt)), pj - pi, wrap(rj - ri)],
            atol=1e-9,
        )
    yaw0, turn, dt = 3.0, 1.2, 0.5
    T_i = gtsam.Pose3(gtsam.Rot3.Ypr(yaw0, 0.0, 0.0), np.zeros(3))
    T_j = gtsam.Pose3(gtsam.Rot3.Ypr(yaw0 + turn, 0.0, 0.0), np.zeros(3))
    f = factors.gyro_propagation_factor(XI, XJ, B, 1.01 * turn, dt, noise, scale_i=G)
    np.testing.assert_allclose(f.unwhitenedError(scaled_values(T_i, T_j, 0.0, 1 / 1.01 - 1)), 0.0, atol=1e-12)
    assert abs(f.unwhitenedError(scaled_values(T_i, T_j, 0.0, 0.0))[0]) > 0.01


def test_scale_key_must_be_distinct():
    noise = gtsam.noiseModel.Unit.Create(3)
    for bad in (B, XI, -1):
        with pytest.raises(ValueError):
            factors.gyro_propagation_factor(XI, XJ, B, 0.1, 0.1, noise, scale_i=bad)
