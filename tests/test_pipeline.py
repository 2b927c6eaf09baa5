"""The run pipeline end to end on simulated drives: files written, metrics consistent, calibration right."""

from __future__ import annotations

import json
import tomllib
from dataclasses import replace

import numpy as np
import pytest

from dr_fg.evaluate import evaluate_trajectory, reference_trajectory
from dr_fg.io import load_drive, read_tum
from dr_fg.io.results_reader import read_results
from dr_fg.pipeline import Pipeline, RunConfig, RunContext
from dr_fg.products import gnss_products
from dr_fg.sim import simulate
from dr_fg.staged.tc_heading import TcReason
from dr_fg.trajectory import Trajectory


@pytest.fixture(scope="module")
def open_sky(tmp_path_factory):
    return simulate("open-sky", tmp_path_factory.mktemp("sim") / "open", seed=2, length_m=300.0, camera=False)


@pytest.fixture(scope="module")
def open_sky_run(open_sky, tmp_path_factory):
    cfg = RunConfig.build(methods=("imu+gps-tc",))
    return Pipeline(open_sky, cfg).run(tmp_path_factory.mktemp("results"))


def test_results_folder_holds_what_it_promises(open_sky_run):
    out = open_sky_run.out_dir
    for name in (
        "trajectory_imu+gps-tc.tum",
        "metrics.json",
        "run.toml",
        "gnss.npz",
        "states_calibration.npz",
    ):
        assert (out / name).is_file(), name
    run = tomllib.loads((out / "run.toml").read_text())
    assert run["config"]["methods"] == ["imu+gps-tc"]
    assert RunConfig.build(**run["config"]) == RunConfig.build(methods=("imu+gps-tc",))
    gnss = np.load(out / "gnss.npz")
    assert gnss["el_rad"].shape == gnss["az_rad"].shape == (gnss["t_gps_s"].size, gnss["prn"].size)


def test_metrics_agree_with_an_independent_rescoring_of_the_tum_file(open_sky, open_sky_run):
    metrics = json.loads((open_sky_run.out_dir / "metrics.json").read_text())
    est = Trajectory(*read_tum(open_sky_run.out_dir / "trajectory_imu+gps-tc.tum"))
    again = evaluate_trajectory(est, reference_trajectory(load_drive(open_sky).reference))
    for key in ("error_per_100m_m", "final_error_m", "heading_rms_deg"):
        assert metrics["methods"]["imu+gps-tc"][key] == pytest.approx(again[key], rel=1e-6, abs=1e-6)


def test_open_sky_calibration_recovers_the_simulated_sensor_errors(open_sky, open_sky_run):
    truth = json.loads((open_sky / "truth" / "sensors.json").read_text())
    cal = open_sky_run.metrics["calibration"]
    assert cal["wheel_scale"] == pytest.approx(1.0 / truth["wheel_scale"], rel=5e-3)
    assert np.degrees(cal["gyro_bias_radps"]) == pytest.approx(truth["gyro_bias_degps"]["mean"], abs=0.05)
    m = open_sky_run.metrics["methods"]["imu+gps-tc"]
    assert m["error_per_100m_m"] < 0.5
    assert m["heading_rms_deg"] < 1.0


def test_each_epochs_tc_verdict_is_kept_and_agrees_with_the_drive(open_sky, open_sky_run):
    """gnss.npz keeps the TC heading's per-epoch sigma, reason and wheel-scale error: the reasons are
    TcReason codes, 0 exactly where accepted; LOW_SPEED falls where the calibrated CAN speed is below
    the minimum; accepted sigmas are within the limit; and the windows' scale error, put on the online
    scale, gives the simulated wheel scale (open sky, measured: within 0.03 % at the median)."""
    res = read_results(open_sky_run.out_dir)
    g, cfg = res.gnss, RunConfig.build(methods=("imu+gps-tc",)).tc
    assert set(np.unique(g.tc_reason)) <= {int(r) for r in TcReason}
    np.testing.assert_array_equal(g.tc_reason == TcReason.ACCEPTED, g.tc_accepted)
    assert 0 < g.tc_accepted.sum() < g.tc_accepted.size
    cal = res.states["calibration"]
    scale = np.interp(g.t_gps_s, cal.t_s, cal.series["wheel_scale"])
    drive = load_drive(open_sky)
    speed = scale * np.interp(g.t_gps_s, drive.can.t_s, drive.can.wheel_speed_mps)
    low = g.tc_reason == TcReason.LOW_SPEED
    assert low.any()
    assert np.all(speed[low] < cfg.min_speed_mps) and np.all(speed[~low] >= cfg.min_speed_mps)
    acc = g.tc_accepted
    assert np.all(np.degrees(g.tc_sigma_rad[acc]) <= cfg.max_sigma_deg)
    truth = json.loads((open_sky / "truth" / "sensors.json").read_text())
    windows = scale[acc] * (1.0 + g.tc_speed_scale_error[acc])
    assert np.median(windows) == pytest.approx(1.0 / truth["wheel_scale"], rel=1e-3)


