"""Wheel-scale (paper 3.3) and gyro-bias (paper 3.4) fits: synthetic truth and the comma2k19 RAV4 drive."""

from __future__ import annotations

import numpy as np
import pymap3d
import pytest
from conftest import shared_path
from scipy.spatial.transform import Rotation

from dr_fg.errors import ConfigError, DataError
from dr_fg.frames import R_ecef_enu, wrap_angle
from dr_fg.staged.calibration import (
    GyroBiasConfig,
    WheelScaleConfig,
    fit_gyro_bias,
    fit_wheel_scale,
    trailing_median_outliers,
)
from dr_fg.staged.dead_reckoning import gyro_heading_at
from dr_fg.staged.gyro_bias import fading_cumsum, standstill_mask


def synthetic_speed(seed):
    """CAN at 100 Hz with scale error, a Doppler speed at 10 Hz with spikes and a standstill."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 120.0, 0.01)
    v = np.clip(8.0 + 5.0 * np.sin(2 * np.pi * t / 50.0), 0.0, None)
    v[(t > 60.0) & (t < 70.0)] = 0.3  # creeping in traffic
    t_ref = np.arange(0.05, 120.0, 0.1)
    ref = np.interp(t_ref, t, v) + rng.normal(0.0, 0.05, t_ref.size)
    spikes = rng.choice(np.flatnonzero(np.interp(t_ref, t, v) > 2.0), 12, replace=False)
    ref[spikes] += rng.choice([-1.0, 1.0], 12) * rng.uniform(1.0, 4.0, 12)
    ref[200:210] = np.nan  # no Doppler fix
    return t, v / 1.035, t_ref, ref, spikes, np.interp(t_ref, t, v)


def test_wheel_scale_is_recovered_and_spikes_are_rejected():
    t, wheel, t_ref, ref, spikes, true_ref = synthetic_speed(0)
    fit = fit_wheel_scale(t, wheel, t_ref, ref)
    assert fit.scale == pytest.approx(1.035, abs=1e-3)
    assert abs(fit.scale - 1.035) < 4 * fit.sigma
    assert not fit.screening.accepted[spikes].any()
    scr = fit.screening
    assert scr.n_rejected_invalid == 10
    assert scr.n_rejected_low_speed == np.sum(np.isfinite(ref) & (ref < 1.0))
    assert scr.n_rejected_variation >= 12
    assert scr.n_used + scr.n_rejected == t_ref.size
    assert fit.residual_rms_mps == pytest.approx(0.05, abs=0.01)
    # online: at every sample the fit of the accepted samples so far (independent direct formula)
    w = np.interp(t_ref, t, wheel)
    for k in (50, 400, 1100):
        a = scr.accepted[: k + 1]
        direct = np.sum(w[: k + 1][a] * ref[: k + 1][a]) / np.sum(w[: k + 1][a] ** 2)
        assert fit.scale_online[k] == pytest.approx(direct, rel=1e-12)
    assert fit.scale_online[-1] == fit.scale
    assert np.isnan(fit.scale_online[0])  # the trailing window is not yet filled
    # the scale in force at a time is the latest online value, 1 before any
    assert fit.scale_at([t_ref[0] - 1.0])[0] == 1.0
    assert fit.scale_at([t_ref[400] + 0.01])[0] == fit.scale_online[400]


def test_wheel_scale_from_a_1_hz_receiver():
    """The variation window spans at least min_window_samples reference epochs: with a fixed 1 s window
    a 1 Hz reference never had the three samples the test needs, and the fit raised DataError."""
    t, wheel, t_ref, ref, spikes, _ = synthetic_speed(0)
    keep = np.arange(0, t_ref.size, 10)
    fit = fit_wheel_scale(t, wheel, t_ref[keep], ref[keep])
    assert fit.scale == pytest.approx(1.035, abs=2e-3)
    assert not fit.screening.accepted[np.isin(keep, spikes)].any()
    assert fit.n_used > 0.8 * np.sum(np.interp(t_ref[keep], t, wheel) > 1.0)


def test_trailing_median_flags_isolated_outliers_and_thin_windows():
    t = np.arange(10.0)
    x = np.zeros(10)
    x[6] = 5.0
    flags = trailing_median_outliers(t, x, window_s=3.0, threshold=1.0, min_count=3)
    assert flags.tolist() == [True, True, False, False, False, False, True, False, False, False]


def synthetic_heading(seed, bias, gap, gyro_noise_radps=0.002, scale_correction=0.0):
    """Gyro at 100 Hz with bias, noise and a scale error (``true = (1 + scale_correction) (gyro -
    bias)``); a Doppler heading at 5 Hz with noise, spikes and a gap."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 200.0, 0.01)
    rate = 0.15 * np.sin(2 * np.pi * t / 45.0)
    yaw = 2.5 + np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * 0.01)])
    t_ref = np.arange(0.1, 200.0, 0.2)
    speed = 8.0 + 2.0 * np.sin(t_ref / 20.0)
    ref = wrap_angle(np.interp(t_ref, t, yaw) + rng.normal(0.0, np.radians(0.5), t_ref.size))
    spikes = rng.choice(t_ref.size, 8, replace=False)
    ref[spikes] = wrap_angle(ref[spikes] + np.radians(rng.uniform(8.0, 30.0, 8)))
    ref[(t_ref > 60.0) & (t_ref < 60.0 + gap)] = np.nan
    gyro = rate / (1.0 + scale_correction) + bias + rng.normal(0.0, gyro_noise_radps, t.size)
    return t, gyro, t_ref, ref, speed, spikes


