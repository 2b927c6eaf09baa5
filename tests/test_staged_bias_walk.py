"""The gyro-bias fit with a walking bias (``[gyro_bias] bias_walk_radps``): its Kalman filter against an
independent batch least squares, the paper's fit, a bias that ramps, a stop, invariances and bad input."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from dr_fg.errors import ConfigError, DataError
from dr_fg.frames import wrap_angle
from dr_fg.staged.bias_walk import filter_bias_walk, transition
from dr_fg.staged.calibration import GyroBiasConfig, fit_gyro_bias
from dr_fg.staged.dead_reckoning import gyro_heading_at

WALK = GyroBiasConfig(bias_walk_radps=np.radians(0.002))
"""0.002 deg/s/sqrt(s): the simulator's bias random walk."""


def filter_inputs(seed=3, n=500, scale=True):
    """References at 5 Hz of ``e = 0.3 - b tau + k C`` with noise, some missing, and two stops."""
    rng = np.random.default_rng(seed)
    t = 0.2 * np.arange(n)
    turned = 0.8 * np.sin(t / 9.0) if scale else np.zeros(n)
    sigma = np.radians(0.5)
    e = 0.3 - 0.01 * t + (0.02 * turned if scale else 0.0) + rng.normal(0.0, sigma, n)
    cand = rng.random(n) > 0.1
    info = np.zeros(n)
    info[[40, 41, 42, 300]] = [2e5, 2e5, 2e5, 5e4]  # stops: the rate measures b = 0.01 there
    info_rate = info * (0.01 + rng.normal(0.0, 1e-4, n))
    return t, np.where(cand, e, np.nan), np.full(n, sigma**-2), turned, cand, info, info_rate