def test_too_few_tc_windows_leave_the_paper_s_wheel_scale(open_sky, open_sky_run, tmp_path):
    """[wheel_scale] refine_with_tc with more windows asked for than the drive has: no pass refines,
    the scale is the paper's, and the diagnostics say how many windows there were."""
    cfg = RunConfig.build(
        methods=("imu+gps-tc",), wheel_scale={"refine_with_tc": True, "tc_min_windows": 10**6}
    )
    run = Pipeline(open_sky, cfg).run(tmp_path)
    cal = run.metrics["calibration"]
    assert cal["wheel_scale_tc"] is None and cal["wheel_scale_tc_passes"] == 0
    assert 0 < cal["wheel_scale_tc_windows"] < 10**6
    ours, paper = (read_results(r.out_dir).states["calibration"] for r in (run, open_sky_run))
    np.testing.assert_array_equal(ours.series["wheel_scale"], paper.series["wheel_scale"])
    assert run.metrics["methods"] == open_sky_run.metrics["methods"]


@pytest.mark.parametrize(("min_windows", "passes", "calls"), [(10**6, 2, 1), (50, 1, 2), (50, 2, 3)])
def test_each_tc_pass_runs_once(open_sky, monkeypatch, min_windows, passes, calls):
    """A pass that refines nothing ran on the final calibration, and the methods take its TC heading
    rather than running the same pass again; each pass that refines needs one more."""
    import dr_fg.pipeline as pipeline

    ran = []
    original = pipeline.run_tc_heading
    monkeypatch.setattr(pipeline, "run_tc_heading", lambda *a: ran.append(1) or original(*a))
    settings = {"refine_with_tc": True, "tc_min_windows": min_windows, "tc_passes": passes}
    cfg = RunConfig.build(methods=("imu+gps-tc",), wheel_scale=settings)
    drive = load_drive(open_sky)
    ctx = RunContext(drive, cfg, gnss_products(drive.gnss, drive.ephemerides, drive.origin))
    ctx.calibration()
    ctx.tc()
    assert len(ran) == calls


def test_a_gyro_scale_error_is_calibrated_away(tmp_path):
    """The open-sky drive with its yaw rate 2 % off in scale: with ``[gyro_bias] scale_prior_sigma``
    set, the calibration's scale correction comes out within 0.2 % of -0.02 / 1.02 and ``imu+gps-tc``
    stays as good as with an exact gyro; with the bias alone (the default, the paper's calibration)
    each corner turns the heading by 2 % of it."""
    drive = simulate(
        "open-sky", tmp_path / "drive", seed=2, length_m=300.0, camera=False, gyro_scale_error=0.02
    )
    truth = json.loads((drive / "truth" / "sensors.json").read_text())
    assert truth["gyro_scale_error"] == 0.02
    runs = {
        name: Pipeline(drive, RunConfig.model_validate({"methods": ["imu+gps-tc"], **over})).run(
            tmp_path / name
        )
        for name, over in (("scale", {"gyro_bias": {"scale_prior_sigma": 0.02}}), ("bias-only", {}))
    }
    cal = runs["scale"].metrics["calibration"]
    assert cal["gyro_scale_correction"] == pytest.approx(1.0 / 1.02 - 1.0, abs=2e-3)
    assert np.degrees(cal["gyro_bias_radps"]) == pytest.approx(truth["gyro_bias_degps"]["mean"], abs=0.05)
    err = {name: run.metrics["methods"]["imu+gps-tc"] for name, run in runs.items()}
    assert err["scale"]["error_per_100m_m"] < 0.1  # measured 0.032
    assert err["bias-only"]["error_per_100m_m"] > 5 * err["scale"]["error_per_100m_m"]  # measured 0.62
    assert err["bias-only"]["heading_rms_deg"] > 5 * err["scale"]["heading_rms_deg"]