def test_gyro_bias_is_recovered_across_a_long_gap():
    # 0.12 rad/s over a 40 s gap is 4.8 rad: plain unwrapping would land on the wrong 2 pi branch
    # (a noise-free gyro: sigma assumes independent heading errors, which a gyro random walk is not)
    t, gyro, t_ref, ref, speed, spikes = synthetic_heading(1, bias=0.12, gap=40.0, gyro_noise_radps=0.0)
    fit = fit_gyro_bias(t, gyro, t_ref, ref, ref_speed_mps=speed)
    assert fit.bias_radps == pytest.approx(0.12, abs=2e-5)
    assert abs(fit.bias_radps - 0.12) < 4 * fit.sigma_radps
    assert not fit.screening.accepted[spikes[np.isfinite(ref[spikes])]].any()
    assert fit.screening.n_rejected_invalid == np.sum(~np.isfinite(ref))
    assert fit.residual_rms_rad == pytest.approx(np.radians(0.5), rel=0.2)
    # the calibrated heading model reproduces the true heading
    assert fit.heading0_rad == pytest.approx(
        wrap_angle(2.5 + 0.15 * 45 / (2 * np.pi) * (1 - np.cos(2 * np.pi * fit.t_anchor_s / 45.0))), abs=5e-3
    )
    assert fit.bias_online[-1] == fit.bias_radps
    assert np.nanmax(np.abs(fit.bias_online[t_ref > 30.0] - 0.12)) < 2e-3
    assert fit.bias_at([-5.0])[0] == 0.0


WITH_SCALE = GyroBiasConfig(scale_prior_sigma=0.02)
"""The gyro fit with its scale correction (a 2 % prior); the default fits the bias alone."""


def test_gyro_scale_correction_is_recovered_and_the_bias_with_it():
    """A gyro 2 % slow in scale through +-60 deg swings of heading: the three-unknown fit recovers the
    scale correction and the bias; the bias-only fit (the paper's) cannot explain the swings."""
    t, gyro, t_ref, ref, speed, spikes = synthetic_heading(4, bias=0.01, gap=0.0, scale_correction=0.02)
    fit = fit_gyro_bias(t, gyro, t_ref, ref, ref_speed_mps=speed, config=WITH_SCALE)
    assert fit.scale_correction == pytest.approx(0.02, abs=1e-3)
    assert abs(fit.scale_correction - 0.02) < 4 * fit.scale_correction_sigma
    assert fit.bias_radps == pytest.approx(0.01, abs=1e-4)
    assert fit.residual_rms_rad == pytest.approx(np.radians(0.5), rel=0.2)
    assert not fit.screening.accepted[spikes].any()
    plain = fit_gyro_bias(t, gyro, t_ref, ref, ref_speed_mps=speed)  # the default: the paper's
    assert plain.scale_correction == 0.0 and plain.scale_correction_sigma == 0.0
    assert plain.residual_rms_rad > 1.5 * fit.residual_rms_rad
    # the calibrated gyro heading follows the reference: the model's own reconstruction
    k, b = fit.scale_correction_at(t), fit.bias_at(t)
    h = gyro_heading_at(t, gyro, t_ref, bias_radps=fit.bias_radps, gyro_scale_correction=fit.scale_correction)
    h_anchor = np.interp(fit.t_anchor_s, t_ref, h)
    err = wrap_angle(fit.heading0_rad + h - h_anchor - ref)[fit.screening.accepted]
    assert np.degrees(np.sqrt(np.mean(err**2))) < 0.6
    # online: reported once its sigma is at most max_scale_sigma, within 3 sigma of the truth after
    cfg = WITH_SCALE
    known = np.isfinite(fit.scale_correction_online)
    assert known[-1] and not known[0]
    assert np.all(np.abs(fit.scale_correction_online[known] - 0.02) < 3 * cfg.max_scale_sigma)
    assert k[0] == 0.0 and b[-1] == fit.bias_radps


