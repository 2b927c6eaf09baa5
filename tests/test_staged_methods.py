"""The four staged baselines end to end on a synthetic drive with a 3-satellite stretch."""

from __future__ import annotations

import numpy as np
import pytest
from test_staged_synthetic import T0_GPS_S, Truth, drifting_vo, keep_satellites, simulate_gnss

from dr_fg.errors import ConfigError, EstimationError
from dr_fg.evaluate import evaluate_trajectory
from dr_fg.frames import wrap_angle
from dr_fg.pipeline import RunConfig, _start_value
from dr_fg.staged.calibration import fit_gyro_bias, fit_wheel_scale
from dr_fg.staged.correction import CorrectionConfig, HeadingFixes
from dr_fg.staged.dead_reckoning import dead_reckon, gyro_heading_at
from dr_fg.staged.methods import (
    METHOD_NAMES,
    align_start,
    conventional_fixes,
    imu_gps_tc,
    initial_yaw_rad,
    vo,
    vo_gps,
    vo_gps_tc,
)
from dr_fg.staged.tc_heading import tc_heading

DURATION_S = 100.0
SCALE, BIAS = 1.03, 0.004


@pytest.fixture(scope="module")
def drive():
    rng = np.random.default_rng(11)
    truth = Truth()
    true_traj = truth.trajectory(DURATION_S)
    t_can = T0_GPS_S + np.arange(0.0, DURATION_S, 0.01)
    tau_can = t_can - T0_GPS_S
    wheel = truth.speed(tau_can) / SCALE + rng.normal(0.0, 0.02, t_can.size)
    gyro = truth.yaw_rate(tau_can) + BIAS + rng.normal(0.0, 0.002, t_can.size)
    g = simulate_gnss(truth, DURATION_S, seed=12, rate_hz=10.0, n_sats=7)
    tau = g.t_gps_s - T0_GPS_S
    # an urban canyon from 40 s to 80 s: three satellites left
    canyon = (tau >= 40.0) & (tau < 80.0)
    keep = np.ones(g.prr_mps.shape, dtype=bool)
    keep[canyon, 3:] = False
    g = keep_satellites(g, keep)
    # conventional Doppler fixes (>= 4 satellites) stand in for dr_fg.gnss.velocity
    valid = keep.sum(1) >= 4
    conv_speed = np.where(valid, g.true_speed_mps + rng.normal(0.0, 0.05, tau.size), np.nan)
    conv_heading = np.where(
        valid, wrap_angle(g.true_yaw_rad + rng.normal(0.0, np.radians(0.3), tau.size)), np.nan
    )
    t_vo = T0_GPS_S + np.arange(0.0, DURATION_S - 0.1, 1 / 15)
    vo_traj = drifting_vo(true_traj, t_vo, np.radians(0.08))
    return dict(
        truth=truth,
        true_traj=true_traj,
        t_can=t_can,
        wheel=wheel,
        gyro=gyro,
        gnss=g,
        valid=valid,
        conv_speed=conv_speed,
        conv_heading=conv_heading,
        vo=vo_traj,
        canyon=canyon,
    )


@pytest.fixture(scope="module")
def staged(drive):
    """Calibrate on the conventional fixes, run the TC heading, then the four methods."""
    d, g = drive, drive["gnss"]
    scale = fit_wheel_scale(d["t_can"], d["wheel"], g.t_gps_s, d["conv_speed"])
    bias = fit_gyro_bias(d["t_can"], d["gyro"], g.t_gps_s, d["conv_heading"], ref_speed_mps=d["conv_speed"])
    # before an estimate is in force, a run's start value holds (RunConfig's default)
    cfg = RunConfig()
    start = _start_value(
        cfg, scale.scale_in_force, scale.n_used_online, cfg.wheel_scale.innovation_min_samples, 1.0
    )
    speed = scale.scale_at(g.t_gps_s, start) * np.interp(g.t_gps_s, d["t_can"], d["wheel"])
    calibration = dict(
        bias_radps=bias.bias_at(d["t_can"]), gyro_scale_correction=bias.scale_correction_at(d["t_can"])
    )
    heading = gyro_heading_at(d["t_can"], d["gyro"], g.t_gps_s, **calibration)
    tc = tc_heading(**g.inputs(speed, heading))
    conv = conventional_fixes(g.t_gps_s, d["conv_heading"], d["conv_speed"], d["valid"])
    p0 = d["true_traj"].p_enu_m[0]
    yaw0 = initial_yaw_rad(d["vo"], tc.fixes())
    runs = {
        "vo": vo(d["vo"], p0_enu_m=p0, yaw0_rad=yaw0),
        "vo+gps": vo_gps(d["vo"], conv, p0_enu_m=p0, yaw0_rad=yaw0),
        "imu+gps-tc": imu_gps_tc(
            d["t_can"],
            d["wheel"],
            d["gyro"],
            tc,
            p0_enu_m=p0,
            yaw0_rad=d["truth"].yaw0_rad,
            scale=scale.scale_at(d["t_can"], start),
            **calibration,
        ),
        "vo+gps-tc": vo_gps_tc(d["vo"], tc, p0_enu_m=p0, yaw0_rad=yaw0),
    }
    return dict(scale=scale, scale_start=start, bias=bias, tc=tc, conv=conv, yaw0=yaw0, runs=runs)