@pytest.mark.parametrize("key", ["can_time_offset", "camera_time_offset"])
@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_a_time_offset_must_be_finite(key, value):
    from dr_fg.errors import ConfigError

    with pytest.raises(ConfigError, match=f"{key}.*finite"):
        RunConfig.build(**{key: value})
    assert getattr(RunConfig.build(**{key: -18.0}), key) == -18.0


def test_unknown_method_and_missing_camera_are_config_errors(open_sky, tmp_path):
    from dr_fg.errors import ConfigError

    with pytest.raises(ConfigError, match="unknown method"):
        RunConfig.build(methods=("vo", "kalman"))
    with pytest.raises(ConfigError, match="camera"):
        Pipeline(open_sky, RunConfig.build(methods=("vo",))).run(tmp_path)


def test_all_runs_what_a_drive_without_camera_can_and_says_what_it_left_out(open_sky, tmp_path):
    """'all' on a drive without images: the methods that need no camera run (the run.toml names them),
    the VO methods and joint-novo (the same graph as joint there) are reported as not run, each with
    its reason; a named VO method still fails, and 'all' beside other names is refused."""
    from dr_fg.errors import ConfigError
    from dr_fg.pipeline import CAMERA_METHODS, METHODS, resolve_methods

    out = Pipeline(open_sky, RunConfig.build(methods=("all",))).run(tmp_path / "all")
    ran = ("imu+gps-tc", "joint", "joint-batch")
    assert tuple(out.results) == ran
    assert tuple(out.metrics["methods"]) == ran
    assert tomllib.loads((out.out_dir / "run.toml").read_text())["config"]["methods"] == list(ran)
    skipped = out.metrics["skipped_methods"]
    assert set(skipped) == {*CAMERA_METHODS, "joint-novo"}
    assert all("camera" in reason for reason in skipped.values())
    assert set(ran) | set(skipped) == set(METHODS)
    for name in ran:
        assert (out.out_dir / f"trajectory_{name}.tum").is_file()
    # on a drive with images 'all' is every method; names are kept as given
    drive = load_drive(open_sky)
    assert resolve_methods(("all",), replace(drive, camera=object())) == (tuple(METHODS), {})
    assert resolve_methods(("vo", "joint"), drive) == (("vo", "joint"), {})
    with pytest.raises(ConfigError, match="stands alone"):
        RunConfig.build(methods=("all", "vo"))


