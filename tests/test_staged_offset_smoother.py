"""The random-walk smoother of the correction's block offsets: against the dense least squares it
solves, its two limits (the paper's block means, one mean), invariance, the likelihood's choice of the
random walk and of the sigmas' scale, outliers, degenerate input, and the smoothed correction on a
drifting VO with noisy headings."""

from __future__ import annotations

import numpy as np
import pytest
from test_staged_correction import T_GNSS, TRUTH, YAW_ALONE, aligned_vo, true_fixes

from dr_fg.errors import ConfigError, DataError
from dr_fg.evaluate import heading_error
from dr_fg.frames import wrap_angle
from dr_fg.staged.calibration import fit_gyro_bias
from dr_fg.staged.correction import CorrectionConfig, HeadingFixes, correct_heading
from dr_fg.staged.dead_reckoning import dead_reckon
from dr_fg.staged.offset_smoother import DIFFUSE_RAD2, fit_noise, smooth_offsets
from dr_fg.trajectory import Trajectory


def measurements(seed=0, n=60, q=1e-6, sigma=0.0035):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(1.0, 3.0, n))
    truth = np.cumsum(rng.normal(0.0, np.sqrt(q * np.diff(t, prepend=t[0]))))
    var = (sigma * rng.uniform(0.5, 2.0, n)) ** 2
    return t, truth + rng.normal(0.0, np.sqrt(var)), var, truth


def dense_least_squares(t, z, var, q, turn=None, a=0.0):
    """min sum (z - x)^2 / var + sum (x_i+1 - x_i)^2 / (q dt + a dturn^2) + x_0^2 / DIFFUSE, by the
    normal equations."""
    n = t.size
    A = np.diag(1.0 / var)
    A[0, 0] += 1.0 / DIFFUSE_RAD2
    w = 1.0 / (q * np.diff(t) + a * np.diff(np.zeros(n) if turn is None else turn) ** 2)
    for i in range(n - 1):
        A[i : i + 2, i : i + 2] += w[i] * np.array([[1.0, -1.0], [-1.0, 1.0]])
    return np.linalg.solve(A, z / var)


def turning(t, seed=8):
    """An unwrapped yaw that turns 90 deg in 10 s now and then and keeps straight in between, rad."""
    rng = np.random.default_rng(seed)
    rate = np.where(np.sin(t / 20.0) > 0.7, np.radians(9.0), 0.0) * rng.choice([-1.0, 1.0])
    return np.concatenate([[0.0], np.cumsum(rate[1:] * np.diff(t))])


@pytest.mark.parametrize("q", [1e-9, 1e-6, 1e-4])
def test_the_smoother_solves_the_random_walk_least_squares(q):
    t, z, var, _ = measurements()
    x, inlier = smooth_offsets(t, z, var, q)
    np.testing.assert_allclose(x, dense_least_squares(t, z, var, q), atol=1e-12)
    assert inlier.all()
    # a common scale of the variances is the same problem as q / scale
    x2, _ = smooth_offsets(t, z, var, 3.0 * q, variance_scale=3.0)
    np.testing.assert_allclose(x2, dense_least_squares(t, z, 3.0 * var, 3.0 * q), atol=1e-12)
    # and a turn term adds a dturn^2 to each step's variance
    turn = turning(t)
    x3, _ = smooth_offsets(t, z, var, q, turn_rad=turn, turn_walk=1e-4)
    np.testing.assert_allclose(x3, dense_least_squares(t, z, var, q, turn, 1e-4), atol=1e-12)


def test_its_limits_are_the_block_means_and_one_weighted_mean():
    t, z, var, _ = measurements(seed=1)
    # the paper's blocks, but for the diffuse start's pull on the first (var / DIFFUSE)
    np.testing.assert_allclose(smooth_offsets(t, z, var, 1e3)[0], z, atol=1e-6)
    mean = np.sum(z / var) / np.sum(1.0 / var)
    np.testing.assert_allclose(smooth_offsets(t, z, var, 0.0)[0], mean, atol=1e-9)


def test_a_common_offset_shifts_the_smoothed_offsets_alike():
    t, z, var, _ = measurements(seed=2)
    shift = smooth_offsets(t, z + 0.01, var, 1e-6)[0] - smooth_offsets(t, z, var, 1e-6)[0]
    # the zero-mean diffuse start holds it back by var / DIFFUSE at most
    np.testing.assert_allclose(shift, 0.01, rtol=1e-4)


