"""Wheel + gyro dead reckoning: analytic circles, calibration inputs, and the smartLoc Berlin drive."""

from __future__ import annotations

import numpy as np
import pymap3d
import pytest
from conftest import shared_path

from dr_fg.errors import DataError
from dr_fg.evaluate import evaluate_trajectory
from dr_fg.frames import wrap_angle
from dr_fg.staged.calibration import GyroBiasConfig, fit_gyro_bias, fit_wheel_scale
from dr_fg.staged.dead_reckoning import calibrated_yaw_rate, dead_reckon, gyro_heading_at, integrate_yaw_rate
from dr_fg.staged.gyro_bias import standstill_hold, standstill_mask
from dr_fg.trajectory import Trajectory


def circle(t, speed, rate, yaw0, p0):
    """Exact pose on a circle driven at constant speed and yaw rate."""
    yaw = yaw0 + rate * (t - t[0])
    r = speed / rate
    p = np.column_stack([p0[0] + r * (np.sin(yaw) - np.sin(yaw0)), p0[1] - r * (np.cos(yaw) - np.cos(yaw0))])
    return p, yaw


def test_constant_speed_and_rate_drive_the_exact_circle():
    t = 500.0 + np.arange(0.0, 60.0, 0.01)
    speed, rate, yaw0, p0 = 9.0, 0.2, 1.0, (3.0, -4.0, 1.5)
    dr = dead_reckon(t, np.full(t.size, speed), np.full(t.size, rate), p0_enu_m=p0, yaw0_rad=yaw0)
    p, yaw = circle(t, speed, rate, yaw0, p0)
    # the midpoint step is the chord shortened by (rate dt)^2 / 24: 1.7e-7 of 540 m
    assert np.abs(dr.p_enu_m[:, :2] - p).max() < 2e-4
    assert np.allclose(dr.p_enu_m[:, 2], 1.5)
    assert np.abs(wrap_angle(dr.yaw_rad - yaw)).max() < 1e-10
    dr.check()


def test_scale_and_bias_correct_the_raw_can():
    t = np.arange(0.0, 30.0, 0.01)
    scale, bias = 1.04, 0.013
    p, yaw = circle(t, 8.0, -0.1, 0.0, (0.0, 0.0))
    raw_speed = np.full(t.size, 8.0 / scale)
    raw_rate = np.full(t.size, -0.1 + bias)
    dr = dead_reckon(t, raw_speed, raw_rate, p0_enu_m=(0.0, 0.0), yaw0_rad=0.0, scale=scale, bias_radps=bias)
    assert np.abs(dr.p_enu_m[:, :2] - p).max() < 1e-4
    # time-varying inputs (an online calibration) are taken sample by sample
    dr2 = dead_reckon(
        t,
        raw_speed,
        raw_rate,
        p0_enu_m=(0.0, 0.0),
        yaw0_rad=0.0,
        scale=np.full(t.size, scale),
        bias_radps=np.full(t.size, bias),
    )
    assert np.array_equal(dr2.p_enu_m, dr.p_enu_m)
    raw = dead_reckon(t, raw_speed, raw_rate, p0_enu_m=(0.0, 0.0), yaw0_rad=0.0)
    assert np.abs(raw.p_enu_m[:, :2] - p).max() > 5.0


def test_gyro_heading_is_the_trapezoid_integral():
    t = np.array([0.0, 0.5, 1.5, 3.0])
    rate = 0.2 + 0.1 * t  # linear: the trapezoid rule is exact
    h = integrate_yaw_rate(t, rate)
    assert np.allclose(h, 0.2 * t + 0.05 * t**2)
    q = gyro_heading_at(t, rate, [-1.0, 1.0, 3.0, 3.5], bias_radps=0.2)
    assert np.isnan(q[0]) and np.isnan(q[3])
    assert q[2] == pytest.approx(0.05 * 9.0)