def test_calibration_before_its_first_estimate(open_sky):
    """'first-estimate' holds the first online wheel scale and gyro bias over at least the fit's
    innovation_min_samples references back to the drive's start; 'prior' keeps scale 1 and bias 0 there.
    After the first estimate both agree."""
    from dr_fg.pipeline import accepted_conventional, calibrate, reference_series
    from dr_fg.products import gnss_products
    from dr_fg.staged.calibration import fit_gyro_bias, fit_wheel_scale

    drive = load_drive(open_sky)
    gnss = gnss_products(drive.gnss, drive.ephemerides, drive.origin)
    config = RunConfig()
    held = calibrate(drive, gnss, config)
    causal = calibrate(drive, gnss, RunConfig(calibration_start="prior"))
    changed = np.flatnonzero(causal.wheel_scale != 1.0)
    assert changed.size and changed[0] > 0
    first = changed[0]
    assert np.all(causal.wheel_scale[:first] == 1.0)
    # the value held back is the online estimate at the n-th accepted reference, not at the first
    v = gnss.velocity
    fixes, _, body_speed, _ = accepted_conventional(drive, gnss, config, drive.can.yaw_rate_radps)
    speed, heading = reference_series(fixes, body_speed)
    can = drive.can
    scale_fit = fit_wheel_scale(can.t_s, can.wheel_speed_mps, v.t_gps_s, speed, config=config.wheel_scale)
    bias_fit = fit_gyro_bias(
        can.t_s,
        can.yaw_rate_radps,
        v.t_gps_s,
        heading,
        ref_speed_mps=speed,
        wheel_speed_mps=can.wheel_speed_mps,
        config=config.gyro_bias,
    )

    def nth_estimate(online: np.ndarray, n_used: np.ndarray, n: int, every: np.ndarray) -> float:
        i = np.flatnonzero(np.isfinite(online) & (n_used >= n))[0]
        assert i > np.flatnonzero(np.isfinite(every))[0]  # a later estimate than the first
        return online[i]

    n = config.wheel_scale.innovation_min_samples
    # the scale: the first in force (its references span min_reference_seconds), not the first made
    expected = nth_estimate(scale_fit.scale_in_force, scale_fit.n_used_online, n, scale_fit.scale_online)
    np.testing.assert_array_equal(held.wheel_scale[:first], expected)
    np.testing.assert_array_equal(held.wheel_scale[first:], causal.wheel_scale[first:])
    b = np.flatnonzero(causal.gyro_bias_radps != 0.0)[0]
    assert np.all(causal.gyro_bias_radps[:b] == 0.0)
    n = config.gyro_bias.innovation_min_samples
    expected = nth_estimate(bias_fit.bias_online, bias_fit.n_used_online, n, bias_fit.bias_online)
    np.testing.assert_array_equal(held.gyro_bias_radps[:b], expected)
    np.testing.assert_array_equal(held.gyro_bias_radps[b:], causal.gyro_bias_radps[b:])


def test_a_bad_first_reference_does_not_set_the_start_calibration():
    """The wheel scale held before the first references comes from the first online fit over ten
    references, and each online fit leaves out the samples of its own history that it puts more than
    max_innovation_mps off, so a short stretch of references 13 % off (a reflection) is dropped once
    the good ones outweigh it (bug: on simulated seed 5 one Doppler speed 9 % off first held the scale
    9 % off for the first 21 s, then, diluted in the first ten, 1.4 % off for a minute)."""
    from dr_fg.pipeline import _start_value
    from dr_fg.staged.calibration import fit_wheel_scale

    t = np.arange(0.0, 60.0, 0.0125)
    wheel = np.full(t.size, 8.0)
    ref_t = np.round(np.arange(0.0, 60.0, 0.05), 2)
    ref = np.full(ref_t.size, np.nan)
    bad = (ref_t >= 20.0) & (ref_t <= 20.2)
    ref[bad] = 8.0 * 0.87  # 0.2 s off
    ref[ref_t >= 21.5] = 8.0 * 0.97  # the true scale 0.97
    fit = fit_wheel_scale(t, wheel, ref_t, ref)
    # the variation test takes the first two samples of each stretch (no trailing window yet); the
    # other three bad ones pass every test of the screening and are then left out of the fit
    n_bad = fit.screening.n_rejected_innovation
    assert n_bad == bad.sum() - 2 and not fit.screening.accepted[bad].any()
    good = np.flatnonzero(fit.screening.accepted)
    assert ref[good[0]] == 8.0 * 0.97
    # until ten samples are in, nothing is checked: the fit keeps both ...
    g = 10 - n_bad - 1  # good samples at the ninth sample
    assert fit.scale_online[good[g - 1]] == pytest.approx((n_bad * 0.87 + g * 0.97) / (n_bad + g), abs=1e-12)
    # ... and at the tenth, the bad ones are 0.8 g / (3 + g) m/s off, the good 2.4 / (3 + g): 0.56, 0.24
    assert fit.scale_online[good[g]] == pytest.approx(0.97, abs=1e-12)
    start = _start_value(RunConfig(), fit.scale_online, fit.n_used_online, 10, 1.0)
    assert start == pytest.approx(0.97, abs=1e-12)
    prior = _start_value(RunConfig(calibration_start="prior"), fit.scale_online, fit.n_used_online, 10, 1.0)
    assert prior == 1.0