def test_a_restart_splits_the_smoothing():
    t, z, var, _ = measurements(seed=3)
    seg = (np.arange(t.size) >= 25).astype(int)
    both = smooth_offsets(t, z, var, 1e-6, seg)[0]
    np.testing.assert_allclose(both[:25], smooth_offsets(t[:25], z[:25], var[:25], 1e-6)[0], atol=1e-15)
    np.testing.assert_allclose(both[25:], smooth_offsets(t[25:], z[25:], var[25:], 1e-6)[0], atol=1e-15)


@pytest.mark.parametrize(("q", "scale"), [(1e-8, 1.0), (1e-6, 4.0), (1e-6, 0.25)])
def test_the_likelihood_finds_the_random_walk_and_the_sigmas_scale(q, scale):
    """Within one grid step (a factor 10^0.25 in q, 2 in the variance) of the truth on 2000
    measurements, whose true variances are ``scale`` times those stated; no turn term without turns."""
    t, z, var, truth = measurements(seed=4, n=2000, q=q)
    z = truth + np.sqrt(scale) * (z - truth)
    q_fit, a_fit, c_fit = fit_noise(t, z, var)
    assert abs(np.log10(q_fit / q)) <= 0.25 and abs(np.log2(c_fit / scale)) <= 1.0 and a_fit == 0.0


def test_the_likelihood_finds_a_drift_that_comes_with_the_turns():
    """Offsets that move by 1 % of each angle turned (a = 1e-4), and not in time: the turn term comes
    out within one grid step (a factor 10^0.5), the walk in time below 0.05 deg a minute."""
    rng = np.random.default_rng(9)
    t = np.cumsum(rng.uniform(1.0, 3.0, 2000))
    turn = turning(t)
    truth = np.cumsum(rng.normal(0.0, 0.01 * np.abs(np.diff(turn, prepend=0.0))))
    var = np.full(t.size, np.radians(0.2) ** 2)
    z = truth + rng.normal(0.0, np.sqrt(var))
    q_fit, a_fit, c_fit = fit_noise(t, z, var, turn_rad=turn)
    assert abs(np.log10(a_fit / 1e-4)) <= 0.5 and q_fit < 1e-8 and c_fit == 1.0


def test_an_outlier_is_left_out_and_counted():
    """One block 3 deg off among offsets of 0.2 deg noise: the Gaussian smoother is pulled towards it,
    the mixture leaves it out (and no other)."""
    t, z, var, _ = measurements(seed=7, n=80, q=1e-8)
    z[40] += np.radians(3.0)
    plain, _ = smooth_offsets(t, z, var, 1e-8)
    robust, inlier = smooth_offsets(t, z, var, 1e-8, outlier_span_rad=np.radians(20.0))
    assert np.flatnonzero(~inlier).tolist() == [40]
    clean, _ = smooth_offsets(np.delete(t, 40), np.delete(z, 40), np.delete(var, 40), 1e-8)
    np.testing.assert_allclose(np.delete(robust, 40), clean, atol=1e-12)
    assert np.abs(np.delete(plain, 40) - clean).max() > np.radians(0.02)  # 3 deg over ~80 blocks


@pytest.mark.parametrize("outlier_span_rad", [None, np.radians(20.0)])
def test_the_fit_is_the_same_when_numpy_raises_on_underflow(outlier_span_rad):
    """A block 30 deg off underflows the Gaussian density of the tighter grid triples. Under
    ``np.errstate(all="raise")`` (as a caller, or a library at import, may set it) the fit and the
    smoothing come out as under numpy's default error state, and nothing raises."""
    t, z, var, _ = measurements(seed=7, n=80, q=1e-8)
    z[40] += np.radians(30.0)
    fitted = fit_noise(t, z, var, outlier_span_rad=outlier_span_rad)
    smoothed, inlier = smooth_offsets(t, z, var, fitted[0], outlier_span_rad=outlier_span_rad)
    with np.errstate(all="raise"):
        assert fit_noise(t, z, var, outlier_span_rad=outlier_span_rad) == fitted
        again, inlier_again = smooth_offsets(t, z, var, fitted[0], outlier_span_rad=outlier_span_rad)
    np.testing.assert_array_equal(again, smoothed)
    np.testing.assert_array_equal(inlier_again, inlier)