def test_gyro_scale_correction_online_is_the_least_squares_so_far():
    """Independent reference: at a few reference times the online (h0, b, k) is the weighted linear
    least squares, with numpy, of the accepted headings so far against (1, -t, turned angle), the
    turned angle integrating the rate less the bias-only fit's online bias, with both priors."""
    t, gyro, t_ref, ref, speed, _ = synthetic_heading(5, bias=-0.02, gap=0.0, scale_correction=-0.015)
    cfg = WITH_SCALE
    fit = fit_gyro_bias(t, gyro, t_ref, ref, ref_speed_mps=speed, config=cfg)
    first = fit_gyro_bias(t, gyro, t_ref, ref, ref_speed_mps=speed)
    known = np.flatnonzero(np.isfinite(first.bias_online))
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (gyro[1:] + gyro[:-1]) * np.diff(t))])
    b1 = first.bias_at(t, first.bias_online[known[0]])
    turned = np.interp(
        t_ref, t, np.concatenate([[0.0], np.cumsum(0.5 * ((gyro - b1)[1:] + (gyro - b1)[:-1]) * np.diff(t))])
    )
    e = np.unwrap(wrap_angle(ref - np.interp(t_ref, t, cum))[fit.screening.accepted])
    acc_idx = np.flatnonzero(fit.screening.accepted)
    tau = t_ref - t_ref[0]
    for j in (acc_idx[150], acc_idx[400], acc_idx[-1]):
        use = acc_idx <= j
        i = acc_idx[use]
        sw = speed[i] / cfg.heading_sigma_mps
        A = np.column_stack([np.ones(i.size), -tau[i], turned[i]]) * sw[:, None]
        A = np.vstack(
            [A, [0.0, 1.0 / cfg.bias_prior_sigma_radps, 0.0], [0.0, 0.0, 1.0 / cfg.scale_prior_sigma]]
        )
        y = np.concatenate([e[use] * sw, [0.0, 0.0]])
        h0, b, k = np.linalg.lstsq(A, y, rcond=None)[0]
        assert fit.scale_correction_online[j] == pytest.approx(k, abs=1e-9)
        assert fit.bias_online[j] == pytest.approx(b, abs=1e-9)
    assert fit.scale_correction == pytest.approx(-0.015, abs=1e-3)


def test_gyro_scale_and_bias_mirror_with_the_drive():
    """Invariance: the mirror image of a drive (every heading and rate negated) has the bias negated and
    the same scale correction."""
    t, gyro, t_ref, ref, speed, _ = synthetic_heading(6, bias=0.01, gap=0.0, scale_correction=0.01)
    fit = fit_gyro_bias(t, gyro, t_ref, ref, ref_speed_mps=speed, config=WITH_SCALE)
    mirror = fit_gyro_bias(t, -gyro, t_ref, wrap_angle(-ref), ref_speed_mps=speed, config=WITH_SCALE)
    assert mirror.bias_radps == pytest.approx(-fit.bias_radps, abs=1e-9)
    assert mirror.scale_correction == pytest.approx(fit.scale_correction, abs=1e-9)
    assert np.array_equal(mirror.screening.accepted, fit.screening.accepted)


