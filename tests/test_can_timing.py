"""The CAN time-offset estimate (dr_fg.can_timing) on seeded synthetic drives: against an exact search
over shifted logs, a mirror invariance, outliers, a drive without turns and bad input; and the CAN
clock seconds off, on the real RAV4 log and a simulated drive stamped in UTC."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import rav4_speeds
from scipy.integrate import cumulative_trapezoid

from dr_fg.can_timing import can_clock_lag, check_can_clock, estimate_can_time_offset
from dr_fg.errors import DataError
from dr_fg.frames import wrap_angle

T0 = 1_400_000_000.0


def true_rate(t_rel, turns_at=(20.0, 55.0, 90.0, 125.0)):
    """Four 90-degree turns of 6 s (a raised-cosine rate), straight between, and a 0.2 deg/s bias drift."""
    rate = np.zeros_like(t_rel)
    for k, start in enumerate(turns_at):
        inside = (t_rel >= start) & (t_rel <= start + 6.0)
        sign = 1.0 if k % 2 == 0 else -1.0
        rate[inside] += sign * (np.pi / 2 / 6.0) * (1.0 - np.cos(2 * np.pi * (t_rel[inside] - start) / 6.0))
    return rate


def drive(offset_s, seed, *, heading_noise_deg=0.3, turns=True):
    """CAN at 100 Hz whose stamps run ``offset_s`` late (truth at t stamped t + offset), with a gyro
    bias and noise; reference headings at 10 Hz, a random 40 % of them, with noise."""
    rng = np.random.default_rng(seed)
    t_can = T0 + np.arange(0.0, 150.0, 0.01)
    t_true = t_can - offset_s
    rate = true_rate(t_true - T0) if turns else np.zeros_like(t_true)
    measured = rate + np.radians(0.3) + np.radians(0.05) * rng.standard_normal(t_can.size)
    t_ref = T0 + np.arange(1.0, 149.0, 0.1)
    t_ref = t_ref[rng.random(t_ref.size) < 0.4]
    fine = T0 + np.arange(-1.0, 151.0, 0.001)
    heading = 1.0 + np.interp(
        t_ref, fine, cumulative_trapezoid(true_rate(fine - T0) if turns else 0 * fine, fine, initial=0.0)
    )
    heading = heading + np.radians(heading_noise_deg) * rng.standard_normal(t_ref.size)
    return t_can, measured, t_ref, wrap_angle(heading)


def exact_offset(t_can, rate, t_ref, heading, grid_s):
    """The offset minimising the residual of each turn's own intercept and slope when the CAN log is
    shifted by it (no linearisation in the offset): a grid search over whole logs."""
    costs = []
    for d in grid_s:
        H = np.interp(t_ref, t_can - d, cumulative_trapezoid(rate, t_can, initial=0.0))
        e = np.unwrap(wrap_angle(heading - H))
        cost = 0.0
        for start in (20.0, 55.0, 90.0, 125.0):
            m = (t_ref >= T0 + start - 3.0) & (t_ref <= T0 + start + 9.0)
            A = np.stack([np.ones(m.sum()), t_ref[m] - t_ref[m].mean()], axis=1)
            r = e[m] - A @ np.linalg.lstsq(A, e[m], rcond=None)[0]
            cost += float(r @ r)
        costs.append(cost)
    return grid_s[int(np.argmin(costs))]


@pytest.mark.parametrize("offset_s", [0.0, 0.05, -0.08])
def test_the_offset_is_that_of_an_exact_search_and_of_the_truth(offset_s):
    t_can, rate, t_ref, heading = drive(offset_s, seed=3)
    est = estimate_can_time_offset(t_can, rate, t_ref, heading)
    assert est.turn_offset_s.size == 4 and est.n_turns_skipped == 0
    assert abs(est.offset_s - offset_s) < 3 * est.sigma_s
    assert est.sigma_s < 0.006
    grid = np.arange(-0.15, 0.15, 0.0005)
    assert est.offset_s == pytest.approx(exact_offset(t_can, rate, t_ref, heading, grid), abs=0.002)
    assert est.significant() is (offset_s != 0.0)


def test_a_mirrored_drive_gives_the_same_offset():
    t_can, rate, t_ref, heading = drive(0.05, seed=5)
    a = estimate_can_time_offset(t_can, rate, t_ref, heading)
    b = estimate_can_time_offset(t_can, -rate, t_ref, -heading)
    assert b.offset_s == pytest.approx(a.offset_s, abs=1e-9)
    assert b.sigma_s == pytest.approx(a.sigma_s, rel=1e-6)


def test_outlying_headings_are_left_out_and_counted():
    t_can, rate, t_ref, heading = drive(0.05, seed=7)
    # the turns' windows: where the measured rate exceeds 0.1 rad/s, and 3 s either side
    fast = t_can[np.abs(rate) > 0.1]
    runs = np.split(fast, np.flatnonzero(np.diff(fast) > 2.0) + 1)
    turns = np.zeros(t_ref.size, dtype=bool)
    for run in runs:
        turns |= (t_ref >= run[0] - 3.0) & (t_ref <= run[-1] + 3.0)
    assert len(runs) == 4
    bad = np.random.default_rng(0).choice(np.flatnonzero(turns), 12, replace=False)
    heading = heading.copy()
    heading[bad] += np.radians(5.0) * np.sign(np.sin(bad))
    est = estimate_can_time_offset(t_can, rate, t_ref, heading)
    assert est.n_rejected >= 12
    assert est.n_used + est.n_rejected == np.count_nonzero(turns)
    assert abs(est.offset_s - 0.05) < 3 * est.sigma_s


def test_turns_that_disagree_widen_the_sigma():
    """Turn 2's headings lag by 60 ms as though the CAN were late there alone (a reference error that
    follows the turn): its estimate moves far beyond its own sigma, and the combined sigma widens by
    the disagreement."""
    t_can, rate, t_ref, heading = drive(0.0, seed=9, heading_noise_deg=0.1)
    clean = estimate_can_time_offset(t_can, rate, t_ref, heading)
    second = (t_ref >= T0 + 50.0) & (t_ref <= T0 + 66.0)
    biased = heading + np.where(second, 0.06 * true_rate(t_ref - T0), 0.0)
    est = estimate_can_time_offset(t_can, rate, t_ref, biased)
    assert abs(est.turn_offset_s[1]) > 5 * est.turn_sigma_s[1]
    assert est.sigma_s > 3 * clean.sigma_s
    assert not est.significant()


def test_a_drive_without_turns_tells_nothing():
    t_can, rate, t_ref, heading = drive(0.05, seed=11, turns=False)
    est = estimate_can_time_offset(t_can, rate, t_ref, heading)
    assert np.isnan(est.offset_s) and est.sigma_s == np.inf and est.turn_offset_s.size == 0
    assert not est.significant()
    # one turn alone is never significant, however precise
    t_can, rate, t_ref, heading = drive(0.05, seed=11)
    one = t_ref < T0 + 40.0
    est = estimate_can_time_offset(t_can, rate, t_ref[one], heading[one])
    assert est.turn_offset_s.size == 1 and est.n_turns_skipped == 3 and not est.significant()


def test_bad_input_raises():
    t_can, rate, t_ref, heading = drive(0.0, seed=1)
    with pytest.raises(DataError, match="CAN times"):
        estimate_can_time_offset(t_can[::-1], rate, t_ref, heading)
    with pytest.raises(DataError, match="yaw_rate_radps has shape"):
        estimate_can_time_offset(t_can, rate[:-1], t_ref, heading)
    with pytest.raises(DataError, match="reference times"):
        estimate_can_time_offset(t_can, rate, t_ref, heading[:-1])


@pytest.fixture(scope="module")
def late_can(tmp_path_factory):
    """An open-sky drive (seed 0, no camera) whose CAN stamps run 50 ms late."""
    from dr_fg.sim import simulate

    return simulate(
        "open-sky", tmp_path_factory.mktemp("late") / "drive", seed=0, camera=False, can_latency_s=0.05
    )


def test_a_run_estimates_the_offset_and_takes_it_off_when_asked(late_can, tmp_path):
    """Measured: estimate +49 +- 1 ms (three turns); imu+gps-tc 0.345 m per 100 m as logged, 0.024 with
    can_time_offset = 'estimate' (0.023 on the same drive without the delay)."""
    import json

    from dr_fg.pipeline import Pipeline, RunConfig

    assert json.loads((late_can / "truth" / "sensors.json").read_text())["can_latency_s"] == 0.05
    as_logged = Pipeline(late_can, RunConfig.build(methods=("imu+gps-tc",))).run(tmp_path / "a").metrics
    timing = as_logged["can_timing"]
    assert timing["estimated_offset_s"] == pytest.approx(0.05, abs=3 * timing["estimated_sigma_s"])
    assert timing["significant"] and timing["applied_offset_s"] == 0.0 and len(timing["turns"]) >= 2
    assert as_logged["methods"]["imu+gps-tc"]["error_per_100m_m"] > 0.3
    cfg = RunConfig.build(methods=("imu+gps-tc",), can_time_offset="estimate")
    fixed = Pipeline(late_can, cfg).run(tmp_path / "b").metrics
    assert fixed["can_timing"]["applied_offset_s"] == timing["estimated_offset_s"]
    assert fixed["methods"]["imu+gps-tc"]["error_per_100m_m"] < 0.03
    known = Pipeline(late_can, RunConfig.build(methods=("imu+gps-tc",), can_time_offset=0.05)).run(
        tmp_path / "c"
    )
    assert known.metrics["methods"]["imu+gps-tc"]["error_per_100m_m"] < 0.03


def test_the_simulated_latency_is_checked():
    from dr_fg.errors import ConfigError
    from dr_fg.sim.scenarios import scenario

    assert scenario("open-sky", can_latency_s=-0.02).can.latency_s == -0.02
    with pytest.raises(ConfigError, match="can_latency_s"):
        scenario("open-sky", can_latency_s=1.5)


def test_the_real_imu_runs_late_and_a_shift_of_its_stamps_moves_the_estimate_by_as_much(adis_drive):
    """Measured: +57 +- 8 ms over 19 turns. The turns disagree (4-21 ms in the first two minutes, 64-98
    ms after five): the IMU clock may drift within the linear mapping of its time tag, or the RTK course,
    the antenna's, carries ``l_x / V`` from a lever arm the recording does not give. Regressed on
    ``1 / V`` the turns give 0.135 s, about the lag the recording's notes give ('about 0.125 s')."""
    t_imu, rate, t_ref, course, speed = adis_drive
    est = estimate_can_time_offset(t_imu, rate, t_ref, course)
    assert est.significant() and est.turn_offset_s.size >= 15
    assert est.offset_s == pytest.approx(0.057, abs=0.01)
    for shift in (-0.05, 0.04):
        moved = estimate_can_time_offset(t_imu + shift, rate, t_ref, course)
        assert moved.offset_s == pytest.approx(est.offset_s + shift, abs=0.004)
    V = np.interp(est.turn_t_s, t_ref, speed)
    A = np.stack([np.ones_like(V), 1.0 / V], axis=1) / est.turn_sigma_s[:, None]
    lag, _ = np.linalg.lstsq(A, est.turn_offset_s / est.turn_sigma_s, rcond=None)[0]
    assert lag == pytest.approx(0.125, abs=0.015)