def test_the_likelihood_needs_three_linked_measurements():
    t, z, var, _ = measurements(seed=5, n=4)
    assert fit_noise(t, z, var, segment=[0, 1, 1, 2]) == (1e-2, 0.0, 1.0)  # the grid's largest q: blocks
    assert fit_noise(t, z, var)[0] < 1e-2


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (([0.0, 1.0], [0.0, 0.1], [1e-4]), "1-D of one length"),
        (([0.0, 1.0], [0.0, np.nan], [1e-4, 1e-4]), "not finite"),
        (([0.0, 1.0], [0.0, 0.1], [1e-4, 0.0]), "not positive"),
        (([1.0, 0.0], [0.0, 0.1], [1e-4, 1e-4]), r"time decreases \(1.0 then 0.0\)"),
    ],
)
def test_bad_input_is_refused(args, match):
    with pytest.raises(DataError, match=match):
        smooth_offsets(*args, 1e-6)
    with pytest.raises(DataError, match="intensity"):
        smooth_offsets([0.0, 1.0], [0.0, 0.1], [1e-4, 1e-4], -1.0)
    with pytest.raises(DataError, match="variance scale"):
        smooth_offsets([0.0, 1.0], [0.0, 0.1], [1e-4, 1e-4], 1e-6, variance_scale=0.0)