def test_gyro_scale_correction_scales_the_bias_corrected_rate():
    """Reduction: the calibrated rate (1 + k)(w - b) given as k and b, as (N,) series or scalars, is the
    same dead reckoning and gyro heading as that rate given directly."""
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.005, 0.015, 500))
    w = 0.2 * np.sin(t)
    k, b = np.linspace(-0.02, 0.01, t.size), 0.003
    calibrated = (1.0 + k) * (w - b)
    pose = dict(p0_enu_m=(1.0, 2.0), yaw0_rad=0.4)
    direct = dead_reckon(t, np.full(t.size, 5.0), calibrated, **pose)
    split = dead_reckon(t, np.full(t.size, 5.0), w, bias_radps=b, gyro_scale_correction=k, **pose)
    assert np.allclose(split.p_enu_m, direct.p_enu_m, atol=1e-12)
    assert np.allclose(split.yaw_rad, direct.yaw_rad, atol=1e-12)
    q = t[::37]
    assert np.allclose(
        gyro_heading_at(t, w, q, bias_radps=b, gyro_scale_correction=k), gyro_heading_at(t, calibrated, q)
    )
    assert np.allclose(
        gyro_heading_at(t, w, q, gyro_scale_correction=0.02), 1.02 * gyro_heading_at(t, w, q), atol=1e-15
    )


def test_bad_can_raises():
    t = np.arange(5.0)
    with pytest.raises(DataError, match="does not increase"):
        dead_reckon(t[::-1].copy(), np.ones(5), np.zeros(5), p0_enu_m=(0, 0), yaw0_rad=0.0)
    with pytest.raises(DataError, match="not finite"):
        dead_reckon(t, np.array([1.0, np.nan, 1.0, 1.0, 1.0]), np.zeros(5), p0_enu_m=(0, 0), yaw0_rad=0.0)
    with pytest.raises(DataError, match="initial pose"):
        dead_reckon(t, np.ones(5), np.zeros(5), p0_enu_m=(0, 0, 0, 0), yaw0_rad=0.0)


def read_smartloc(folder):
    """(t, speed, yaw rate) from the ``odom3`` lines and (t, ECEF) from the ``point3`` lines."""

    def rows(path, tag, cols):
        with open(path) as f:
            return np.array(
                [[float(x) for x in line.split()[1:cols]] for line in f if line.startswith(tag + " ")]
            )

    odom = rows(folder / "Berlin_Potsdamer_Platz_RTK_Input.txt", "odom3", 14)
    gt = rows(folder / "Berlin_Potsdamer_Platz_RTK_GT.txt", "point3", 5)
    return odom[:, 0], odom[:, 1], odom[:, 6], gt[:, 0], gt[:, 1:4]


@pytest.fixture(scope="module")
def smartloc():
    t, speed, rate, t_gt, ecef = read_smartloc(shared_path("drives", "smartloc_berlin_potsdamer_platz"))
    lat, lon, h = pymap3d.ecef2geodetic(*ecef[0])
    p = np.column_stack(pymap3d.ecef2enu(ecef[:, 0], ecef[:, 1], ecef[:, 2], lat, lon, h))
    d = np.gradient(p[:, :2], t_gt, axis=0)
    ref = Trajectory.from_yaw(t_gt, p, np.arctan2(d[:, 1], d[:, 0]))
    # true initial heading: the direction of the first 5 m of reference path
    k = int(np.argmax(np.linalg.norm(p[:, :2] - p[0, :2], axis=1) >= 5.0))
    yaw0 = float(np.arctan2(p[k, 1] - p[0, 1], p[k, 0] - p[0, 0]))
    return t, speed, rate, ref, yaw0, np.linalg.norm(d, axis=1)


def test_smartloc_berlin_dead_reckoning_error_per_100m(smartloc):
    t, speed, rate, ref, yaw0, _ = smartloc
    assert np.array_equal(t, ref.t_s)  # odometry and reference share their time stamps
    dr = dead_reckon(t, speed, rate, p0_enu_m=ref.p_enu_m[0], yaw0_rad=yaw0)
    figures = evaluate_trajectory(dr, ref)
    assert figures["n_pieces"] == 15 and figures["path_length_m"] == pytest.approx(1550.3, abs=0.1)
    # measured 11.97 m per 100 m: the uncalibrated gyro drifts ~14 deg over the 283 s drive
    assert figures["error_per_100m_m"] == pytest.approx(11.97, rel=0.05)


