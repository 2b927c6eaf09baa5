"""The wheel scale refined by the TC windows (:mod:`dr_fg.staged.tc_scale`) against an independent
prefix-median reference, with its causality, its reductions and the inputs it refuses."""

from __future__ import annotations

import numpy as np
import pytest

from dr_fg.errors import DataError
from dr_fg.staged.tc_scale import refine_wheel_scale, running_median


def _reference(t, scale, tc_t, eps, accepted, min_windows):
    """The definition, written out: at each time the median of the scales measured by the windows
    accepted up to it, once there are min_windows of them."""
    s = np.interp(tc_t, t, scale) * (1.0 + eps)
    out = scale.copy()
    for i, ti in enumerate(t):
        mine = accepted & (tc_t <= ti)
        if mine.sum() >= min_windows:
            out[i] = np.median(s[mine])
    return out


@pytest.fixture
def windows():
    rng = np.random.default_rng(7)
    t = np.arange(0.0, 60.0, 0.01)  # CAN at 100 Hz
    scale = 1.02 + 0.001 * np.tanh(t / 10.0)  # an online scale that settles
    tc_t = np.arange(0.05, 60.0, 0.1)  # TC epochs at 10 Hz
    eps = 0.003 + 0.002 * rng.standard_normal(tc_t.size)
    accepted = rng.random(tc_t.size) < 0.6
    eps[~accepted & (rng.random(tc_t.size) < 0.5)] = np.nan  # unsolved windows are NaN, and not accepted
    return t, scale, tc_t, eps, accepted


def test_running_median_is_the_median_of_every_prefix():
    rng = np.random.default_rng(3)
    x = np.round(rng.standard_normal(301), 1)  # ties included
    np.testing.assert_allclose(running_median(x), [np.median(x[: i + 1]) for i in range(x.size)])


def test_refined_scale_matches_the_definition(windows):
    t, scale, tc_t, eps, accepted = windows
    out = refine_wheel_scale(t, scale, tc_t, eps, accepted, min_windows=50)
    expected = _reference(t, scale, tc_t, eps, accepted, 50)
    np.testing.assert_allclose(out.wheel_scale, expected, rtol=0, atol=1e-12)
    assert out.n_windows == accepted.sum()
    assert out.t_in_force_s == tc_t[accepted][49]
    s = np.interp(tc_t, t, scale) * (1.0 + eps)
    assert out.final == np.median(s[accepted])


def test_the_refined_scale_is_causal(windows):
    """Windows after a time do not change the scale before it."""
    t, scale, tc_t, eps, accepted = windows
    before = refine_wheel_scale(t, scale, tc_t, eps, accepted, min_windows=20).wheel_scale
    later = eps.copy()
    later[tc_t > 30.0] += 0.05
    after = refine_wheel_scale(t, scale, tc_t, later, accepted, min_windows=20).wheel_scale
    np.testing.assert_array_equal(after[t < 30.0], before[t < 30.0])
    assert np.all(after[t > 45.0] > before[t > 45.0])


def test_reductions(windows):
    """eps = 0 on a constant scale gives that scale; too few windows leave the paper's scale as it was."""
    t, _, tc_t, _, accepted = windows
    flat = np.full(t.size, 1.03)
    out = refine_wheel_scale(t, flat, tc_t, np.zeros(tc_t.size), accepted, min_windows=10)
    np.testing.assert_allclose(out.wheel_scale, flat, rtol=1e-15)
    few = refine_wheel_scale(t, flat, tc_t, np.full(tc_t.size, 0.01), accepted, min_windows=10**6)
    np.testing.assert_array_equal(few.wheel_scale, flat)
    assert np.isnan(few.final) and np.isnan(few.t_in_force_s) and few.n_windows == accepted.sum()


def test_a_scale_off_is_recovered_through_reflected_windows():
    """The paper's scale 0.3 % high; the windows see it through 0.2 % of noise, and a tenth of them are
    pulled 3 % off by reflections: the median lands within 0.06 % of the truth (one-sided outliers
    shift it by about 0.14 sigma), where a mean is 0.3 % off."""
    rng = np.random.default_rng(11)
    true = 1.035
    t = np.arange(0.0, 100.0, 0.01)
    scale = np.full(t.size, true * 1.003)
    tc_t = np.arange(0.0, 100.0, 0.1)
    eps = true / scale[0] - 1.0 + 0.002 * rng.standard_normal(tc_t.size)
    reflected = rng.random(tc_t.size) < 0.1
    eps[reflected] += 0.03
    out = refine_wheel_scale(t, scale, tc_t, eps, np.ones(tc_t.size, bool), min_windows=50)
    assert out.final == pytest.approx(true, rel=6e-4)
    assert abs(np.mean(scale[0] * (1 + eps)) / true - 1) > 2e-3


def test_bad_inputs_are_refused(windows):
    t, scale, tc_t, eps, accepted = windows
    k = int(np.flatnonzero(accepted)[5])
    broken = eps.copy()
    broken[k] = np.nan
    with pytest.raises(DataError) as info:
        refine_wheel_scale(t, scale, tc_t, broken, accepted, min_windows=5)
    assert info.value.epoch == k and "no finite speed-scale error" in str(info.value)
    with pytest.raises(DataError, match="bools of shape"):
        refine_wheel_scale(t, scale, tc_t, eps, accepted[:-1], min_windows=5)
    with pytest.raises(DataError, match="bools of shape"):
        refine_wheel_scale(t, scale, tc_t, eps, accepted.astype(int), min_windows=5)
    back = tc_t.copy()
    back[9] = back[8]
    with pytest.raises(DataError, match="time does not increase"):
        refine_wheel_scale(t, scale, back, eps, accepted, min_windows=5)
    with pytest.raises(DataError, match="at least 1"):
        refine_wheel_scale(t, scale, tc_t, eps, accepted, min_windows=0)