def test_an_antenna_lever_arm_written_wrong_looks_like_late_can_and_is_named(tmp_path):
    """The antenna 1.0 m ahead of the rear axle, dataset.toml saying it is over it: in every turn the
    Doppler course leads the body heading by omega l_x / V, as a CAN log l_x / V late would. Measured:
    +206 +- 2 ms over three turns, read as a lever 0.90 m off (the speed in a turn's middle is its
    lowest, so the reading runs short)."""
    import re

    from typer.testing import CliRunner

    from dr_fg.cli import app
    from dr_fg.pipeline import Pipeline, RunConfig
    from dr_fg.sim import simulate

    path = simulate("open-sky", tmp_path / "drive", seed=0, camera=False, antenna_lever_arm_m=(1.0, 0.0, 1.5))
    right = Pipeline(path, RunConfig.build(methods=("imu+gps-tc",))).run(tmp_path / "right").metrics
    assert not right["can_timing"]["significant"]
    toml = path / "dataset.toml"
    toml.write_text(
        re.sub(r"antenna_lever_arm_m = \[\s*1\.0,", "antenna_lever_arm_m = [0.0,", toml.read_text())
    )
    wrong = Pipeline(path, RunConfig.build(methods=("imu+gps-tc",))).run(tmp_path / "wrong").metrics
    timing = wrong["can_timing"]
    assert timing["significant"] and timing["estimated_offset_s"] > 0.15
    assert 0.75 < timing["lever_x_equivalent_m"] < 1.1
    info = CliRunner().invoke(app, ["info", str(path), "--no-verify-images"])
    assert info.exit_code == 0
    assert re.search(
        r"or the antenna about \+0\.\d\d m further ahead than dataset.toml's lever arm says", info.output
    )