def test_gyro_scale_is_not_applied_where_the_drive_does_not_show_it():
    """Degenerate drives. Straight: the turned angle barely changes, the scale correction stays at its
    prior's sigma and is never applied. A steady turn: a scale error looks like a bias; the online bias
    comes from the bias-only pass until the two separate, and the scale is not applied."""
    rng = np.random.default_rng(7)
    t = np.arange(0.0, 120.0, 0.01)
    t_ref = np.arange(0.1, 120.0, 0.2)
    speed = np.full(t_ref.size, 10.0)
    fits = []
    for rate in (np.zeros(t.size), np.full(t.size, 0.1)):
        yaw = 0.3 + np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * 0.01)])
        ref = wrap_angle(np.interp(t_ref, t, yaw) + rng.normal(0.0, np.radians(0.3), t_ref.size))
        gyro = rate / 1.02 + 0.005
        fit = fit_gyro_bias(t, gyro, t_ref, ref, ref_speed_mps=speed, config=WITH_SCALE)
        plain = fit_gyro_bias(t, gyro, t_ref, ref, ref_speed_mps=speed)
        assert not np.isfinite(fit.scale_correction_online).any()
        assert np.all(fit.scale_correction_at(t) == 0.0)
        fits.append((fit, plain))
    (straight, straight_plain), (turn, turn_plain) = fits
    assert straight.scale_correction_sigma == pytest.approx(WITH_SCALE.scale_prior_sigma, rel=0.01)
    assert straight.bias_radps == pytest.approx(0.005, abs=2e-6)
    assert straight.bias_radps == pytest.approx(straight_plain.bias_radps, abs=1e-7)
    # the steady turn: never separated (sigma NaN), the bias-only fit throughout, which absorbs the
    # scale error into the bias: measured 0.1 / 1.02 + 0.005, true 0.1
    assert np.isnan(turn.scale_correction_sigma) and turn.scale_correction == 0.0
    assert np.array_equal(turn.bias_online, turn_plain.bias_online, equal_nan=True)
    assert turn.bias_radps == pytest.approx(0.005 + 0.1 / 1.02 - 0.1, abs=2e-5)