def test_calibration_from_conventional_fixes(staged):
    assert staged["scale"].scale == pytest.approx(SCALE, abs=2e-3)
    assert staged["bias"].bias_radps == pytest.approx(BIAS, abs=2e-4)


def test_tc_heading_survives_the_canyon_where_conventional_fixes_stop(drive, staged):
    tc, canyon = staged["tc"], drive["canyon"]
    assert not staged["conv"].accepted[canyon].any()
    assert tc.accepted[canyon].mean() > 0.9
    err = wrap_angle(tc.heading_rad - drive["gnss"].true_yaw_rad)
    assert np.degrees(np.abs(err[tc.accepted])).max() < 2.0
    # once the online gyro bias is known (before, the window's gyro carries its drift), sigma is honest
    settled = tc.accepted & (tc.t_gps_s - T0_GPS_S > 10.0)
    assert np.all(np.abs(err[settled]) < 3 * tc.sigma_rad[settled])


def test_initial_yaw_comes_from_the_first_accepted_heading(drive, staged):
    assert abs(wrap_angle(staged["yaw0"] - drive["truth"].yaw0_rad)) < np.radians(0.5)
    empty = HeadingFixes(np.array([T0_GPS_S]), np.array([0.0]), np.array([False]))
    with pytest.raises(EstimationError):
        initial_yaw_rad(drive["vo"], empty)


def test_initial_yaw_outvotes_a_faulty_first_heading(drive):
    """The first 0.4 s of accepted headings 3 deg off (a window solved right after an outage), the rest
    true: the start yaw follows the majority of the first seconds, not the first heading."""
    true_traj, vo_traj = drive["true_traj"], drive["vo"]
    t = T0_GPS_S + np.arange(2.0, 8.0, 0.1)
    heading = true_traj.yaw_at(t) + np.where(t < T0_GPS_S + 2.35, np.radians(3.0), 0.0)
    fixes = HeadingFixes(t, wrap_angle(heading), np.ones(t.size, dtype=bool))
    clean = HeadingFixes(t, wrap_angle(true_traj.yaw_at(t)), fixes.accepted)
    yaw0, yaw0_clean = initial_yaw_rad(vo_traj, fixes), initial_yaw_rad(vo_traj, clean)
    truth0 = true_traj.yaw_at(np.array([vo_traj.t_s[0]]))[0]
    # the VO's yaw drift (0.08 deg/s) over the first seconds is all that separates the clean start
    assert abs(np.degrees(wrap_angle(yaw0_clean - truth0))) < 0.5
    assert abs(np.degrees(wrap_angle(yaw0 - yaw0_clean))) < 0.1
    first_only = initial_yaw_rad(vo_traj, fixes, window_s=0.0)
    assert abs(np.degrees(wrap_angle(first_only - yaw0_clean))) > 2.8


def test_initial_yaw_ignores_a_mirror_solution_at_the_start(drive):
    """The first 0.2 s of accepted headings 125 deg off (a two-satellite window's mirror solution that
    passed every test), then 10 s without a heading, then true ones: the start yaw follows the
    consensus of the first 30 s, and the correction's outlier gate then skips the four, not the rest.
    With no consensus span (the first seconds alone) the start is 125 deg off."""
    true_traj, vo_traj = drive["true_traj"], drive["vo"]
    t = np.concatenate([T0_GPS_S + np.arange(1.0, 1.2, 0.05), T0_GPS_S + np.arange(11.2, 20.0, 0.1)])
    mirror = t < T0_GPS_S + 1.2
    heading = wrap_angle(true_traj.yaw_at(t) + np.where(mirror, np.radians(125.0), 0.0))
    fixes = HeadingFixes(t, heading, np.ones(t.size, dtype=bool))
    truth0 = true_traj.yaw_at(np.array([vo_traj.t_s[0]]))[0]
    yaw0 = initial_yaw_rad(vo_traj, fixes)
    # the VO's yaw drift (0.08 deg/s) over the 11 s to the first true heading separates it from the truth
    assert abs(np.degrees(wrap_angle(yaw0 - truth0))) < 1.5
    first_seconds = initial_yaw_rad(vo_traj, fixes, consensus_s=0.0)
    assert abs(np.degrees(wrap_angle(first_seconds - truth0))) > 120.0
    run = vo_gps(vo_traj, fixes, p0_enu_m=true_traj.p_enu_m[0], yaw0_rad=yaw0)
    assert run.diagnostics["n_fixes_gated"] == int(mirror.sum())
    assert run.diagnostics["n_fixes_used"] == int((~mirror).sum())