def noisy_fixes(seed=6, sigma_deg=0.3):
    """True headings with white noise of ``sigma_deg`` held over each 1 s (overlapping windows share
    their errors), and that sigma stated."""
    rng = np.random.default_rng(seed)
    true = true_fixes()
    held = rng.normal(0.0, np.radians(sigma_deg), int(T_GNSS.size / 20) + 1)[np.arange(T_GNSS.size) // 20]
    sigma = np.full(T_GNSS.size, np.radians(sigma_deg))
    return HeadingFixes(T_GNSS, true.heading_rad + held, true.accepted, sigma)


def heading_rms_deg(traj: Trajectory) -> float:
    ref = TRUTH.trajectory(70.0)
    return float(np.degrees(np.sqrt(np.mean(heading_error(traj, ref)[1] ** 2))))


def test_the_smoothed_correction_averages_the_noise_a_slow_drift_leaves():
    """A VO drifting 0.05 deg/min (0.05 deg over the drive) and headings 0.3 deg noisy, their noise
    held over each 1 s: the paper's 2 s blocks keep 0.3 / sqrt(2) of it (0.24 deg measured, with the
    drift), the smoothed offsets 0.04 deg. A VO drifting 3 deg per minute gets a random walk more than
    100 times faster, and stays better than the blocks too (0.11 against 0.24 deg)."""
    fixes = noisy_fixes()
    smoothed = YAW_ALONE.model_copy(update={"offset": "smoothed"})
    slow = aligned_vo(np.radians(0.05) / 60.0)
    rms_block = heading_rms_deg(correct_heading(slow, fixes, config=YAW_ALONE).trajectory)
    res = correct_heading(slow, fixes, config=smoothed)
    rms_smooth = heading_rms_deg(res.trajectory)
    assert rms_block == pytest.approx(0.24, abs=0.02) and rms_smooth < 0.06
    fast = aligned_vo(np.radians(3.0) / 60.0)
    res_fast = correct_heading(fast, fixes, config=smoothed)
    assert res_fast.walk_rad2ps > 100.0 * res.walk_rad2ps
    rms_fast_block = heading_rms_deg(correct_heading(fast, fixes, config=YAW_ALONE).trajectory)
    assert heading_rms_deg(res_fast.trajectory) < 0.15 < 0.2 < rms_fast_block
    # steps keep their lengths, and a given random walk is used as given
    np.testing.assert_allclose(
        np.linalg.norm(np.diff(res.trajectory.p_enu_m, axis=0), axis=1),
        np.linalg.norm(np.diff(slow.p_enu_m, axis=0), axis=1),
        atol=1e-9,
    )
    given = correct_heading(slow, fixes, config=smoothed.model_copy(update={"offset_walk_rad2ps": 1e-7}))
    assert given.walk_rad2ps == 1e-7


def test_the_smoothed_correction_needs_sigmas():
    fixes = true_fixes()
    with pytest.raises(ConfigError, match="sigma"):
        correct_heading(aligned_vo(0.0), fixes, config=CorrectionConfig(offset="smoothed"))


def test_a_restart_separates_the_smoothed_offsets_either_side():
    """Headings 1 deg off before a restart at 31 s and -2 deg after it: each stretch takes its own
    offset, exactly; without the restart the random walk joins them."""
    true = true_fixes()
    late = T_GNSS - T_GNSS[0] >= 31.0
    fixes = HeadingFixes(
        T_GNSS,
        true.heading_rad + np.radians(np.where(late, -2.0, 1.0)),
        true.accepted,
        np.full(T_GNSS.size, 0.005),
    )
    vo = aligned_vo(0.0)
    smoothed = YAW_ALONE.model_copy(update={"offset": "smoothed", "offset_walk_rad2ps": 1e-8})
    split = correct_heading(vo, fixes, config=smoothed, restarts_t_s=[T_GNSS[0] + 31.0])
    err = np.degrees(wrap_angle(split.trajectory.yaw_rad - TRUTH.yaw(vo.t_s - T_GNSS[0])))
    after = vo.t_s - T_GNSS[0] >= 31.0
    np.testing.assert_allclose(err[~after], 1.0, atol=1e-3)
    np.testing.assert_allclose(err[after], -2.0, atol=1e-3)
    joined = correct_heading(vo, fixes, config=smoothed)
    err = np.degrees(wrap_angle(joined.trajectory.yaw_rad - TRUTH.yaw(vo.t_s - T_GNSS[0])))
    assert np.ptp(err) < 1.0  # one slow walk cannot jump by 3 deg


def test_on_a_real_gyro_the_turn_term_takes_up_a_timing_error(adis_drive):
    """The rtklibexplorer car's ADIS16465 (9 minutes, curvy roads), dead-reckoned on its bias fitted to
    the RTK course, corrected by that course with 0.5 deg of noise held over each 1 s (seeded). The
    offset between the two is not a slow drift alone: the IMU stamps run late (57 ms, estimated in
    test_can_timing) and the course is the antenna's, whose lever arm the recording does not give, so
    the offset moves in every turn. Measured: the blocks 0.42 deg RMS, smoothed 0.38 with a turn term of
    5.6 % of the angle turned; with the 57 ms taken off, 0.39 and 0.34 with 1.8 %. Without the turn term
    the smoothed heading was the worse one (0.55 and 0.40 deg, walks of 3.3 and 1.9 deg a minute)."""
    t_imu, rate, t_ref, course, speed = adis_drive
    rng = np.random.default_rng(1)
    held = rng.normal(0.0, np.radians(0.5), int(t_ref[-1] - t_ref[0]) + 1)[(t_ref - t_ref[0]).astype(int)]
    sigma = np.full(t_ref.size, np.radians(0.5))
    fixes = HeadingFixes(t_ref, wrap_angle(course + held), np.ones(t_ref.size, bool), sigma)
    figures = {}
    for shift in (0.0, -0.057):
        t = t_imu + shift
        bias = fit_gyro_bias(t, rate, t_ref, course, ref_speed_mps=speed).bias_radps
        speed_at = np.interp(t, t_ref, speed)
        dr = dead_reckon(t, speed_at, rate, p0_enu_m=np.zeros(3), yaw0_rad=course[0], bias_radps=bias)
        for offset in ("block", "smoothed"):
            res = correct_heading(dr, fixes, config=CorrectionConfig(remove_crab=False, offset=offset))
            err = wrap_angle(res.trajectory.yaw_at(t_ref) - course)
            turn = None if res.turn_walk is None else 100.0 * np.sqrt(res.turn_walk)
            figures[shift, offset] = (float(np.degrees(np.sqrt(np.mean(err**2)))), turn)
    assert figures[0.0, "block"][0] == pytest.approx(0.42, abs=0.01)
    assert figures[0.0, "smoothed"] == pytest.approx((0.38, 5.6), abs=0.05)
    assert figures[-0.057, "block"][0] == pytest.approx(0.39, abs=0.01)
    assert figures[-0.057, "smoothed"] == pytest.approx((0.34, 1.8), abs=0.05)