def test_heading_below_the_speed_gate_is_not_used():
    t, gyro, t_ref, ref, speed, _ = synthetic_heading(2, bias=0.01, gap=0.0)
    slow = speed.copy()
    slow[: t_ref.size // 2] = 1.0
    fit = fit_gyro_bias(t, gyro, t_ref, ref, ref_speed_mps=slow, config=GyroBiasConfig(min_speed_mps=2.0))
    assert fit.screening.n_rejected_low_speed == t_ref.size // 2
    assert not fit.screening.accepted[: t_ref.size // 2].any()
    assert fit.bias_radps == pytest.approx(0.01, abs=1e-4)


def test_a_steady_reference_bias_is_caught_by_the_innovation_test():
    """A reflected signal held by one wall: the Doppler speed is 0.6 m/s off for 8 s. Inside the
    stretch the short-term variation is small, so only the fit over the history can see it."""
    t, wheel, t_ref, ref, spikes, true_ref = synthetic_speed(3)
    held = (t_ref > 80.0) & (t_ref < 88.0) & (true_ref > 2.0)
    ref = ref.copy()
    ref[held] += 0.6
    fit = fit_wheel_scale(t, wheel, t_ref, ref)
    assert fit.scale == pytest.approx(1.035, abs=1e-3)
    assert not fit.screening.accepted[held].any()
    assert fit.screening.n_rejected_innovation >= held.sum() - 10  # the first second: variation
    # without the fit's own check of its history the innovation test alone still catches it ...
    plain = fit_wheel_scale(t, wheel, t_ref, ref, config=WheelScaleConfig(innovation_passes=0))
    assert not plain.screening.accepted[held].any()
    # ... and with no innovation threshold at all the bias enters the fit
    blind = fit_wheel_scale(t, wheel, t_ref, ref, config=WheelScaleConfig(max_innovation_mps=100.0))
    assert blind.screening.accepted[held].sum() > 50 and abs(blind.scale - 1.035) > 2e-3


def test_a_wrong_first_reference_leaves_the_wheel_scale_once_the_others_outweigh_it():
    """The first accepted Doppler speed 0.5 m/s low (at 10 m/s: a reference 5 % off), the next ones
    right. The innovation test cannot check the first samples (no fit before them); each online fit
    checks its own history, so from the innovation_min_samples-th sample on the fit leaves it out.
    Independent reference: at every accepted sample, the least squares over the accepted samples so
    far, dropping with numpy those more than max_innovation_mps off until none is."""
    t, wheel, t_ref, ref, _, true_ref = synthetic_speed(8)
    first = np.flatnonzero(np.isfinite(ref) & (true_ref > 5.0))[0]
    ref = ref.copy()
    ref[:first] = np.nan  # the drive's Doppler starts here
    ref[first] -= 0.5
    cfg = WheelScaleConfig(min_window_samples=1)  # the first sample passes the variation test
    fit = fit_wheel_scale(t, wheel, t_ref, ref, config=cfg)
    assert not fit.screening.accepted[first]  # left out of the final fit, and counted
    assert fit.screening.n_rejected_innovation >= 1
    w = np.interp(t_ref, t, wheel)
    candidates = np.flatnonzero(np.isfinite(ref))
    checked = 0
    for k in candidates[::37]:
        if not np.isfinite(fit.scale_online[k]):
            continue
        upto = candidates[candidates <= k]
        upto = upto[np.isin(upto, np.flatnonzero(fit.screening.accepted)) | (upto == first)]
        keep = np.ones(upto.size, dtype=bool)
        while True:
            s = np.sum(w[upto][keep] * ref[upto][keep]) / np.sum(w[upto][keep] ** 2)
            if upto.size < cfg.innovation_min_samples:
                break
            new = np.abs(ref[upto] - s * w[upto]) <= cfg.max_innovation_mps
            if np.array_equal(new, keep):
                break
            keep = new
        assert fit.scale_online[k] == pytest.approx(s, rel=1e-12)
        checked += 1
    assert checked > 10
    # from the innovation_min_samples-th sample on, the scale is that of the good references alone
    pool = np.union1d(np.flatnonzero(fit.screening.accepted), [first])
    tenth = pool[cfg.innovation_min_samples - 1]
    assert fit.n_used_online[tenth] == cfg.innovation_min_samples - 1
    assert abs(fit.scale_online[tenth] - 1.035) < 3e-3
    assert abs(fit.scale_online[pool[cfg.innovation_min_samples - 2]] - 1.035) > 5e-3  # before: with it
    assert fit.scale == pytest.approx(1.035, abs=1e-3)


def test_a_steady_heading_bias_is_caught_by_the_innovation_test():
    t, gyro, t_ref, ref, speed, _ = synthetic_heading(4, bias=0.004, gap=0.0)
    clean = fit_gyro_bias(t, gyro, t_ref, ref, ref_speed_mps=speed)
    held = (t_ref > 120.0) & (t_ref < 135.0)
    ref = wrap_angle(ref + np.where(held, np.radians(6.0), 0.0))
    fit = fit_gyro_bias(t, gyro, t_ref, ref, ref_speed_mps=speed)
    assert fit.bias_radps == pytest.approx(clean.bias_radps, abs=3e-6)
    assert not fit.screening.accepted[held].any()
    plain = fit_gyro_bias(
        t, gyro, t_ref, ref, ref_speed_mps=speed, config=GyroBiasConfig(innovation_passes=0)
    )
    assert abs(plain.bias_radps - clean.bias_radps) > 3e-5


def test_standstill_alone_gives_the_gyro_bias():
    """No usable heading at all (a canyon without a conventional fix), but two stops at lights."""
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 100.0, 0.01)
    wheel = np.where(((t > 20.0) & (t < 32.0)) | ((t > 70.0) & (t < 76.0)), 0.0, 8.0)
    rate = np.where(wheel > 0, 0.1 * np.sin(t / 5.0), 0.0) + 0.006 + rng.normal(0.0, np.radians(0.05), t.size)
    t_ref = np.arange(0.05, 100.0, 0.1)
    fit = fit_gyro_bias(
        t,
        rate,
        t_ref,
        np.full(t_ref.size, np.nan),
        ref_speed_mps=np.full(t_ref.size, 8.0),
        wheel_speed_mps=wheel,
    )
    still = standstill_mask(t, wheel, 1.0)
    assert fit.n_standstill == still.sum() == round((11.0 + 5.0) / 0.01) - 2
    assert fit.bias_radps == pytest.approx(np.mean(rate[still]), rel=1e-3)  # the prior pulls by 1e-4
    assert fit.bias_radps == pytest.approx(0.006, abs=3 * fit.sigma_radps)
    assert np.isnan(fit.heading0_rad) and fit.n_used == 0
    # online: unknown until the first stop has lasted long enough, then in force
    assert np.all(np.isnan(fit.bias_online[t_ref < 21.0]))
    assert np.all(np.isfinite(fit.bias_online[t_ref > 25.0]))
    assert fit.bias_at([10.0])[0] == 0.0


def test_standstill_starts_after_the_wheels_have_stood_for_the_minimum_time():
    t = np.arange(0.0, 6.0, 0.5)
    wheel = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.2])
    assert np.flatnonzero(standstill_mask(t, wheel, 1.0)).tolist() == [3, 4, 8, 9, 10]
    assert np.flatnonzero(standstill_mask(t, wheel, 0.0)).tolist() == [1, 2, 3, 4, 6, 7, 8, 9, 10]