# ---- seconds off: the CAN clock against the Doppler speeds (can_clock_lag, check_can_clock) ---------


@pytest.mark.parametrize(("shift_s", "utc"), [(-18.0, True), (5.0, False)])
def test_the_real_rav4_can_clock_passes_as_logged_and_fails_seconds_off(shift_s, utc):
    """The RAV4's CAN speed against its post-processed speed (standing in for the Doppler's; 60 s on a
    highway, 8-20 m/s): as logged the best lag is within 0.1 s of 0, shifted it is the shift, named."""
    t_can, can, t_ref, speed = rav4_speeds()
    logged = can_clock_lag(t_can, can, t_ref, speed, max_lag_s=25.0)
    assert abs(logged.lag_s) <= 0.1 and logged.n_fixes == t_ref.size
    check_can_clock(logged, "can.csv")
    lag = can_clock_lag(t_can + shift_s, can, t_ref, speed, max_lag_s=25.0)
    assert lag.lag_s == pytest.approx(shift_s + logged.lag_s, abs=0.06)
    assert lag.mismatch_mps == pytest.approx(logged.mismatch_mps, rel=0.05)
    with pytest.raises(DataError) as info:
        check_can_clock(lag, "can.csv")
    msg = str(info.value)
    assert msg.startswith(f"can.csv: the CAN stamps run {lag.lag_s:+.1f} s from GPS time"), msg
    assert ("is UTC (the leap seconds)" in msg) == utc, msg