def test_smartloc_berlin_calibrated_dead_reckoning(smartloc):
    """Scale and bias fitted against the reference's own speed and course (smartLoc has no Doppler):
    calibration takes the error per 100 m from ~12 m to ~1.6 m. The gyro's optional scale correction
    comes out -0.2 % (4 sigma by the fit's own weights); it leaves the heading's scatter about the
    course as it was and costs the dead reckoning 10 %."""
    t, speed, rate, ref, yaw0, ref_speed = smartloc
    scale = fit_wheel_scale(t, speed, ref.t_s, ref_speed)
    assert scale.scale == pytest.approx(0.989, abs=0.003)

    def dead_reckoning_error(config):
        fit = fit_gyro_bias(t, rate, ref.t_s, ref.yaw_rad, ref_speed_mps=ref_speed, config=config)
        dr = dead_reckon(
            t,
            speed,
            rate,
            p0_enu_m=ref.p_enu_m[0],
            yaw0_rad=yaw0,
            scale=scale.scale,
            bias_radps=fit.bias_radps,
            gyro_scale_correction=fit.scale_correction,
        )
        return fit, evaluate_trajectory(dr, ref)["error_per_100m_m"]

    bias_only, error_bias_only = dead_reckoning_error(GyroBiasConfig())  # the default, the paper's
    assert bias_only.bias_radps == pytest.approx(1.0e-3, abs=1e-4) and bias_only.scale_correction == 0.0
    assert error_bias_only == pytest.approx(1.56, rel=0.05)
    both, error_both = dead_reckoning_error(GyroBiasConfig(scale_prior_sigma=0.02))
    assert both.bias_radps == pytest.approx(1.03e-3, abs=1e-4)
    assert both.scale_correction == pytest.approx(-0.0020, abs=5e-4)
    assert both.scale_correction_sigma < 0.001
    assert error_both == pytest.approx(1.72, rel=0.05)


def test_smartloc_berlin_heading_held_over_its_stops(smartloc):
    """The drive stands twice long enough for the standstill test (1 s of zero wheel speed): 5 samples at
    5 Hz. Two of them, as the car sets off, read -0.60 and -0.50 deg/s: it turns, its wheels below the
    sensor's threshold, so they are not held. The three held ones change little here (1.556 -> 1.536 m per
    100 m, measured); holding all five gave 1.36, which a turning start does not justify."""
    t, speed, rate, ref, yaw0, ref_speed = smartloc
    scale = fit_wheel_scale(t, speed, ref.t_s, ref_speed).scale
    fit = fit_gyro_bias(t, rate, ref.t_s, ref.yaw_rad, ref_speed_mps=ref_speed, wheel_speed_mps=speed)
    cfg = GyroBiasConfig()
    assert standstill_mask(t, speed, cfg.standstill_min_s).sum() == 5
    still = standstill_hold(t, speed, calibrated_yaw_rate(rate, fit.bias_radps), cfg)
    assert still.sum() == 3
    turning = np.degrees(rate[standstill_mask(t, speed, cfg.standstill_min_s) & ~still])
    np.testing.assert_allclose(turning, [-0.603, -0.500], atol=1e-3)
    pose = dict(p0_enu_m=ref.p_enu_m[0], yaw0_rad=yaw0, scale=scale, bias_radps=fit.bias_radps)
    held = dead_reckon(t, speed, rate, standstill=still, **pose)
    yaw = np.arctan2(held.R_enu_body[:, 1, 0], held.R_enu_body[:, 0, 0])
    pairs = np.flatnonzero(still[1:] & still[:-1])
    assert pairs.size == 2 and np.all(yaw[pairs + 1] == yaw[pairs])
    assert evaluate_trajectory(held, ref)["error_per_100m_m"] == pytest.approx(1.536, abs=0.01)


def test_smartloc_berlin_online_bias_with_a_walk(smartloc):
    """The pipeline's way: dead reckoning on the bias in force at each time (online), from the paper's
    growing-history fit or with the bias as a random walk of 0.001 deg/s/sqrt(s) (``[gyro_bias]
    bias_walk_radps``). Measured 1.533 and 1.451 m per 100 m (a 120 s memory: 1.572)."""
    t, speed, rate, ref, yaw0, ref_speed = smartloc
    scale = fit_wheel_scale(t, speed, ref.t_s, ref_speed).scale
    figures = {}
    for name, cfg in (("paper", GyroBiasConfig()), ("walk", GyroBiasConfig(bias_walk_radps=1.75e-5))):
        fit = fit_gyro_bias(
            t, rate, ref.t_s, ref.yaw_rad, ref_speed_mps=ref_speed, wheel_speed_mps=speed, config=cfg
        )
        first = fit.bias_online[np.isfinite(fit.bias_online)][0]
        pose = dict(p0_enu_m=ref.p_enu_m[0], yaw0_rad=yaw0, scale=scale, bias_radps=fit.bias_at(t, first))
        figures[name] = evaluate_trajectory(dead_reckon(t, speed, rate, **pose), ref)["error_per_100m_m"]
    assert figures["paper"] == pytest.approx(1.533, abs=0.01)
    assert figures["walk"] == pytest.approx(1.451, abs=0.01)