def test_a_short_first_stretch_does_not_pick_the_wrong_branch_after_a_long_gap():
    """Three headings over 0.4 s (one 2 deg off), 77 s without, then more. Over the gap one 2 pi branch
    is 4.7 deg/s of bias, and the first stretch alone makes the slope up; the prior keeps it near 0."""
    t, gyro, t_ref, ref, speed, _ = synthetic_heading(
        6, bias=np.radians(-0.27), gap=0.0, gyro_noise_radps=0.0
    )
    keep = ((t_ref > 19.9) & (t_ref < 20.5)) | ((t_ref > 97.5) & (t_ref < 110.0))
    ref = np.where(keep, ref, np.nan)
    ref[np.flatnonzero(keep)[2]] += np.radians(2.0)
    cfg = GyroBiasConfig(min_window_samples=1)
    fit = fit_gyro_bias(t, gyro, t_ref, ref, ref_speed_mps=speed, config=cfg)
    assert np.degrees(fit.bias_radps) == pytest.approx(-0.27, abs=0.02)
    flat = cfg.model_copy(update={"bias_prior_sigma_radps": 1e3})  # no prior: the slope decides
    wrong = fit_gyro_bias(t, gyro, t_ref, ref, ref_speed_mps=speed, config=flat)
    assert abs(np.degrees(wrong.bias_radps) + 0.27) > 4.0


def test_unusable_references_and_settings_raise():
    t = np.arange(0.0, 10.0, 0.1)
    with pytest.raises(DataError, match="no usable reference speed"):
        fit_wheel_scale(t, np.ones(t.size), t, np.full(t.size, 0.2))
    with pytest.raises(DataError, match="stays uncertain"):
        fit_gyro_bias(t, np.zeros(t.size), t, np.zeros(t.size), ref_speed_mps=np.zeros(t.size))
    with pytest.raises(DataError, match="same length"):
        fit_wheel_scale(t, np.ones(3), t, np.ones(t.size))
    with pytest.raises(ConfigError, match="min_speed_mps"):
        WheelScaleConfig(min_speed_mps=-1.0)


# ---- comma2k19 RAV4 segment: reference from the post-processed global pose -------------------------


def comma(*parts):
    return shared_path("drives", "comma2k19_rav4_segment", *parts)


@pytest.fixture(scope="module")
def rav4():
    pose = {
        k: np.load(comma("global_pose", k))
        for k in ("frame_times", "frame_velocities", "frame_positions", "frame_orientations")
    }
    lat, lon, _ = pymap3d.ecef2geodetic(*pose["frame_positions"][0])
    R_enu_ecef = R_ecef_enu(lat, lon).T
    v_enu = pose["frame_velocities"] @ R_enu_ecef.T
    # orientation: device-to-ECEF quaternion stored w, x, y, z
    R_ecef_dev = Rotation.from_quat(pose["frame_orientations"][:, [1, 2, 3, 0]]).as_matrix()
    return {"t": pose["frame_times"], "v_enu": v_enu, "R_enu_dev": R_enu_ecef @ R_ecef_dev}