def batch_least_squares(t, e, weight, turned, cand, info, info_rate, upto, prior_b, prior_k):
    """Independent: (h0, b, k) by numpy lstsq of the weighted rows up to index ``upto`` (inclusive)."""
    use = cand[: upto + 1]
    tau = t[: upto + 1] - t[0]
    rows = [np.column_stack([np.ones(use.sum()), -tau[use], turned[: upto + 1][use]])]
    rhs = [e[: upto + 1][use]]
    w = [np.sqrt(weight[: upto + 1][use])]
    G = info[: upto + 1].sum()
    rows += [np.array([[0.0, 1.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]), np.array([[0.0, 0.0, 1.0]])]
    rhs += [np.array([info_rate[: upto + 1].sum() / G if G else 0.0]), np.array([0.0]), np.array([0.0])]
    w += [np.array([np.sqrt(G)]), np.array([np.sqrt(prior_b)]), np.array([np.sqrt(prior_k)])]
    A = np.vstack(rows) * np.concatenate(w)[:, None]
    y = np.concatenate(rhs) * np.concatenate(w)
    keep = np.concatenate(w) > 0
    return np.linalg.lstsq(A[keep], y[keep], rcond=None)[0]


PRIOR_B = 1.0 / np.radians(1.0) ** 2
"""The bias prior's information of the default config (1 deg/s)."""


def run_filter(inputs, *, walk=0.0, arw=0.0, prior_b=PRIOR_B, prior_k=1.0 / 0.02**2, **kw):
    gate = dict(gate_rad=np.radians(2.0), gate_min_samples=10**9, gate_max_sigma_radps=1.0) | kw
    return filter_bias_walk(
        *inputs, walk_radps=walk, arw_rad=arw, bias_prior_info=prior_b, scale_prior_info=prior_k, **gate
    )


@pytest.mark.parametrize("scale", [True, False])
def test_without_a_walk_the_filter_is_the_growing_history_least_squares(scale):
    inputs = filter_inputs(scale=scale)
    prior_k = 1.0 / 0.02**2 if scale else 0.0
    f = run_filter(inputs, prior_k=prior_k)
    assert f.accepted.sum() == inputs[4].sum()  # the gate is off here
    for i in (30, 41, 120, 299, 300, inputs[0].size - 1):
        h0, b, k = batch_least_squares(*inputs, upto=i, prior_b=PRIOR_B, prior_k=prior_k)
        assert f.bias_radps[i] == pytest.approx(b, rel=1e-7, abs=1e-12)
        assert f.scale_correction[i] == pytest.approx(k if scale else 0.0, rel=1e-6, abs=1e-12)
        assert f.phi_rad[i] == pytest.approx(h0 - b * (inputs[0][i] - inputs[0][0]), abs=1e-9)


@pytest.mark.parametrize("n", [2, 3])
def test_the_transition_is_the_continuous_model_discretised(n):
    """Independent: Van Loan's matrix exponential of the continuous model (Van Loan 1978)."""
    dt, walk, arw = 0.37, np.radians(0.01), np.radians(0.02)
    A = np.zeros((n, n))
    A[0, 1] = -1.0  # d phi / dt = -b
    Qc = np.zeros((n, n))
    Qc[0, 0], Qc[1, 1] = arw**2, walk**2
    M = expm(np.block([[-A, Qc], [np.zeros((n, n)), A.T]]) * dt)
    F_ref = M[n:, n:].T
    Q_ref = F_ref @ M[:n, n:]
    F, Q = transition(dt, walk, arw, n)
    np.testing.assert_allclose(F, F_ref, rtol=0, atol=1e-15)
    np.testing.assert_allclose(Q, Q_ref, rtol=1e-10, atol=1e-30)


def test_without_data_the_bias_sigma_grows_as_its_walk():
    """No reference and no stop: the bias keeps its prior and its variance grows by walk^2 per second."""
    t, e, weight, turned, _, info, info_rate = filter_inputs(scale=False)
    none = np.zeros(t.size, dtype=bool)
    walk = np.radians(0.01)
    f = run_filter((t, e, weight, turned, none, 0.0 * info, 0.0 * info_rate), walk=walk, prior_k=0.0)
    np.testing.assert_allclose(f.bias_sigma_radps, np.sqrt(1.0 / PRIOR_B + walk**2 * (t - t[0])), rtol=1e-12)
    assert np.all(f.bias_radps == 0.0) and not f.accepted.any() and np.all(np.isnan(f.residual_rad))


def ramp_drive(seed=12):
    """A 20-minute drive whose bias ramps by 0.05 deg/s from 5 to 15 minutes (a gyro warming up),
    references at 2 Hz with 0.5 deg of noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 1200.0, 0.02)
    true_rate = 0.1 * np.sin(t / 15.0)
    bias = np.radians(0.3) + np.radians(0.05) * np.clip((t - 300.0) / 600.0, 0.0, 1.0)
    rate = true_rate + bias + rng.normal(0.0, np.radians(0.05), t.size)
    t_ref = np.arange(0.05, 1200.0, 0.5)
    turned = np.concatenate([[0.0], np.cumsum(0.5 * (true_rate[1:] + true_rate[:-1]) * 0.02)])
    ref = 0.4 + np.interp(t_ref, t, turned) + rng.normal(0.0, np.radians(0.5), t_ref.size)
    return t, rate, t_ref, ref, np.full(t_ref.size, 8.0), np.interp(t_ref, t, bias)


def test_a_walking_bias_is_followed_where_the_growing_history_is_locked_out():
    """Measured: over the last 4 minutes the walk fit stays within 0.009 deg/s of the ramped bias (the
    120 s memory 0.014, the growing history 0.044, which turns away all of its last 600 headings: 1187
    in all, the memory 33); the walk fit turns away 2 headings in all."""
    t, rate, t_ref, ref, speed, truth = ramp_drive()
    walk = fit_gyro_bias(t, rate, t_ref, ref, ref_speed_mps=speed, config=WALK)
    paper = fit_gyro_bias(t, rate, t_ref, ref, ref_speed_mps=speed)
    faded = fit_gyro_bias(t, rate, t_ref, ref, ref_speed_mps=speed, config=GyroBiasConfig(memory_s=120.0))
    late = t_ref > 960.0

    def worst(fit):
        return np.degrees(np.max(np.abs(fit.bias_online[late] - truth[late])))

    assert worst(walk) < 0.01 < worst(faded) < 0.02 < 0.04 < worst(paper)
    assert walk.n_rejected < 5 and walk.screening.late_innovation_rejections()[0] == 0
    assert faded.n_rejected < 100 < 1000 < paper.n_rejected
    # the growing history is locked out at the end: it turns away every late heading and says so
    assert (
        paper.screening.late_innovation_rejections() == (600, 600) == (600, np.count_nonzero(t_ref > 900.0))
    )
    assert faded.screening.late_innovation_rejections()[0] < 60
    # before the ramp all three know the bias; the final value is the last online one
    early = (t_ref > 200.0) & (t_ref < 300.0)
    for fit in (walk, paper, faded):
        assert np.degrees(np.max(np.abs(fit.bias_online[early] - truth[early]))) < 0.01
    assert walk.bias_radps == walk.bias_online[-1] and walk.sigma_radps == walk.sigma_online[-1]
    assert np.all(np.diff(walk.n_used_online) >= 0) and walk.n_used_online[-1] == walk.n_used


def test_a_stop_gives_the_walked_bias_at_once():
    """Headings for the first 5 minutes only, then a canyon: the bias steps by 0.05 deg/s at 6 minutes
    and the car stops for 10 s at 8 minutes. The walk fit takes the stop's reading; the growing history
    averages it with 5 minutes of headings that knew the old bias."""
    rng = np.random.default_rng(4)
    t = np.arange(0.0, 600.0, 0.01)
    bias = np.radians(np.where(t < 360.0, 0.3, 0.35))
    wheel = np.where((t > 480.0) & (t < 490.0), 0.0, 8.0)
    true_rate = np.where(wheel > 0, 0.1 * np.sin(t / 12.0), 0.0)
    rate = true_rate + bias + rng.normal(0.0, np.radians(0.05), t.size)
    t_ref = np.arange(0.1, 600.0, 0.2)
    turned = np.concatenate([[0.0], np.cumsum(0.5 * (true_rate[1:] + true_rate[:-1]) * 0.01)])
    ref = np.interp(t_ref, t, turned) + rng.normal(0.0, np.radians(0.5), t_ref.size)
    ref[t_ref > 300.0] = np.nan
    speed = np.full(t_ref.size, 8.0)
    kw = dict(ref_speed_mps=speed, wheel_speed_mps=wheel)
    walk = fit_gyro_bias(t, rate, t_ref, ref, config=WALK, **kw)
    paper = fit_gyro_bias(t, rate, t_ref, ref, **kw)
    after = t_ref > 490.0
    assert np.degrees(np.max(np.abs(walk.bias_online[after] - np.radians(0.35)))) < 0.005
    assert np.degrees(np.min(np.abs(paper.bias_online[after] - np.radians(0.35)))) > 0.02
    # the sigma grows through the canyon, but once known the bias stays reported
    canyon = (t_ref > 310.0) & (t_ref < 480.0)
    assert np.all(np.diff(walk.sigma_online[canyon]) > 0) and np.all(np.isfinite(walk.bias_online[canyon]))


def test_a_common_heading_offset_and_a_mirror_change_nothing_but_the_sign():
    t, rate, t_ref, ref, speed, _ = ramp_drive(seed=13)
    fit = fit_gyro_bias(t, rate, t_ref, ref, ref_speed_mps=speed, config=WALK)
    shifted = fit_gyro_bias(t, rate, t_ref, wrap_angle(ref + 2.0), ref_speed_mps=speed, config=WALK)
    np.testing.assert_allclose(shifted.bias_online, fit.bias_online, rtol=0, atol=1e-12)
    assert np.array_equal(shifted.screening.accepted, fit.screening.accepted)
    mirror = fit_gyro_bias(t, -rate, t_ref, wrap_angle(-ref), ref_speed_mps=speed, config=WALK)
    np.testing.assert_allclose(mirror.bias_online, -fit.bias_online, rtol=0, atol=1e-12)


def test_the_scale_correction_is_estimated_with_a_walking_bias():
    """A gyro 2 % slow in scale through +-60 deg swings: the walk fit with the scale prior recovers it."""
    rng = np.random.default_rng(4)
    t = np.arange(0.0, 200.0, 0.01)
    rate = 0.15 * np.sin(2 * np.pi * t / 45.0)
    yaw = 2.5 + np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * 0.01)])
    t_ref = np.arange(0.1, 200.0, 0.2)
    ref = wrap_angle(np.interp(t_ref, t, yaw) + rng.normal(0.0, np.radians(0.5), t_ref.size))
    gyro = rate / 1.02 + 0.01 + rng.normal(0.0, 0.002, t.size)
    cfg = GyroBiasConfig(bias_walk_radps=np.radians(0.002), scale_prior_sigma=0.02)
    fit = fit_gyro_bias(t, gyro, t_ref, ref, ref_speed_mps=np.full(t_ref.size, 8.0), config=cfg)
    assert fit.scale_correction == pytest.approx(0.02, abs=2e-3)
    assert abs(fit.scale_correction - 0.02) < 4 * fit.scale_correction_sigma
    assert fit.bias_radps == pytest.approx(0.01, abs=2e-4)


def test_bad_settings_and_input_raise():
    with pytest.raises(ConfigError, match="set one of them"):
        GyroBiasConfig(memory_s=120.0, bias_walk_radps=1e-5)
    with pytest.raises(ConfigError, match="bias_walk_radps"):
        GyroBiasConfig(bias_walk_radps=0.0)
    inputs = list(filter_inputs())
    bad_t = inputs.copy()
    bad_t[0] = inputs[0].copy()
    bad_t[0][7] = bad_t[0][6]
    with pytest.raises(DataError, match="increase") as err:
        run_filter(bad_t)
    assert err.value.epoch == 7
    bad_w = inputs.copy()
    bad_w[2] = inputs[2].copy()
    bad_w[2][np.argmax(inputs[4])] = 0.0
    with pytest.raises(DataError, match="weight > 0"):
        run_filter(bad_w)
    with pytest.raises(DataError, match="shape"):
        run_filter([inputs[0][:-1]] + inputs[1:])
    with pytest.raises(DataError, match="must be >= 0"):
        run_filter(inputs, walk=-1e-5)
    # no heading and no stop: the bias never becomes known
    t = np.arange(0.0, 30.0, 0.01)
    t_ref = np.arange(0.1, 30.0, 0.2)
    with pytest.raises(DataError, match="stays uncertain"):
        fit_gyro_bias(
            t,
            np.zeros(t.size),
            t_ref,
            np.full(t_ref.size, np.nan),
            ref_speed_mps=np.ones(t_ref.size),
            config=WALK,
        )


def test_on_a_real_gyro_the_walk_does_no_harm_where_headings_come_and_go(adis_drive):
    """The rtklibexplorer car's ADIS16465 (9 minutes; a stable MEMS gyro, so its bias barely walks),
    with its RTK course as the reference only 20 s in every 60 s (then 10 s in 70 s): the heading carried
    by the online bias from the last reference through each gap. Measured, RMS over the gaps: the
    paper's fit 1.668 and 3.072 deg, a walk of 0.001 deg/s/sqrt(s) 1.659 and 3.010 (0.002: 1.902 and
    3.016). The gaps' error is mostly not the bias: the course is the antenna's and the stamps run late."""
    t_imu, rate, t_ref, course, speed = adis_drive
    t = t_imu - 0.057  # the IMU stamps' lateness (test_can_timing)
    for on, off, expected in ((20.0, 40.0, (1.668, 1.659)), (10.0, 60.0, (3.072, 3.010))):
        avail = (t_ref - t_ref[0]) % (on + off) < on
        ref = np.where(avail, course, np.nan)
        last = np.maximum.accumulate(np.where(avail, np.arange(t_ref.size), -1))
        gap = ~avail & (last >= 0)
        rms = []
        for cfg in (GyroBiasConfig(), GyroBiasConfig(bias_walk_radps=1.75e-5)):
            fit = fit_gyro_bias(t, rate, t_ref, ref, ref_speed_mps=speed, config=cfg)
            H = gyro_heading_at(t, rate - fit.bias_at(t, 0.0), t_ref)
            carried = course[last[gap]] + H[gap] - H[last[gap]]
            rms.append(np.degrees(np.sqrt(np.mean(wrap_angle(carried - course[gap]) ** 2))))
        np.testing.assert_allclose(rms, expected, atol=0.01)
