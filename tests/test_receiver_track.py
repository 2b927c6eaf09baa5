"""The receiver track for the line of sight from a dead-reckoned trajectory (dr_fg.receiver_track)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dr_fg.constants import C_MPS
from dr_fg.errors import ConfigError, DataError
from dr_fg.frames import ecef_to_enu, enu_to_ecef, rot_zyx
from dr_fg.gnss.ephemeris import satellite_states_at_reception
from dr_fg.gnss.geometry import elevation_azimuth
from dr_fg.io import load_drive
from dr_fg.io.containers import Origin
from dr_fg.io.results_reader import read_results
from dr_fg.pipeline import Pipeline, RunConfig, dead_reckoned_products
from dr_fg.products import ReceiverPositions, gnss_products
from dr_fg.receiver_track import (
    SOURCE_DEAD_RECKONED,
    _lower_quartile,
    dead_reckoned_positions,
    pseudorange_shift,
)
from dr_fg.sim import simulate
from dr_fg.sim.raytrace import PATH_NLOS
from dr_fg.trajectory import Trajectory

ORIGIN = Origin(lat_deg=35.69, lon_deg=139.70, height_m=40.0)
LEVER = np.array([1.2, -0.3, 1.5])


def arc(n=300):
    """A body trajectory turning through 90 deg at 10 m/s, 20 Hz, and its antenna positions (ENU m)."""
    t = 1000.0 + 0.05 * np.arange(n)
    yaw = np.linspace(0.3, 0.3 + np.pi / 2, n)
    step = 0.5 * np.column_stack([np.cos(yaw), np.sin(yaw), np.zeros(n)])
    p = np.cumsum(step, axis=0)
    R = rot_zyx(yaw, np.zeros(n), np.zeros(n))
    antenna = p + np.einsum("nij,j->ni", R, LEVER)
    return Trajectory(t, p, R), antenna


def fixes_rx(antenna_enu, fix_enu):
    """Receiver positions holding ``fix_enu`` as the single-point fixes (the track itself does not
    matter to the dead-reckoned one)."""
    fix = enu_to_ecef(fix_enu, ORIGIN)
    return ReceiverPositions(enu_to_ecef(antenna_enu, ORIGIN), np.ones(len(fix), int), fix)


def test_the_track_is_moved_onto_the_fixes_among_gross_outliers():
    """Truth = the dead-reckoned track plus an unknown start error; 70 % of the fixes scatter by 3 m
    about the truth, 30 % lie 100-400 m off (reflected pseudoranges). The moved track lies on the truth
    within half a metre, and the offset is the start error."""
    traj, antenna = arc()
    start_error = np.array([15.0, -40.0, 5.0])
    rng = np.random.default_rng(3)
    n = len(traj.t_s)
    fix = antenna + start_error + rng.normal(0.0, 3.0, (n, 3))
    gross = rng.random(n) < 0.3
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    fix[gross] += direction[gross] * rng.uniform(100.0, 400.0, (gross.sum(), 1))
    fix[::17] = np.nan  # epochs without a fix
    rx, off = dead_reckoned_positions(fixes_rx(antenna, fix), traj.t_s, traj, ORIGIN, LEVER)
    got = ecef_to_enu(rx.pos_ecef_m, ORIGIN)
    assert np.abs(got - (antenna + start_error)).max() < 0.5
    np.testing.assert_allclose(off.offset_enu_m, np.broadcast_to(start_error, (300, 3)), atol=0.5)
    assert off.n_fixes == np.count_nonzero(np.isfinite(fix).all(axis=1))
    # the fixes within 30 m pull (a 3 m scatter in 3-D stays inside), the gross ones do not
    valid = np.isfinite(fix).all(axis=1)
    assert off.n_used == np.count_nonzero(valid & ~gross)
    assert np.all(rx.source == SOURCE_DEAD_RECKONED)
    assert rx.fix_ecef_m is not None and np.array_equal(
        np.isnan(rx.fix_ecef_m), np.isnan(enu_to_ecef(fix, ORIGIN))
    )


def test_exact_fixes_give_the_antenna_through_its_lever_arm_and_a_shift_is_undone():
    """Independent formula: with exact fixes the track is body + R_enu_body lever at every epoch, GNSS
    epochs between the poses included (positions and the level body's yaw linear between poses), and
    before the first pose the first is held; shifting the dead-reckoned trajectory changes only the
    offset."""
    traj, antenna = arc()
    t = np.concatenate([[traj.t_s[0] - 0.5], traj.t_s[::3] + 0.01])  # one epoch before the poses
    body = np.column_stack([np.interp(t, traj.t_s, traj.p_enu_m[:, k]) for k in range(3)])
    yaw = np.interp(t, traj.t_s, np.linspace(0.3, 0.3 + np.pi / 2, len(traj.t_s)))
    expected = body + np.einsum("nij,j->ni", rot_zyx(yaw, np.zeros(t.size), np.zeros(t.size)), LEVER)
    rx = fixes_rx(expected, expected)
    a, off_a = dead_reckoned_positions(rx, t, traj, ORIGIN, LEVER)
    np.testing.assert_allclose(ecef_to_enu(a.pos_ecef_m, ORIGIN), expected, atol=1e-6)
    np.testing.assert_allclose(off_a.offset_enu_m, 0.0, atol=1e-6)
    shift = np.array([-7.0, 3.0, 0.5])
    moved = Trajectory(traj.t_s, traj.p_enu_m + shift, traj.R_enu_body)
    b, off_b = dead_reckoned_positions(rx, t, moved, ORIGIN, LEVER)
    np.testing.assert_allclose(b.pos_ecef_m, a.pos_ecef_m, atol=1e-6)
    np.testing.assert_allclose(off_b.offset_enu_m, np.broadcast_to(-shift, (len(t), 3)), atol=1e-6)


def test_a_drifting_track_is_followed_window_by_window():
    """Forty minutes of dead reckoning that drifts 60 m away from the truth (east, linearly) under
    fixes that scatter by 3 m: the 600 s windows follow the drift to within 5 m (the ends, where a
    window is one-sided, included), where one offset for the whole drive leaves up to 30 m."""
    n = 2400
    t = 1000.0 + 1.0 * np.arange(n)
    truth = np.column_stack([8.0 * (t - t[0]), np.zeros(n), np.zeros(n)])
    drift = np.column_stack([0.025 * (t - t[0]), np.zeros(n), np.zeros(n)])
    traj = Trajectory(t, truth - drift, np.broadcast_to(np.eye(3), (n, 3, 3)))
    rx = fixes_rx(truth, truth + np.random.default_rng(4).normal(0.0, 3.0, (n, 3)))
    windowed, _ = dead_reckoned_positions(rx, t, traj, ORIGIN, np.zeros(3))
    single, _ = dead_reckoned_positions(rx, t, traj, ORIGIN, np.zeros(3), window_s=1e5)
    err_w = np.linalg.norm(ecef_to_enu(windowed.pos_ecef_m, ORIGIN) - truth, axis=1)
    err_1 = np.linalg.norm(ecef_to_enu(single.pos_ecef_m, ORIGIN) - truth, axis=1)
    assert err_w.max() < 5.0 and err_1.max() > 25.0


def test_a_track_without_fixes_is_refused():
    traj, antenna = arc(20)
    ecef = enu_to_ecef(antenna, ORIGIN)
    with pytest.raises(DataError, match="needs single-point fixes"):
        dead_reckoned_positions(ReceiverPositions(ecef, np.zeros(20, int)), traj.t_s, traj, ORIGIN, LEVER)
    with pytest.raises(DataError, match="needs single-point fixes"):
        no_fix = ReceiverPositions(ecef, np.ones(20, int), np.full((20, 3), np.nan))
        dead_reckoned_positions(no_fix, traj.t_s, traj, ORIGIN, LEVER)
    with pytest.raises(DataError, match="19 fixes for 20 GNSS epochs"):
        dead_reckoned_positions(fixes_rx(antenna[:19], antenna[:19]), traj.t_s, traj, ORIGIN, LEVER)


@pytest.fixture(scope="module")
def canyon(tmp_path_factory):
    path = simulate("shinjuku", tmp_path_factory.mktemp("sim") / "c", seed=3, length_m=250.0, camera=False)
    return path, load_drive(path)


def _error_m(drive, rx):
    """Distance of receiver positions (ReceiverPositions, or ENU m) from the simulated antenna, m."""
    ref = drive.reference
    truth = np.column_stack([np.interp(drive.gnss.t_gps_s, ref.t_s, ref.p_enu_m[:, k]) for k in range(3)])
    truth[:, 2] += drive.antenna_lever_arm_m[2]  # the simulated car stays level
    enu = rx if isinstance(rx, np.ndarray) else ecef_to_enu(rx.pos_ecef_m, drive.origin)
    return np.linalg.norm(enu - truth, axis=1)


def test_a_run_on_the_dead_reckoned_track_sees_the_receiver_where_it_is(canyon):
    """On a simulated canyon drive the first imu+gps-tc pass puts the receiver several times closer to
    the truth than the track through the fixes, every product is computed on it, and metrics.json
    says what was done; by default nothing of it happens."""
    path, drive = canyon
    cfg = RunConfig.build(methods=("imu+gps-tc",), receiver_track="dead-reckoning")
    ctx, _, metrics = Pipeline(path, cfg).estimate(drive)
    base_ctx, _, base_metrics = Pipeline(path, RunConfig.build(methods=("imu+gps-tc",))).estimate(drive)
    assert "receiver_track" not in base_metrics
    assert np.all(ctx.gnss.rx.source == SOURCE_DEAD_RECKONED)
    new, old = _error_m(drive, ctx.gnss.rx), _error_m(drive, base_ctx.gnss.rx)
    assert np.median(new) < 0.5 * np.median(old) and np.percentile(new, 95) < 0.5 * np.percentile(old, 95)
    track = metrics["receiver_track"]
    assert track["source"] == "dead-reckoning" and 0 < track["n_fixes_used"] <= track["n_fixes"]
    shift = track["pseudorange_shift"]
    assert shift["n_windows"] == shift["n_windows_solved"] == 1
    assert 0 < shift["n_inliers"] < shift["n_pseudoranges"]  # the canyon reflects some
    again = gnss_products(drive.gnss, drive.ephemerides, drive.origin, rx=ctx.gnss.rx)
    np.testing.assert_array_equal(again.los_enu, ctx.gnss.los_enu)
    assert not np.allclose(ctx.gnss.los_enu, base_ctx.gnss.los_enu, equal_nan=True)


def test_the_results_folder_keeps_the_receiver_positions(canyon, tmp_path):
    path, drive = canyon
    cfg = RunConfig.build(methods=("imu+gps-tc",), receiver_track="dead-reckoning")
    run = Pipeline(path, cfg).run(tmp_path)
    kept = read_results(run.out_dir).gnss
    rx = gnss_products(drive.gnss, drive.ephemerides, drive.origin).rx  # recomputed: the default track
    assert np.all(kept.rx_source == SOURCE_DEAD_RECKONED)
    assert np.median(_error_m(drive, kept.rx_enu_m)) < 0.5 * np.median(_error_m(drive, rx))


def test_a_static_receiver_or_a_first_pass_without_headings_keeps_the_fixes(canyon):
    path, drive = canyon
    gnss = gnss_products(drive.gnss, drive.ephemerides, drive.origin)
    static = replace(gnss, rx=ReceiverPositions(gnss.rx.pos_ecef_m, np.zeros(gnss.t_gps_s.size, int)))
    kept, why = dead_reckoned_products(drive, static, RunConfig())
    assert kept is static and why == {
        "source": "fixes",
        "reason": "a static receiver (the file's APPROX POSITION)",
    }
    blind = RunConfig.build(tc={"min_satellites": 40})  # no window can pass: no TC heading at all
    kept, why = dead_reckoned_products(drive, gnss, blind)
    assert kept is gnss and why["source"] == "fixes"
    assert why["reason"].startswith("the first imu+gps-tc pass failed: no accepted absolute heading")
    one = drive.gnss.pseudorange_m.copy()
    one[:, 1:] = np.nan  # the fixes of the full observations, then pseudoranges without a geometry
    _, why = dead_reckoned_products(
        replace(drive, gnss=replace(drive.gnss, pseudorange_m=one)), gnss, RunConfig()
    )
    assert why["source"] == "dead-reckoning" and why["pseudorange_shift"] == {
        "reason": "no window of the drive has a pseudorange geometry to shift the track by"
    }
    with pytest.raises(DataError, match="receiver positions of shape"):
        gnss_products(
            drive.gnss, drive.ephemerides, drive.origin, rx=replace(gnss.rx, pos_ecef_m=np.zeros((3, 3)))
        )


def _truth_ecef(drive):
    """The simulated antenna at the GNSS epochs, ECEF m (the car stays level)."""
    ref = drive.reference
    truth = np.column_stack([np.interp(drive.gnss.t_gps_s, ref.t_s, ref.p_enu_m[:, k]) for k in range(3)])
    truth[:, 2] += drive.antenna_lever_arm_m[2]
    return enu_to_ecef(truth, drive.origin)


def _pseudoranges(drive, x_ecef, nlos_fraction, seed, clock_m=None):
    """Noise-free pseudoranges of the drive's tracked signals at the antenna ``x_ecef`` (independent
    formula: range to the satellite states at reception + a clock per epoch - c dts), a random
    ``nlos_fraction`` of them 50-300 m longer; the observations carrying them and that NLOS mask."""
    rng = np.random.default_rng(seed)
    n, tracked = drive.gnss.n_epochs, np.isfinite(drive.gnss.pseudorange_m)
    clock = rng.uniform(-300.0, 300.0, n) if clock_m is None else clock_m
    nlos = rng.random(tracked.shape) < nlos_fraction
    excess = np.where(nlos, rng.uniform(50.0, 300.0, nlos.shape), 0.0)
    obs = drive.gnss
    for _ in range(3):  # the pseudorange sets the transmit time, so the satellite state: to a fixed point
        sat = satellite_states_at_reception(obs, drive.ephemerides, x_ecef)
        pr = np.linalg.norm(sat.pos_ecef_m - x_ecef[:, None, :], axis=-1) + clock[:, None]
        pr += excess - C_MPS * sat.clock_bias_s
        obs = replace(obs, pseudorange_m=np.where(tracked & sat.valid, pr, np.nan))
    return obs, nlos & np.isfinite(obs.pseudorange_m)


def _track(x_ecef, drive):
    return ReceiverPositions(x_ecef, np.full(len(x_ecef), SOURCE_DEAD_RECKONED), x_ecef.copy())


def test_the_pseudoranges_shift_a_track_onto_the_antenna_among_reflections(canyon):
    """Exact pseudoranges at the simulated antenna, a third of them reflected (50-300 m longer), and a
    track 28 m off: the shifted track lies on the antenna to 5 cm and the shift is the error; what is
    counted as used is independently recounted, the inliers are the direct signals, and the signals it
    finds too long the reflected ones."""
    _, drive = canyon
    x = _truth_ecef(drive)
    obs, nlos = _pseudoranges(drive, x, 1.0 / 3.0, seed=8)
    error_enu = np.array([12.0, -25.0, 4.0])
    track = enu_to_ecef(ecef_to_enu(x, drive.origin) - error_enu, drive.origin)
    rx, shift = pseudorange_shift(_track(track, drive), obs, drive.ephemerides, drive.origin)
    assert np.linalg.norm(rx.pos_ecef_m - x, axis=1).max() < 0.05
    np.testing.assert_allclose(shift.shift_enu_m, np.broadcast_to(error_enu, track.shape), atol=0.05)
    assert rx.source is not None and np.all(rx.source == SOURCE_DEAD_RECKONED)
    sat = satellite_states_at_reception(obs, drive.ephemerides, track)
    el, _ = elevation_azimuth(track[:, None, :], sat.pos_ecef_m)
    usable = np.isfinite(obs.pseudorange_m) & np.isfinite(obs.cn0_dbhz) & (el >= np.radians(10.0))
    usable &= (usable.sum(axis=1) >= 2)[:, None]
    assert shift.n_pseudoranges == usable.sum()
    # the inliers are the direct signals, but for an epoch whose usable signals are all reflected: its
    # clock takes one of them, and another within the scale of it counts
    direct = (usable & ~nlos).sum()
    assert abs(shift.n_inliers - direct) <= 0.03 * direct
    # what it calls too long is reflected, every one; of the reflected ones on epochs with a direct one to
    # take the clock from it finds 91 % (not all: the lower quartile can start an epoch's clock on a
    # reflected one, and a weak signal's 2 sigma can exceed a 50 m excess)
    findable = usable & nlos & (usable & ~nlos).any(axis=1)[:, None]
    assert not (shift.longer & ~nlos).any()
    assert (shift.longer & findable).sum() >= 0.85 * findable.sum()
    assert shift.n_windows == shift.n_windows_solved == 1  # a drive shorter than the window


def test_a_common_clock_changes_no_shift_and_an_exact_track_is_not_moved(canyon):
    """Invariance: every epoch's receiver clock is absorbed (a clock of 0 or of 3e5 m gives the same
    shift). Reduction: without reflections the track at the antenna stays where it is."""
    _, drive = canyon
    x = _truth_ecef(drive)
    n = drive.gnss.n_epochs
    track = _track(enu_to_ecef(ecef_to_enu(x, drive.origin) + [3.0, 1.0, -2.0], drive.origin), drive)
    shifts = []
    for clock in (np.zeros(n), np.full(n, 3e5)):
        obs, _ = _pseudoranges(drive, x, 0.2, seed=9, clock_m=clock)
        shifts.append(pseudorange_shift(track, obs, drive.ephemerides, drive.origin)[1].shift_enu_m)
    # 3e5 m of clock moves the transmit time by 1 ms: the satellites by 4 m along their orbit
    np.testing.assert_allclose(shifts[0], shifts[1], atol=0.02)
    obs, _ = _pseudoranges(drive, x, 0.0, seed=10)
    _, exact = pseudorange_shift(_track(x, drive), obs, drive.ephemerides, drive.origin)
    np.testing.assert_allclose(exact.shift_enu_m, 0.0, atol=1e-3)


def test_a_drifting_track_is_shifted_window_by_window(canyon):
    """A track whose error grows by 6 m east over the drive: short windows follow it to within 1 m,
    where one shift for the drive leaves 2.5 m or more at its ends."""
    _, drive = canyon
    x = _truth_ecef(drive)
    obs, _ = _pseudoranges(drive, x, 0.2, seed=11)
    t = drive.gnss.t_gps_s
    drift = np.column_stack([6.0 * (t - t[0]) / (t[-1] - t[0]), np.zeros(t.size), np.zeros(t.size)])
    track = _track(enu_to_ecef(ecef_to_enu(x, drive.origin) - drift, drive.origin), drive)
    span = t[-1] - t[0]
    windowed, _ = pseudorange_shift(track, obs, drive.ephemerides, drive.origin, window_s=span / 4.0)
    single, _ = pseudorange_shift(track, obs, drive.ephemerides, drive.origin)
    assert np.linalg.norm(windowed.pos_ecef_m - x, axis=1).max() < 1.0
    assert np.linalg.norm(single.pos_ecef_m - x, axis=1).max() > 2.5


def test_a_pseudorange_shift_needs_a_finite_track_and_a_geometry(canyon):
    _, drive = canyon
    x = _truth_ecef(drive)
    holed = x.copy()
    holed[5] = np.nan
    with pytest.raises(DataError, match="needs a finite track at all"):
        pseudorange_shift(_track(holed, drive), drive.gnss, drive.ephemerides, drive.origin)
    one = drive.gnss.pseudorange_m.copy()
    one[:, 1:] = np.nan  # a single satellite per epoch: every epoch's clock takes it all
    with pytest.raises(DataError, match="no window of the drive has a pseudorange geometry"):
        pseudorange_shift(
            _track(x, drive), replace(drive.gnss, pseudorange_m=one), drive.ephemerides, drive.origin
        )


def test_the_clocks_start_from_the_lower_quartile_as_numpy_computes_it():
    rng = np.random.default_rng(12)
    r = rng.normal(0.0, 50.0, (500, 12))
    r[rng.random(r.shape) < 0.6] = np.nan
    r[:, 3] = 7.0  # every row holds one value at least
    np.testing.assert_allclose(_lower_quartile(r), np.nanpercentile(r, 25.0, axis=1), rtol=0, atol=1e-12)


def test_long_pseudoranges_leave_their_dopplers_out_of_the_tc_heading(canyon):
    """exclude_long_pseudoranges on a simulated canyon drive: the Dopplers removed are the signals the
    pseudorange shift found too long, counted, and nearly all of them reflected in the simulation's
    own truth; everything else, and the conventional velocity, is as without the option."""
    path, drive = canyon
    base = RunConfig.build(methods=("imu+gps-tc",), receiver_track="dead-reckoning")
    cfg = base.model_copy(update={"exclude_long_pseudoranges": True})
    gnss = gnss_products(drive.gnss, drive.ephemerides, drive.origin)
    kept, why = dead_reckoned_products(drive, gnss, base)
    cut, why_cut = dead_reckoned_products(drive, gnss, cfg)
    assert "long_pseudoranges" not in why
    out = np.isfinite(kept.prr_mps) & np.isnan(cut.prr_mps)
    np.testing.assert_array_equal(np.isnan(cut.prr_mps), np.isnan(kept.prr_mps) | out)
    np.testing.assert_array_equal(cut.prr_mps[~out], kept.prr_mps[~out])
    assert why_cut["long_pseudoranges"] == {
        "n_dopplers_excluded": int(out.sum()),
        "n_dopplers": int(np.isfinite(kept.prr_mps).sum()),
    }
    np.testing.assert_array_equal(cut.velocity.v_enu_mps, kept.velocity.v_enu_mps)
    truth = np.load(path / "truth" / "gnss_truth.npz")
    columns = [list(truth["prn"]).index(p) for p in drive.gnss.prn]
    reflected = truth["path_class"][:, columns] == PATH_NLOS
    assert out.sum() > 100 and (out & reflected).sum() >= 0.95 * out.sum()


def test_the_results_folder_keeps_the_signals_left_out_by_their_pseudoranges(canyon, tmp_path):
    path, drive = canyon
    settings = {"receiver_track": "dead-reckoning", "exclude_long_pseudoranges": True}
    cfg = RunConfig.build(methods=("imu+gps-tc",), **settings)
    run = Pipeline(path, cfg).run(tmp_path)
    kept = read_results(run.out_dir).gnss
    counted = run.metrics["receiver_track"]["long_pseudoranges"]["n_dopplers_excluded"]
    assert kept.long_pseudorange is not None and kept.long_pseudorange.sum() == counted > 0
    fixes = gnss_products(drive.gnss, drive.ephemerides, drive.origin)
    products, _ = dead_reckoned_products(drive, fixes, cfg)
    np.testing.assert_array_equal(kept.long_pseudorange, products.long_pseudorange)
    default = Pipeline(path, RunConfig.build(methods=("imu+gps-tc",))).run(tmp_path / "default")
    assert read_results(default.out_dir).gnss.long_pseudorange is None


def test_long_pseudoranges_need_the_dead_reckoned_track():
    with pytest.raises(ConfigError, match='exclude_long_pseudoranges needs receiver_track = "dead-rec'):
        RunConfig.build(exclude_long_pseudoranges=True)