def test_rav4_reference_frames_are_what_we_take_them_for(rav4):
    # the device x axis (forward) lies along the velocity, z points down (forward-right-down)
    v_dev = np.einsum("nji,nj->ni", rav4["R_enu_dev"], rav4["v_enu"])
    assert np.all(v_dev[:, 0] > 0.98 * np.linalg.norm(v_dev, axis=1))
    assert np.all(rav4["R_enu_dev"][:, 2, 2] < -0.99)
    # CAN and the global pose share the log clock
    t_can = np.load(comma("processed_log", "CAN", "speed", "t"))
    assert abs(t_can[0] - rav4["t"][0]) < 1.0 and abs(t_can[-1] - rav4["t"][-1]) < 1.0


def test_rav4_wheel_scale_corrects_the_can_speed(rav4):
    t_can = np.load(comma("processed_log", "CAN", "speed", "t"))
    can = np.load(comma("processed_log", "CAN", "speed", "value"))[:, 0]
    ref_speed = np.linalg.norm(rav4["v_enu"], axis=1)
    fit = fit_wheel_scale(t_can, can, rav4["t"], ref_speed)
    inside = (rav4["t"] >= t_can[0]) & (rav4["t"] <= t_can[-1])
    at_ref = np.interp(rav4["t"][inside], t_can, can)
    rms_before = np.sqrt(np.mean((at_ref - ref_speed[inside]) ** 2))
    rms_after = np.sqrt(np.mean((fit.scale * at_ref - ref_speed[inside]) ** 2))
    assert rms_before == pytest.approx(0.156, abs=0.002)
    assert rms_after <= 0.06  # measured 0.050
    assert fit.scale == pytest.approx(1.0088, abs=5e-4)
    assert fit.screening.n_rejected_invalid == int((~inside).sum())
    # the reference at 1 Hz instead of 20 Hz gives the same scale
    slow = fit_wheel_scale(t_can, can, rav4["t"][::20], ref_speed[::20])
    assert slow.scale == pytest.approx(fit.scale, abs=1e-3)


def test_rav4_gyro_bias_agrees_with_the_segment_bias_stream(rav4):
    t_imu = np.load(comma("processed_log", "IMU", "gyro_uncalibrated", "t"))
    raw = np.load(comma("processed_log", "IMU", "gyro_uncalibrated", "value"))
    calibrated = np.load(comma("processed_log", "IMU", "gyro", "value"))
    stream = np.load(comma("processed_log", "IMU", "gyro_bias", "value"))
    assert np.allclose(raw - stream, calibrated)  # the segment's own bias is constant here
    ref_speed = np.linalg.norm(rav4["v_enu"], axis=1)
    course = np.arctan2(rav4["v_enu"][:, 1], rav4["v_enu"][:, 0])
    # yaw rate about up = -gz in the forward-right-down device frame
    fit = fit_gyro_bias(t_imu, -raw[:, 2], rav4["t"], course, ref_speed_mps=ref_speed)
    assert fit.bias_radps == pytest.approx(-stream[0, 2], abs=1e-3)  # measured -0.0678 vs -0.0684
    # with the bias as a random walk (0.001 deg/s/sqrt(s)) as well: measured -0.06790
    walk = GyroBiasConfig(bias_walk_radps=1.75e-5)
    walked = fit_gyro_bias(t_imu, -raw[:, 2], rav4["t"], course, ref_speed_mps=ref_speed, config=walk)
    assert walked.bias_radps == pytest.approx(-stream[0, 2], abs=1e-3)
    assert walked.bias_radps == pytest.approx(fit.bias_radps, abs=2e-4)
    # the stream-calibrated gyro still shows the small remainder of that difference
    rest = fit_gyro_bias(t_imu, -calibrated[:, 2], rav4["t"], course, ref_speed_mps=ref_speed)
    # (the weak zero-mean prior of the bias pulls both fits by a relative ~1e-4 of their difference)
    assert rest.bias_radps == pytest.approx(fit.bias_radps + stream[0, 2], abs=1e-7)
    assert rest.residual_rms_rad < np.radians(0.2)
    # the body's yaw gives the same bias as the course (a constant crab angle is absorbed)
    yaw = np.arctan2(rav4["R_enu_dev"][:, 1, 0], rav4["R_enu_dev"][:, 0, 0])
    by_yaw = fit_gyro_bias(t_imu, -raw[:, 2], rav4["t"], yaw, ref_speed_mps=ref_speed)
    assert by_yaw.bias_radps == pytest.approx(fit.bias_radps, abs=1e-4)