def test_methods_rank_as_in_the_paper(drive, staged):
    runs = staged["runs"]
    assert tuple(runs) == METHOD_NAMES and all(r.name == n for n, r in runs.items())
    figures = {n: evaluate_trajectory(r.trajectory, drive["true_traj"]) for n, r in runs.items()}
    e = {n: f["error_per_100m_m"] for n, f in figures.items()}
    assert all(f["n_pieces"] >= 9 for f in figures.values())
    # VO drift alone hurts; conventional fixes help until the canyon; the TC heading corrects throughout
    assert e["vo+gps-tc"] < 0.5 * e["vo+gps"] < 0.5 * e["vo"]
    assert e["vo+gps-tc"] < 0.3
    assert e["imu+gps-tc"] < 0.5 * e["vo+gps"]
    assert (
        runs["vo+gps"].diagnostics["n_blocks_corrected"] < runs["vo+gps-tc"].diagnostics["n_blocks_corrected"]
    )
    # uncorrected dead reckoning with the same calibration is worse than its TC-corrected version
    dr = dead_reckon(
        drive["t_can"],
        drive["wheel"],
        drive["gyro"],
        p0_enu_m=drive["true_traj"].p_enu_m[0],
        yaw0_rad=drive["truth"].yaw0_rad,
        scale=staged["scale"].scale,
        bias_radps=0.0,
    )
    assert evaluate_trajectory(dr, drive["true_traj"])["error_per_100m_m"] > 2 * e["imu+gps-tc"]


def test_the_smoothed_correction_betters_both_tc_methods(drive, staged):
    """The same drive with the block offsets smoothed as a random walk (measured: imu+gps-tc 0.160 ->
    0.130, vo+gps-tc 0.116 -> 0.088 m per 100 m). The VO drifts 4.8 deg/min, and the walk found for it
    is faster than the dead reckoning's."""
    d, st = drive, staged
    smoothed = CorrectionConfig(offset="smoothed")
    p0 = d["true_traj"].p_enu_m[0]
    calibration = dict(
        scale=st["scale"].scale_at(d["t_can"], st["scale_start"]),
        bias_radps=st["bias"].bias_at(d["t_can"]),
        gyro_scale_correction=st["bias"].scale_correction_at(d["t_can"]),
    )
    runs = {
        "imu+gps-tc": imu_gps_tc(
            d["t_can"],
            d["wheel"],
            d["gyro"],
            st["tc"],
            p0_enu_m=p0,
            yaw0_rad=d["truth"].yaw0_rad,
            config=smoothed,
            **calibration,
        ),
        "vo+gps-tc": vo_gps_tc(d["vo"], st["tc"], p0_enu_m=p0, yaw0_rad=st["yaw0"], config=smoothed),
    }
    for name, run in runs.items():
        block = evaluate_trajectory(st["runs"][name].trajectory, d["true_traj"])["error_per_100m_m"]
        error = evaluate_trajectory(run.trajectory, d["true_traj"])["error_per_100m_m"]
        assert error < 0.9 * block, name
        assert run.diagnostics["n_blocks_outliers"] == 0 and run.diagnostics["heading_sigma_scale"] > 0
    walk = {n: r.diagnostics["offset_walk_deg_per_min"] for n, r in runs.items()}
    assert walk["imu+gps-tc"] < walk["vo+gps-tc"] < 4.8
    with pytest.raises(ConfigError, match="sigma"):  # these conventional fixes state no sigma
        vo_gps(d["vo"], st["conv"], p0_enu_m=p0, yaw0_rad=st["yaw0"], config=smoothed)


def test_align_start_keeps_the_shape(drive):
    moved = align_start(drive["vo"], p0_enu_m=[1.0, 2.0, 3.0], yaw0_rad=0.5)
    assert np.allclose(moved.p_enu_m[0], [1.0, 2.0, 3.0]) and moved.yaw_rad[0] == pytest.approx(0.5)
    d0 = np.linalg.norm(np.diff(drive["vo"].p_enu_m, axis=0), axis=1)
    assert np.allclose(np.linalg.norm(np.diff(moved.p_enu_m, axis=0), axis=1), d0)
    assert np.allclose(np.diff(moved.yaw_unwrapped_rad), np.diff(drive["vo"].yaw_unwrapped_rad))