def test_a_walking_gyro_bias_reaches_the_calibration(open_sky, open_sky_run, tmp_path):
    """``[gyro_bias] bias_walk_radps`` reaches the calibration: its online bias, written with the run,
    is the filter's (not the paper's fit) and tracks the simulated bias (truth/sensors.npz) as closely
    over this 300 m drive (measured 0.0079 deg/s RMS either way; long drives are where it gains, README)."""
    walk = RunConfig.model_validate({"methods": ["imu+gps-tc"], "gyro_bias": {"bias_walk_radps": 1.75e-5}})
    runs = {"walk": Pipeline(open_sky, walk).run(tmp_path), "paper": open_sky_run}
    truth = np.load(open_sky / "truth" / "sensors.npz")
    bias, err = {}, {}
    for name, run in runs.items():
        states = np.load(run.out_dir / "states_calibration.npz")
        bias[name] = states["gyro_bias_radps"]
        known = bias[name] != 0.0  # before the first estimate the bias is 0
        true_bias = np.interp(states["t_s"], truth["t_gps_s"], truth["gyro_bias_radps"])
        err[name] = np.degrees(np.sqrt(np.mean((bias[name] - true_bias)[known] ** 2)))
    assert not np.array_equal(bias["walk"], bias["paper"])
    assert err["walk"] < 0.01 and err["walk"] <= 1.05 * err["paper"]
    figures = {name: run.metrics["methods"]["imu+gps-tc"]["error_per_100m_m"] for name, run in runs.items()}
    assert figures["walk"] == pytest.approx(figures["paper"], rel=0.1)  # measured 0.0302 and 0.0301


def test_the_c_n0_template_leaves_out_the_reflected_signals_and_the_run_counts_them(tmp_path):
    """[tc] nlos_cn0_deficit_db on a simulated canyon, against the simulator's own path of each signal:
    it leaves out reflected ones only, nearly all of them (the simulator separates them cleanly: README)."""
    drive = simulate("shinjuku", tmp_path / "canyon", seed=3, length_m=250.0, camera=False)
    cfg = RunConfig.build(methods=("imu+gps-tc",), tc={"nlos_cn0_deficit_db": 6.0})
    run = Pipeline(drive, cfg).run(tmp_path / "results")
    counted = run.metrics["tc_cn0"]
    loaded = load_drive(drive)
    g = gnss_products(loaded.gnss, loaded.ephemerides, loaded.origin)
    truth = np.load(drive / "truth" / "gnss_truth.npz")
    path = truth["path_class"][:, [list(truth["prn"]).index(p) for p in g.obs.prn]]
    with np.errstate(invalid="ignore"):
        usable = np.isfinite(g.prr_mps) & (g.el_rad >= np.radians(10.0)) & (g.obs.cn0_dbhz >= 20.0)
    assert counted["n_signals"] == usable.sum()
    # from 30 s on (the template learned from the signals before), reflected signals and no other
    assert counted["in_force_s"] == pytest.approx(30.0)
    late = (g.t_gps_s >= g.t_gps_s[0] + 30.0)[:, None]
    reflected = usable & late & (path == 2)
    assert 0.99 * reflected.sum() <= counted["n_signals_excluded"] <= reflected.sum()
    assert reflected.sum() > 0.2 * (usable & late).sum()
    assert np.all(np.diff(counted["template_cn0_dbhz"]) >= 0.0) and counted["deficit_db"] == 6.0
    # the results folder keeps which signals they were, for the viewer
    kept = read_results(run.out_dir).gnss.tc_cn0_excluded
    assert kept.sum() == counted["n_signals_excluded"] and not (kept & ~reflected).any()
    assert "tc_cn0" not in Pipeline(drive, RunConfig.build(methods=("imu+gps-tc",))).estimate(loaded)[2]


def test_the_run_reports_the_observation_records_it_did_not_read(open_sky, open_sky_run):
    assert open_sky_run.metrics["gnss_records_not_read"] == {}  # the simulator writes GPS L1 only
    drive = load_drive(open_sky)
    counts = {"Galileo": 1200, "GPS without L1 C/A": 3}
    other = replace(drive, gnss=replace(drive.gnss, records_not_read=counts))
    _, _, metrics = Pipeline(open_sky, RunConfig.build(methods=("imu+gps-tc",))).estimate(other)
    assert metrics["gnss_records_not_read"] == counts
    assert metrics["methods"] == open_sky_run.metrics["methods"]  # the counts change nothing else