def test_fading_cumsum_equals_the_direct_weighted_sums():
    rng = np.random.default_rng(11)
    t = np.cumsum(rng.uniform(0.01, 2.0, 400))  # ~400 s, irregular; blocks of 50 memories at 2 s
    a = rng.normal(size=(t.size, 2, 2))
    for memory in (2.0, 30.0):
        direct = np.array(
            [np.einsum("i,ijk->jk", np.exp(-(t[n] - t[: n + 1]) / memory), a[: n + 1]) for n in range(t.size)]
        )
        np.testing.assert_allclose(fading_cumsum(a, t, memory), direct, rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(fading_cumsum(a, t, None), np.cumsum(a, axis=0))


def test_a_burst_of_references_does_not_set_the_scale_alone():
    """Eight references in half a second share one error (simulated seed 24: eight such, 7-10 % high at
    2-3 m/s, held the scale 4-7 % high for 16 s and put the first 100 m 3.7 m long). With
    min_reference_seconds = 10 (the default) the scale comes into force only once its references span
    ten distinct seconds; until then scale_at's default holds. The estimate that then comes into force is the
    least-squares fit over every sample so far, burst included (independent formula)."""
    t = np.arange(0.0, 60.0, 0.0125)
    wheel = np.full(t.size, 3.0)
    ref_t = np.round(np.arange(0.0, 60.0, 0.05), 2)
    ref = np.full(ref_t.size, np.nan)
    burst = (ref_t >= 17.5) & (ref_t < 17.9)
    ref[burst] = 3.0 * 1.096  # 0.29 m/s high: under the history check's 0.3 m/s
    good = ref_t >= 33.45
    ref[good] = 3.0 * 1.024
    fit = fit_wheel_scale(t, wheel, ref_t, ref)
    assert fit.min_reference_seconds == 10  # the default
    acc = fit.screening.accepted
    assert acc[burst].sum() >= 6  # the variation test takes only the first samples of each stretch
    # one second from the burst, then nine of good references: in force at the first sample of 42 s
    in_force = np.flatnonzero(np.isfinite(fit.scale_in_force))[0]
    assert ref_t[in_force] == pytest.approx(np.min(ref_t[acc & (ref_t >= 41.0)]))
    upto = acc & (np.arange(ref_t.size) <= in_force)
    direct = np.sum(3.0 * ref[upto]) / (9.0 * upto.sum())  # sum(w y) / sum(w^2), w = 3 m/s
    assert fit.scale_in_force[in_force] == pytest.approx(direct, rel=1e-12)
    assert abs(direct - 1.024) < 0.01
    between = np.array([20.0, 30.0, 40.9])
    np.testing.assert_array_equal(fit.scale_at(between), 1.0)
    # in force from the first reference, the burst alone sets it
    early = fit_wheel_scale(t, wheel, ref_t, ref, config=WheelScaleConfig(min_reference_seconds=1))
    assert early.scale_at([20.0])[0] == pytest.approx(1.096, abs=1e-9)


def test_references_that_never_span_enough_seconds_are_taken_as_they_come():
    """A drive whose references span fewer than min_reference_seconds seconds keeps its estimates in
    force as they come (simulated seed 9 has eight seconds of references; held back until ten, its
    scale stayed 1, 2.4 % off: imu+gps-tc went from 0.188 to 2.321 m per 100 m, the other staged
    methods to 2.3-2.6)."""
    t = np.arange(0.0, 60.0, 0.0125)
    wheel = np.full(t.size, 8.0)
    ref_t = np.round(np.arange(0.0, 60.0, 0.05), 2)
    ref = np.where((ref_t >= 20.0) & (ref_t < 25.0), 8.0 * 0.976, np.nan)
    fit = fit_wheel_scale(t, wheel, ref_t, ref)
    assert fit.n_seconds_online[-1] == 5
    as_they_come = fit_wheel_scale(t, wheel, ref_t, ref, config=WheelScaleConfig(min_reference_seconds=1))
    probe = np.array([10.0, 21.0, 40.0])
    np.testing.assert_array_equal(fit.scale_at(probe), as_they_come.scale_at(probe))
    assert fit.scale_at([40.0])[0] == pytest.approx(0.976, abs=1e-12)
