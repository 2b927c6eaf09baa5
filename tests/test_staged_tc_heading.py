"""Time-series TC heading (paper 3.5) against synthetic Doppler with known heading, speed and clock."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.optimize import least_squares
from scipy.stats import chi2
from test_staged_synthetic import T0_GPS_S, Truth, keep_satellites, simulate_gnss

from dr_fg.errors import ConfigError, DataError, EstimationError
from dr_fg.frames import wrap_angle
from dr_fg.staged.tc_heading import (
    TcHeadingConfig,
    TcReason,
    _reliability,
    gross_outliers,
    reliability_test,
    tc_heading,
)

PASSED = [TcReason.ACCEPTED, TcReason.SHORT_HISTORY, TcReason.UNRELIABLE]  # through tests 1-4
STRAIGHT = Truth(yaw0_rad=np.radians(45.0), yaw_rate_amp_radps=0.0, speed_amp_mps=0.0)


def run(g, config=None, *, gyro_offset_rad=0.7, speed_mps=None, gyro_rad=None):
    """TC heading with the exact speed and a gyro heading that is the truth plus a constant offset."""
    speed = g.true_speed_mps if speed_mps is None else speed_mps
    gyro = np.unwrap(g.true_yaw_rad) + gyro_offset_rad if gyro_rad is None else gyro_rad
    return tc_heading(**g.inputs(speed, gyro), config=config)


def heading_error_deg(res, g):
    return np.degrees(wrap_angle(res.heading_rad - g.true_yaw_rad))


def test_accepted_headings_and_clock_match_the_truth():
    g = simulate_gnss(Truth(), 40.0, seed=1)
    res = run(g)
    tau = g.t_gps_s - T0_GPS_S
    assert res.accepted[tau >= TcHeadingConfig().reliability_min_span_s].all()
    err = heading_error_deg(res, g)[res.accepted]
    assert np.abs(err).max() < 0.3
    # the reported sigma is honest: noise 0.05 m/s against an assumed ~0.055 m/s, so |err| < 3 sigma
    assert np.all(np.abs(np.radians(err)) < 3 * res.sigma_rad[res.accepted])
    assert np.abs(res.clock_drift_mps - g.true_drift_mps)[res.accepted].max() < 0.05
    assert np.abs(np.nanmedian(res.drift_slope_mps2[res.accepted]) - 0.03) < 0.01
    assert np.abs(res.speed_scale_error[res.accepted]).max() < 0.005  # the speed is exact
    # the first seconds have no reliability history yet
    assert np.all(res.reason[tau < 4.9] == TcReason.SHORT_HISTORY)
    assert res.n_sats_epoch.max() == 8 and res.n_sats_window.max() == 8 and res.n_used.max() == 60 * 8
    assert np.all(res.n_outliers == 0) and np.all(res.n_excluded == 0)


def test_solution_is_the_least_squares_minimum_of_the_window_model():
    """Independent oracle: scipy least_squares on the window equations of the module text, with the
    satellites' constant errors, the speed scale and the drift slope as explicit unknowns with priors
    (the joint minimum equals the estimator's, which integrates the constant errors out)."""
    g = simulate_gnss(Truth(), 6.0, seed=2)
    cfg = TcHeadingConfig(window_epochs=12, cn0_coeff_m2hz_ps2=0.0, sat_bias_growth_per_db=0.0)
    gyro = np.unwrap(g.true_yaw_rad) + 0.3
    speed = g.true_speed_mps * 1.004
    res = tc_heading(**g.inputs(speed, gyro), config=cfg)
    S = g.prr_mps.shape[1]
    for k in (11, 57, 110):
        j = np.arange(k - 11, k + 1)
        tau = g.t_gps_s[k] - g.t_gps_s[j]
        y = g.prr_mps[j] - g.los_dot_sat_vel_mps[j] + g.sat_clock_drift_mps[j]
        u = g.los_enu[j]

        def residuals(x, k=k, j=j, tau=tau, y=y, u=u):
            theta = x[0] - (gyro[k] - gyro[j])
            h = (
                -(1.0 + x[1])
                * speed[j][:, None]
                * (u[..., 0] * np.cos(theta)[:, None] + u[..., 1] * np.sin(theta)[:, None])
                + (x[2] - x[3] * tau)[:, None]
                + x[4:][None, :]
            )
            meas = ((y - h) / cfg.sigma_floor_mps).ravel()
            priors = [
                x[1] / cfg.sigma_speed_scale,
                x[3] / cfg.alpha_prior_sigma_mps2,
                *(x[4:] / cfg.sigma_sat_bias_mps),
            ]
            return np.concatenate([meas, priors])

        x0 = np.concatenate([[g.true_yaw_rad[k] + 0.05, 0.0, g.true_drift_mps[k] + 1.0, 0.0], np.zeros(S)])
        sol = least_squares(residuals, x0, xtol=1e-15, ftol=1e-15, gtol=1e-15)
        assert abs(wrap_angle(res.heading_rad[k] - sol.x[0])) < 1e-8
        assert res.speed_scale_error[k] == pytest.approx(sol.x[1], abs=1e-8)
        assert abs(res.clock_drift_mps[k] - sol.x[2]) < 1e-7
        assert abs(res.drift_slope_mps2[k] - sol.x[3]) < 1e-6
        assert res.chi2[k] == pytest.approx(np.sum(residuals(sol.x) ** 2), rel=1e-6)


@pytest.mark.parametrize("yaw0_deg", [-179.5, -90.0, 0.0, 135.0, 179.8])
def test_grid_initialisation_finds_the_heading_anywhere_on_the_circle(yaw0_deg):
    g = simulate_gnss(Truth(yaw0_rad=np.radians(yaw0_deg)), 3.0, seed=4)
    res = run(g, TcHeadingConfig(reliability_min_epochs=1, reliability_min_span_s=0.0))
    assert res.accepted[-20:].all()
    assert np.abs(heading_error_deg(res, g)[res.accepted]).max() < 0.3


def test_one_satellite_per_epoch_spread_over_the_window_is_enough():
    """The paper's point: three measurements spread over the window, never four at one epoch."""
    g = simulate_gnss(Truth(), 20.0, seed=5, n_sats=3)
    E = g.t_gps_s.size
    keep = np.zeros((E, 3), dtype=bool)
    keep[np.arange(E), np.arange(E) % 3] = True
    g1 = keep_satellites(g, keep)
    res = run(g1)
    assert res.n_sats_epoch.max() == 1
    assert np.all(res.n_sats_window[60:] == 3)
    tau = g1.t_gps_s - T0_GPS_S
    assert res.accepted[tau > TcHeadingConfig().reliability_min_span_s].mean() > 0.9
    assert np.abs(heading_error_deg(res, g1)[res.accepted]).max() < 1.5


def test_too_few_measurements_and_low_speed_are_reported():
    g = simulate_gnss(Truth(), 3.0, seed=6, n_sats=2)
    res = run(g, TcHeadingConfig(window_epochs=1))
    assert np.all(res.reason == TcReason.TOO_FEW_MEASUREMENTS) and not res.accepted.any()
    assert np.all(np.isnan(res.heading_rad)) and np.all(res.n_meas_window == 2)
    g = simulate_gnss(Truth(speed_mps=0.5, speed_amp_mps=0.0), 3.0, seed=6)
    res = run(g)
    assert np.all(res.reason == TcReason.LOW_SPEED)


def test_persistent_nlos_satellite_is_excluded_by_the_between_satellite_test():
    g = simulate_gnss(Truth(), 40.0, seed=7)
    tau = g.t_gps_s - T0_GPS_S
    nlos = (tau > 15.0) & (tau < 25.0)
    prr = g.prr_mps.copy()
    prr[nlos, 2] += 1.5  # a reflected signal's range-rate error, steady for seconds
    bad = replace(g, prr_mps=prr)
    res = run(bad)
    inside = (tau > 18.0) & (tau < 25.0)
    assert np.all(res.n_sats_excluded[inside] == 1)
    assert np.all(res.excluded[inside, 2]) and not res.used[inside, 2].any()
    assert res.excluded.sum(1).tolist() == res.n_sats_excluded.tolist()
    assert np.all(res.n_excluded[~nlos & (tau > 28.5)] == 0)
    assert res.accepted[inside].mean() > 0.95
    assert np.abs(heading_error_deg(res, bad)[res.accepted]).max() < 0.5
    # without exclusion the same data bias the heading, and the test says so
    kept = run(bad, TcHeadingConfig(min_satellites_after_exclusion=100))
    assert np.all(kept.n_excluded == 0)
    assert np.nanmax(np.abs(heading_error_deg(kept, bad)[inside])) > 1.0
    assert np.all(kept.reason[inside] == TcReason.RESIDUAL_TEST)


def test_a_reflected_signal_weaker_than_its_elevation_allows_is_left_out_before_the_window():
    """The reflection of the test above, its C/N0 10 dB below that of the direct signals at its
    elevation (the C/N0 of every signal following one law of elevation, with 1 dB of noise)."""
    g = simulate_gnss(Truth(), 40.0, seed=7)
    tau = g.t_gps_s - T0_GPS_S
    nlos = (tau > 15.0) & (tau < 25.0)
    rng = np.random.default_rng(11)
    cn0 = 34.0 + 15.0 * np.sqrt(np.sin(g.el_rad)) + rng.standard_normal(g.el_rad.shape)
    cn0[nlos, 2] -= 10.0
    prr = g.prr_mps.copy()
    prr[nlos, 2] += 1.5
    bad = replace(g, prr_mps=prr, cn0_dbhz=cn0)
    res = run(bad, TcHeadingConfig(nlos_cn0_deficit_db=6.0, nlos_cn0_learning_s=10.0))
    assert res.n_cn0_excluded.tolist() == nlos.astype(int).tolist()  # that signal, and no other
    assert res.cn0_template is not None and np.all(np.diff(res.cn0_template.cn0_dbhz) >= 0.0)
    assert res.cn0_in_force_s == pytest.approx(T0_GPS_S + 10.0)
    # learned from the signals before it only: with the first update after the reflection, none is
    # left out before then, the reflection included
    late = run(bad, TcHeadingConfig(nlos_cn0_deficit_db=6.0, nlos_cn0_learning_s=30.0))
    assert late.n_cn0_excluded.sum() == 0 and late.cn0_in_force_s == pytest.approx(T0_GPS_S + 30.0)
    # left out before the window: the consistency tests see seven satellites and exclude none
    inside = (tau > 18.0) & (tau < 25.0)
    assert np.all(res.n_sats_excluded == 0) and not res.used[inside, 2].any()
    assert np.all(res.n_sats_epoch[nlos] == 7) and np.all(res.n_sats_epoch[~nlos] == 8)
    assert res.accepted[inside].all()
    assert np.abs(heading_error_deg(res, bad)[res.accepted]).max() < 0.3
    # off (the default), nothing is left out by its C/N0 and the consistency tests find the signal
    off = run(bad)
    assert np.all(off.n_cn0_excluded == 0) and off.cn0_template is None
    assert np.all(off.n_sats_excluded[inside] == 1)
    # a sky of one elevation cannot show the C/N0's rise: no template, and the error says which setting
    flat = replace(bad, el_rad=np.full_like(bad.el_rad, np.radians(42.0)))
    with pytest.raises(EstimationError, match="no C/N0 template could be learned: too few signals"):
        run(flat, TcHeadingConfig(nlos_cn0_deficit_db=6.0))
    with pytest.raises(EstimationError, match="shorter than nlos_cn0_learning_s"):
        run(bad, TcHeadingConfig(nlos_cn0_deficit_db=6.0, nlos_cn0_learning_s=60.0))


def test_drifting_nlos_satellite_is_caught_by_the_within_satellite_test():
    """A reflection whose error changes by 1 m/s per second: the tight prior on the clock-drift slope
    keeps the clock from absorbing it, and the within-satellite scatter exposes it."""
    g = simulate_gnss(Truth(), 40.0, seed=8)
    tau = g.t_gps_s - T0_GPS_S
    nlos = (tau > 15.0) & (tau < 25.0)
    prr = g.prr_mps.copy()
    prr[nlos, 4] += -3.0 + (tau[nlos] - 15.0)  # from -3 m/s to +7 m/s
    bad = replace(g, prr_mps=prr)
    res = run(bad)
    inside = (tau > 18.0) & (tau < 25.0)
    assert np.all(res.n_sats_excluded[inside] == 1)
    assert res.accepted[inside].mean() > 0.95
    assert np.abs(heading_error_deg(res, bad)[res.accepted]).max() < 0.5


def test_a_gross_doppler_error_is_removed_alone():
    g = simulate_gnss(Truth(), 20.0, seed=9)
    prr = g.prr_mps.copy()
    prr[200, 3] += 5.0
    bad = replace(g, prr_mps=prr)
    res = run(bad)
    assert res.n_outliers[200] == 1 and res.n_outliers.sum() == 1
    assert np.all(res.n_excluded == 0)  # the satellite itself stays in every window
    assert np.abs(heading_error_deg(res, bad)[res.accepted]).max() < 0.3
    flags = gross_outliers(bad.t_gps_s, prr, np.isfinite(prr), 0.25, 1.0)
    assert np.argwhere(flags).tolist() == [[200, 3]]


def along_and_across(seed, speed_factor):
    """A straight drive at 45 deg ENU yaw (north-east) under satellites only along the street (ENU
    azimuth 45 or 225 deg +- 3 deg) or only across it; the wheel speed is off by ``speed_factor``."""
    rng = np.random.default_rng(seed)
    el = np.radians(rng.uniform(25.0, 70.0, 6))
    street_from_north = np.radians(45.0)  # ENU yaw 45 deg is also 45 deg from north
    side = np.radians(rng.uniform(-3.0, 3.0, 6)) + np.pi * (np.arange(6) % 2)
    along = simulate_gnss(STRAIGHT, 20.0, seed=seed, n_sats=6, az_rad=street_from_north + side, el_rad=el)
    across = simulate_gnss(
        STRAIGHT, 20.0, seed=seed, n_sats=6, az_rad=street_from_north + side + np.pi / 2, el_rad=el
    )
    return [(g, run(g, speed_mps=g.true_speed_mps * speed_factor)) for g in (along, across)]


def test_heading_sigma_reflects_the_street_geometry():
    (g_al, along), (g_ac, across) = along_and_across(10, speed_factor=1.003)
    # satellites along the street pin the speed, not the heading; across the street, the heading
    assert np.nanmedian(along.sigma_rad) > 5 * np.nanmedian(across.sigma_rad)
    assert np.nanmedian(np.degrees(along.sigma_rad)) > 1.0
    for g, res in ((g_al, along), (g_ac, across)):
        err = np.radians(heading_error_deg(res, g))
        solved = np.isfinite(err) & (res.reason != TcReason.AMBIGUOUS)
        assert np.all(np.abs(err[solved]) < 3 * res.sigma_rad[solved] + np.radians(0.1))
    assert across.accepted[100:].all()
    assert np.abs(heading_error_deg(across, g_ac)[across.accepted]).max() < 0.3


def test_mirror_headings_about_the_street_are_ambiguous():
    """All satellites on the street axis: the heading mirrored about the axis gives the same Doppler."""
    rng = np.random.default_rng(11)
    az = np.radians(10.0) + np.pi * (np.arange(5) % 2)  # the street runs 10 deg east of north
    g = simulate_gnss(STRAIGHT, 10.0, seed=11, n_sats=5, az_rad=az, el_rad=np.radians(rng.uniform(25, 70, 5)))
    res = run(g)
    assert np.all(res.reason == TcReason.AMBIGUOUS)
    assert np.all(res.ambiguity_chi2 < chi2.isf(TcHeadingConfig().p_false_alarm, 1))
    # the solution is one of the two mirror images: 45 deg or 2 * 80 - 45 = 115 deg ENU yaw
    est = np.degrees(res.heading_rad)
    assert np.all(np.minimum(np.abs(est - 45.0), np.abs(est - 115.0)) < 1.0)


@pytest.mark.parametrize("step_deg", [30.0, 180.0])
def test_reliability_rejects_headings_off_the_gyro_propagated_history(step_deg):
    """A gyro heading that jumps: after the window has passed the jump, the headings are right again
    but their offset to the gyro differs from the last 20 s by the jump, so they are rejected until
    the history after the jump dominates; a jump of 180 deg must not vanish in the wrap."""
    g = simulate_gnss(Truth(), 60.0, seed=12)
    tau = g.t_gps_s - T0_GPS_S
    gyro = np.unwrap(g.true_yaw_rad) + 0.7 + np.radians(step_deg) * (tau >= 25.0)
    res = run(g, gyro_rad=gyro)
    after = (tau > 29.0) & (tau < 33.0)
    assert np.all(res.reason[after] == TcReason.UNRELIABLE)
    assert res.accepted[tau > 50.0].all()
    assert np.abs(heading_error_deg(res, g)[res.accepted]).max() < 0.3
    # independent recomputation of the statistic at every epoch that reached the test
    cfg = TcHeadingConfig()
    passed = np.isin(res.reason, PASSED)
    d = res.heading_rad - gyro
    for k in np.flatnonzero(np.isin(res.reason, [TcReason.ACCEPTED, TcReason.UNRELIABLE]))[::7]:
        span = passed & (tau <= tau[k]) & (tau >= tau[k] - cfg.reliability_s - 1e-6)
        assert tau[k] - tau[span].min() >= cfg.reliability_min_span_s
        excess = np.abs(wrap_angle(d[span] - d[k])) - cfg.reliability_gyro_scale_error * np.abs(
            gyro[span] - gyro[k]
        )
        dev = np.degrees(np.median(excess))
        assert (dev > cfg.reliability_max_deviation_deg) == (res.reason[k] == TcReason.UNRELIABLE)


def test_reliability_allows_for_a_gyro_scale_error():
    """A gyro 2 % off in scale through 90 deg swings of heading: each heading carried over a turn is
    off by 2 % of it. Without an allowance the test rejects correct headings after the turns; allowing
    2 % it accepts every one of them, and a heading turned 3 deg on a straight is still rejected."""
    g = simulate_gnss(Truth(), 80.0, seed=13)
    tau = g.t_gps_s - T0_GPS_S
    gyro = 1.02 * np.unwrap(g.true_yaw_rad) + 0.7
    strict = run(g, TcHeadingConfig(reliability_gyro_scale_error=0.0), gyro_rad=gyro)
    allowed = run(g, TcHeadingConfig(reliability_gyro_scale_error=0.02), gyro_rad=gyro)
    settled = tau > 10.0
    assert np.count_nonzero(strict.reason[settled] == TcReason.UNRELIABLE) > 20
    assert allowed.accepted[settled].all()
    # the allowance is for turns only: on a straight drive a 3 deg step of the gyro is still caught
    g_s = simulate_gnss(STRAIGHT, 40.0, seed=13)
    tau_s = g_s.t_gps_s - T0_GPS_S
    step = np.unwrap(g_s.true_yaw_rad) + 0.7 + np.radians(3.0) * (tau_s >= 25.0)
    res = run(g_s, TcHeadingConfig(reliability_gyro_scale_error=0.02), gyro_rad=step)
    assert np.all(res.reason[(tau_s > 29.0) & (tau_s < 33.0)] == TcReason.UNRELIABLE)


def test_an_antenna_ahead_of_the_rear_axle_is_modelled_in_the_turns():
    """Antenna 1.5 m ahead of and 0.3 m right of the rear axle, turns of up to 0.3 rad/s at 5-7 m/s:
    its course runs up to 5 deg off the body heading. Given the yaw rate and the lever arm, the body
    heading is recovered as well as with the antenna over the axle (0.22 deg at most); without them
    three in four headings are rejected and those accepted are up to 4.1 deg off."""
    truth = Truth(yaw_rate_amp_radps=0.3, speed_mps=6.0, speed_amp_mps=1.0)
    lever = np.array([1.5, -0.3, 1.2])
    g = simulate_gnss(truth, 60.0, seed=21, lever_arm_m=lever)
    rate = truth.yaw_rate(g.t_gps_s - T0_GPS_S)
    gyro = np.unwrap(g.true_yaw_rad) + 0.7
    modelled = tc_heading(**g.inputs(g.true_speed_mps, gyro), yaw_rate_radps=rate, lever_arm_body_m=lever)
    settled = g.t_gps_s - T0_GPS_S > 6.0
    assert modelled.accepted[settled].mean() > 0.95
    assert np.abs(heading_error_deg(modelled, g)[modelled.accepted]).max() < 0.3
    ignored = run(g, gyro_rad=gyro)
    err = np.abs(heading_error_deg(ignored, g))
    assert err[ignored.accepted].max() > 2.0 and ignored.accepted[settled].mean() < 0.5
    # over the rear axle the two agree to the last bit
    over = simulate_gnss(truth, 10.0, seed=21)
    a = tc_heading(
        **over.inputs(over.true_speed_mps, gyro[:200]),
        yaw_rate_radps=rate[:200],
        lever_arm_body_m=[0.0, 0.0, 1.5],
    )
    b = run(over, gyro_rad=gyro[:200])
    assert np.array_equal(a.heading_rad, b.heading_rad, equal_nan=True)
    with pytest.raises(DataError, match="both"):
        tc_heading(**g.inputs(g.true_speed_mps, gyro), yaw_rate_radps=rate)
    with pytest.raises(DataError, match="yaw_rate_radps has shape"):
        tc_heading(**g.inputs(g.true_speed_mps, gyro), yaw_rate_radps=rate[:5], lever_arm_body_m=lever)


def test_a_window_that_spans_a_gap_of_the_can_log_is_refused():
    from dr_fg.io.containers import time_in_gaps

    g = simulate_gnss(Truth(), 40.0, seed=2)
    tau = g.t_gps_s - T0_GPS_S
    gap = time_in_gaps(np.array([[T0_GPS_S + 20.0, T0_GPS_S + 22.0]]), g.t_gps_s)
    res = tc_heading(**g.inputs(g.true_speed_mps, np.unwrap(g.true_yaw_rad)), can_gap_s=gap)
    span = TcHeadingConfig().window_s
    refused = res.reason == TcReason.CAN_GAP
    assert refused[(tau > 20.0) & (tau < 22.0 + span - 0.1)].all()
    assert not refused[(tau <= 20.0) | (tau > 22.0 + span + 0.1)].any()
    assert res.accepted[tau > 22.0 + span + 0.1].all()  # the reliability history carries on
    with pytest.raises(DataError, match="can_gap_s has shape"):
        tc_heading(**g.inputs(g.true_speed_mps, np.unwrap(g.true_yaw_rad)), can_gap_s=gap[:3])


def test_weak_signals_and_low_satellites_are_masked():
    g = simulate_gnss(Truth(), 4.0, seed=9)
    cn0 = g.cn0_dbhz.copy()
    cn0[:, 0] = 15.0
    el = g.el_rad.copy()
    el[:, 1] = np.radians(5.0)
    res = tc_heading(**{**g.inputs(g.true_speed_mps, g.true_yaw_rad), "cn0_dbhz": cn0, "el_rad": el})
    assert np.all(res.n_sats_epoch == 6)


PAPER_RELIABILITY = {
    "reliability_statistic": "variance",
    "reliability_epochs": 10,
    "reliability_min_span_s": 0.0,
    "reliability_gyro_scale_error": 0.0,
}


def reliability_series(seed, n, *, noise_rad, off_deg, off_share):
    """10 Hz epochs (s), a wandering gyro heading, headings at a constant offset to it near the wrap
    (with noise, and ``off_share`` of them ``off_deg`` off) and the epochs that passed tests 1-4."""
    rng = np.random.default_rng(seed)
    t = 1000.0 + 0.1 * np.arange(n)
    gyro = np.cumsum(rng.normal(0.0, 0.05, n))
    off = np.radians(off_deg) * (rng.random(n) < off_share)
    heading = wrap_angle(gyro + 3.1 + rng.normal(0.0, noise_rad, n) + off)
    return t, gyro, heading, rng.random(n) < 0.8


@pytest.mark.parametrize(
    "settings",
    [{}, {"reliability_s": 3.0}, PAPER_RELIABILITY, {**PAPER_RELIABILITY, "reliability_epochs": 4}],
)
def test_reliability_statistic_matches_a_direct_loop(settings):
    """Both statistics, over a history in seconds or in epochs, against a plain loop over each epoch's
    history: the median of |e| less the allowance, or the sample standard deviation of e, with
    ``e = wrap(d_j - d_k)``; epochs that did not pass tests 1-4 take no part, and the wrap at 180 deg
    does not show."""
    t, gyro, heading, ok = reliability_series(5, 200, noise_rad=0.02, off_deg=4.0, off_share=0.05)
    n = t.size
    cfg = TcHeadingConfig(**settings)
    n_passed, oldest, deviation = _reliability(t, heading, gyro, ok, cfg)
    d = heading - gyro
    for k in range(n):
        if cfg.reliability_epochs is None:
            history = np.flatnonzero((t <= t[k]) & (t >= t[k] - cfg.reliability_s - 1e-6))
        else:
            history = np.arange(max(0, k - cfg.reliability_epochs + 1), k + 1)
        history = history[ok[history]]
        assert n_passed[k] == history.size
        if not ok[k]:
            assert np.isnan(deviation[k])
            continue
        assert oldest[k] == pytest.approx(t[k] - t[history].min())
        e = np.angle(np.exp(1j * (d[history] - d[k])))  # an independent wrap
        if cfg.reliability_statistic == "variance":
            expected = np.std(e, ddof=1) if e.size > 1 else np.nan
        else:
            expected = np.median(
                np.abs(e) - cfg.reliability_gyro_scale_error * np.abs(gyro[history] - gyro[k])
            )
        np.testing.assert_allclose(deviation[k], expected, atol=1e-12)


@pytest.mark.parametrize(
    "settings",
    [
        {},
        {"reliability_s": 3.0, "reliability_min_span_s": 1.0},
        {**PAPER_RELIABILITY, "reliability_min_epochs": 3},
    ],
)
def test_accepted_history_matches_a_direct_loop(settings):
    """reliability_history = "accepted" against a plain loop in time order: where an epoch's history
    holds enough accepted epochs, they and the epoch decide, and an epoch they refuse is left out of
    every later history; elsewhere every epoch that passed tests 1-4 and was not left out decides."""
    t, gyro, heading, ok = reliability_series(8, 400, noise_rad=0.01, off_deg=3.0, off_share=0.2)
    before = np.where(ok, TcReason.ACCEPTED, TcReason.LOW_SPEED)
    cfg = TcHeadingConfig(**settings, reliability_history="accepted")
    got = reliability_test(t, heading, gyro, before, cfg)
    assert np.all(got[~ok] == TcReason.LOW_SPEED)
    d = heading - gyro

    def within(js, k):
        if cfg.reliability_epochs is None:
            return [j for j in js if t[j] >= t[k] - cfg.reliability_s - 1e-6] + [k]
        return [j for j in js if j > k - cfg.reliability_epochs] + [k]

    def enough(history, k):
        return (
            len(history) >= cfg.reliability_min_epochs and t[k] - t[history[0]] >= cfg.reliability_min_span_s
        )

    def passes(history, k):
        e = np.angle(np.exp(1j * (d[history] - d[k])))  # an independent wrap
        if cfg.reliability_statistic == "variance":
            dev = np.std(e, ddof=1)
        else:
            dev = np.median(np.abs(e) - cfg.reliability_gyro_scale_error * np.abs(gyro[history] - gyro[k]))
        return dev <= np.radians(cfg.reliability_max_deviation_deg)

    accepted, passed_kept = [], []
    for k in np.flatnonzero(ok):
        by_accepted = within(accepted, k)
        if enough(by_accepted, k):
            expected = TcReason.ACCEPTED if passes(by_accepted, k) else TcReason.UNRELIABLE
            kept = expected == TcReason.ACCEPTED
        else:
            by_passed = within(passed_kept, k)
            if not enough(by_passed, k):
                expected = TcReason.SHORT_HISTORY
            else:
                expected = TcReason.ACCEPTED if passes(by_passed, k) else TcReason.UNRELIABLE
            kept = True
        assert got[k] == expected, k
        accepted += [k] if expected == TcReason.ACCEPTED else []
        passed_kept += [k] if kept else []
    # the decisions differ from the default's somewhere
    assert np.any(got != reliability_test(t, heading, gyro, before, TcHeadingConfig(**settings)))


def test_a_refused_stretch_does_not_vouch_for_itself():
    """The 2 km failure in small: headings accepted for 7 s, an outage of 18.5 s, then 2.5 s of
    headings 4 deg off the gyro-propagated ones, then right ones again. Over every epoch that passed
    tests 1-4 the wrong stretch soon outnumbers the 1.5 s of history still within 20 s and is
    accepted; when the accepted headings vouch it is never accepted, and the right headings after it
    are, once their history spans reliability_min_span_s again."""
    t = 0.05 * np.arange(int(45.0 / 0.05))
    gyro = 0.01 * t  # a slow turn the gyro follows exactly
    wrong = (t >= 30.5) & (t < 33.0)
    heading = gyro + 0.7 + np.radians(4.0) * wrong
    before = np.where((t < 12.0) | (t >= 30.5), TcReason.ACCEPTED, TcReason.TOO_FEW_MEASUREMENTS)
    default = reliability_test(t, heading, gyro, before, TcHeadingConfig())
    robust = reliability_test(t, heading, gyro, before, TcHeadingConfig(reliability_history="accepted"))
    assert np.array_equal(default[t < 12.0], robust[t < 12.0])
    assert np.all(robust[t < 4.9] == TcReason.SHORT_HISTORY)
    assert np.all(robust[(t > 5.1) & (t < 12.0)] == TcReason.ACCEPTED)
    assert np.count_nonzero(default[wrong] == TcReason.ACCEPTED) > 10
    assert not np.any(robust[wrong] == TcReason.ACCEPTED)
    assert np.all(robust[t >= 37.0] == TcReason.ACCEPTED)


def test_the_accepted_history_holds_out_a_jump_until_it_has_aged_out():
    """Its price: a gyro heading that jumps by 30 deg at 25 s. Over every epoch that passed 1-4 the
    right headings after the jump take over once they are most of the 20 s history; when the accepted
    headings vouch, they are refused until the accepted epochs before the jump have aged out of it,
    and then wait out reliability_min_span_s as at a start."""
    g = simulate_gnss(Truth(), 60.0, seed=12)
    tau = g.t_gps_s - T0_GPS_S
    gyro = np.unwrap(g.true_yaw_rad) + 0.7 + np.radians(30.0) * (tau >= 25.0)
    cfg = TcHeadingConfig(reliability_history="accepted")
    default, robust = run(g, gyro_rad=gyro), run(g, cfg, gyro_rad=gyro)
    assert np.array_equal(default.reason[tau < 25.0], robust.reason[tau < 25.0])
    # the history falls short once fewer than reliability_min_epochs accepted epochs are 20 s back
    freed = tau[robust.accepted & (tau < 25.0)][-cfg.reliability_min_epochs] + cfg.reliability_s
    assert np.all(robust.reason[(tau > 29.0) & (tau < freed - 0.01)] == TcReason.UNRELIABLE)
    waiting = (tau > freed + 0.1) & (tau < freed + cfg.reliability_min_span_s - 0.1)
    assert np.all(robust.reason[waiting] == TcReason.SHORT_HISTORY)
    assert robust.accepted[tau > freed + cfg.reliability_min_span_s + 0.1].all()
    assert default.accepted[(tau > 40.0) & (tau < freed - 0.01)].all()
    assert np.abs(heading_error_deg(robust, g)[robust.accepted]).max() < 0.3


def test_the_papers_reliability_test_on_a_clean_drive_and_a_jumping_gyro():
    """The paper's test (the spread of the last 10 epochs) accepts the clean drive's headings as the
    default does. A gyro heading that jumps by 30 deg: the default holds the correct headings after
    the jump back for seconds, as their offset to the gyro changed against its 20 s history; the
    paper's 10 epochs (0.5 s here) have forgotten the jump by the time the windows are clean again."""
    g = simulate_gnss(Truth(), 60.0, seed=12)
    tau = g.t_gps_s - T0_GPS_S
    paper = TcHeadingConfig(**PAPER_RELIABILITY)
    res = run(g, paper)
    assert res.accepted[tau >= 1.0].all()
    assert np.abs(heading_error_deg(res, g)[res.accepted]).max() < 0.3
    gyro = np.unwrap(g.true_yaw_rad) + 0.7 + np.radians(30.0) * (tau >= 25.0)
    default, papers = run(g, gyro_rad=gyro), run(g, paper, gyro_rad=gyro)
    after = (tau > 29.0) & (tau < 33.0)
    assert np.all(default.reason[after] == TcReason.UNRELIABLE)
    assert papers.accepted[after].all()
    assert np.abs(heading_error_deg(papers, g)[papers.accepted]).max() < 0.3


def test_a_single_epoch_spread_is_no_pass():
    """With the variance statistic a history of one epoch has no spread: the heading is unreliable,
    not accepted (the default's median of one epoch is 0, and it passes)."""
    g = simulate_gnss(STRAIGHT, 10.0, seed=3)
    one = {**PAPER_RELIABILITY, "reliability_epochs": 2, "reliability_min_epochs": 1}
    tau = g.t_gps_s - T0_GPS_S
    res = run(g, TcHeadingConfig(**one))
    first = np.flatnonzero(np.isin(res.reason, PASSED))[0]  # its history holds itself alone
    assert res.reason[first] == TcReason.UNRELIABLE
    assert res.accepted[tau > tau[first] + 1.0].all()
    median = run(
        g, TcHeadingConfig(reliability_epochs=2, reliability_min_epochs=1, reliability_min_span_s=0.0)
    )
    assert median.accepted[first]


def test_bad_inputs_and_settings_raise():
    g = simulate_gnss(Truth(), 2.0, seed=10)
    args = g.inputs(g.true_speed_mps, g.true_yaw_rad)
    with pytest.raises(DataError, match="los_enu"):
        tc_heading(**{**args, "los_enu": args["los_enu"][:, :3]})
    with pytest.raises(DataError, match="epoch times: time does not increase"):
        tc_heading(**{**args, "t_gps_s": args["t_gps_s"][::-1].copy()})
    with pytest.raises(ConfigError, match="window_s"):
        TcHeadingConfig(window_s=-1.0)
    with pytest.raises(ConfigError, match="windw_s: Extra inputs"):
        TcHeadingConfig(windw_s=2.0)
    with pytest.raises(
        ConfigError, match="reliability_gyro_scale_error applies to the median statistic only"
    ):
        TcHeadingConfig(reliability_statistic="variance")
    with pytest.raises(ConfigError, match="reliability_epochs"):
        TcHeadingConfig(reliability_epochs=1)