def test_a_steady_speed_or_too_few_fixes_call_nothing_and_bad_input_raises():
    t = T0 + np.arange(0.0, 120.0, 0.01)
    steady = can_clock_lag(t + 18.0, np.full(t.size, 10.0), t[::10], np.full(t[::10].size, 10.0))
    assert steady.mismatch_as_stamped_mps == steady.mismatch_mps == 0.0
    check_can_clock(steady, "can.csv")  # every lag fits a steady speed alike
    stop_go = 5.0 * (1.0 - np.cos(2 * np.pi * (t - T0) / 30.0))
    few = can_clock_lag(t + 18.0, stop_go, t[::600][:19], stop_go[::600][:19])
    assert few.n_fixes == 19 and few.lag_s == pytest.approx(18.0, abs=0.06)
    check_can_clock(few, "can.csv")  # too few fixes to call it
    none = can_clock_lag(t, stop_go, t[:5], np.full(5, np.nan))
    assert none.n_fixes == 0 and np.isnan(none.lag_s)
    with pytest.raises(DataError, match="wheel speeds .* must be finite"):
        can_clock_lag(t, np.where(t > t[5], stop_go, np.nan), t[::600], stop_go[::600])
    with pytest.raises(DataError, match="CAN times: time does not increase"):
        can_clock_lag(t[::-1], stop_go, t[::600], stop_go[::600])


def test_a_run_on_utc_can_stamps_stops_and_runs_with_the_offset_given(late_can, tmp_path):
    """The open-sky drive's CAN stamped 18 s early, as UTC stamps are: the run stops naming can.csv;
    with can_time_offset = -17.95 (the leap seconds less the drive's own 50 ms) it runs as on the drive
    with its 50 ms taken off."""
    import shutil

    from dr_fg.pipeline import Pipeline, RunConfig

    utc = tmp_path / "utc"
    shutil.copytree(late_can, utc)
    lines = (utc / "can.csv").read_text().splitlines()
    rows = [r.split(",") for r in lines[1:]]
    (utc / "can.csv").write_text(
        "\n".join([lines[0], *(",".join([repr(float(r[0]) - 18.0), *r[1:]]) for r in rows)]) + "\n"
    )
    with pytest.raises(DataError, match=r"can\.csv: the CAN stamps run -1[78]\.\d s from GPS time.*UTC"):
        Pipeline(utc, RunConfig.build(methods=("imu+gps-tc",))).run(tmp_path / "a")
    given = Pipeline(utc, RunConfig.build(methods=("imu+gps-tc",), can_time_offset=-17.95)).run(
        tmp_path / "b"
    )
    known = Pipeline(late_can, RunConfig.build(methods=("imu+gps-tc",), can_time_offset=0.05)).run(
        tmp_path / "c"
    )
    err = {k: r.metrics["methods"]["imu+gps-tc"]["error_per_100m_m"] for k, r in (("g", given), ("k", known))}
    assert err["g"] == pytest.approx(err["k"], rel=1e-3) and err["k"] < 0.03, err
