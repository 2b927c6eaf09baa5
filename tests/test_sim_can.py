"""Simulated CAN: wheel-speed scale and resolution, gyro bias, noise and resolution."""

from __future__ import annotations

import numpy as np
import pytest

from dr_fg.sim.can import CanParams, simulate_can
from dr_fg.sim.motion import SpeedParams, drive_route
from dr_fg.sim.route import RouteParams, random_route


@pytest.fixture(scope="module")
def can_and_motion():
    rng = np.random.default_rng(11)
    motion = drive_route(random_route(RouteParams(), rng), SpeedParams(), rng)
    log, truth = simulate_can(1.0e9, motion, CanParams(), np.random.default_rng(5))
    return log, truth, motion


def test_can_timing_and_resolution(can_and_motion):
    log, _, motion = can_and_motion
    assert np.allclose(np.diff(log.t_s), 0.012, atol=1e-6)
    assert log.t_s[0] == 1.0e9 and log.t_s[-1] <= 1.0e9 + motion.duration_s
    q_wheel = 0.01 / 3.6
    assert np.allclose(log.wheel_speed_mps / q_wheel, np.round(log.wheel_speed_mps / q_wheel), atol=1e-6)
    q_gyro = np.radians(0.01)
    assert np.allclose(log.yaw_rate_radps / q_gyro, np.round(log.yaw_rate_radps / q_gyro), atol=1e-6)
    log.check()


def test_wheel_speed_scale_error(can_and_motion):
    log, truth, _ = can_and_motion
    assert 0.01 <= abs(truth.wheel_scale - 1.0) <= 0.04
    assert np.all(log.wheel_speed_mps[truth.speed_mps < 0.01] == 0.0)
    moving = truth.speed_mps > 1.0
    v = truth.speed_mps[moving]
    fitted = np.sum(log.wheel_speed_mps[moving] * v) / np.sum(v**2)
    assert fitted == pytest.approx(truth.wheel_scale, abs=5e-4)
    resid = log.wheel_speed_mps[moving] - truth.wheel_scale * truth.speed_mps[moving]
    assert np.std(resid) == pytest.approx(0.02, rel=0.15)


def test_gyro_bias_and_noise(can_and_motion):
    log, truth, _ = can_and_motion
    bias_deg = np.degrees(truth.gyro_bias_radps)
    assert 0.1 <= abs(bias_deg[0]) <= 0.6
    assert np.ptp(bias_deg) < 0.05  # a slow random walk over the ~2 min drive
    err_deg = np.degrees(log.yaw_rate_radps - truth.yaw_rate_radps)
    assert np.mean(err_deg) == pytest.approx(np.mean(bias_deg), abs=0.005)
    assert np.std(err_deg - bias_deg) == pytest.approx(np.hypot(0.05, 0.01 / np.sqrt(12)), rel=0.1)


def test_gyro_scale_error(can_and_motion):
    """With a scale error the gyro reports (1 + e) times the true rate; the random draws are the same,
    so the only difference from the exact gyro is e times the true rate (within the CAN resolution),
    and a least-squares fit of the bias-free rate against the truth recovers 1 + e."""
    log, truth, motion = can_and_motion
    scaled, truth_s = simulate_can(1.0e9, motion, CanParams(gyro_scale_error=0.01), np.random.default_rng(5))
    assert np.array_equal(truth_s.gyro_bias_radps, truth.gyro_bias_radps)
    diff = scaled.yaw_rate_radps - log.yaw_rate_radps - 0.01 * truth.yaw_rate_radps
    assert np.max(np.abs(diff)) <= np.radians(0.01) + 1e-12
    x = truth.yaw_rate_radps
    fitted = np.sum((scaled.yaw_rate_radps - truth.gyro_bias_radps) * x) / np.sum(x**2)
    assert fitted == pytest.approx(1.01, abs=2e-3)


def test_gyro_scale_error_is_checked_and_recorded():
    from dr_fg.errors import ConfigError
    from dr_fg.sim.scenarios import scenario

    assert scenario("shinjuku", gyro_scale_error=0.01).can.gyro_scale_error == 0.01
    with pytest.raises(ConfigError, match="gyro_scale_error"):
        scenario("shinjuku", gyro_scale_error=0.5)
