"""The wheel-scale fit's check of its own history (``dr_fg.staged.scale_history``) against the direct
O(n^2) iteration it replaces, on seeded data with outliers, a wrong start, zero and negative wheel speed."""

from __future__ import annotations

import numpy as np
import pytest

from dr_fg.staged.scale_history import online_scale, scale_intervals


def direct(w, y, min_samples, max_dev):
    """Independent: at every sample, the fit of the samples so far, dropping those more than ``max_dev``
    off it until the kept set settles (or none would stay)."""
    n = w.size
    scale, sigma, n_used = np.full(n, np.nan), np.full(n, np.nan), np.zeros(n, dtype=int)
    keep = np.ones(0, dtype=bool)
    for m in range(n):
        ww, yy = w[: m + 1], y[: m + 1]
        keep = np.ones(m + 1, dtype=bool)
        s = np.sum(ww * yy) / np.sum(ww**2)
        while m + 1 >= min_samples:
            new = np.abs(yy - s * ww) <= max_dev
            if np.array_equal(new, keep) or not new.any():
                break
            keep = new
            s = np.sum(ww[keep] * yy[keep]) / np.sum(ww[keep] ** 2)
        scale[m], n_used[m] = s, keep.sum()
        if keep.sum() > 1:
            sigma[m] = np.sqrt(
                np.sum((yy[keep] - s * ww[keep]) ** 2) / (keep.sum() - 1) / np.sum(ww[keep] ** 2)
            )
    return scale, sigma, n_used, keep


def speeds(seed, n=1500):
    """Wheel speed 3-12 m/s, reference 0.97 times it with 0.02 m/s noise, 3 % outliers of 0.2-1 m/s, the
    first three samples 0.5 m/s low, a few samples with the wheels at zero and two reversing."""
    rng = np.random.default_rng(seed)
    w = rng.uniform(3.0, 12.0, n)
    y = 0.97 * w + rng.normal(0.0, 0.02, n)
    out = rng.random(n) < 0.03
    y[out] += rng.choice([-1.0, 1.0], out.sum()) * rng.uniform(0.2, 1.0, out.sum())
    y[:3] -= 0.5
    w[rng.choice(np.arange(20, n), 6, replace=False)] = 0.0
    y[w == 0.0] = rng.choice([0.1, 0.5], (w == 0.0).sum())  # within max_dev of 0 or not
    rev = rng.choice(np.arange(20, n), 2, replace=False)
    w[rev], y[rev] = -w[rev], -y[rev]
    return w, y


@pytest.mark.parametrize(("seed", "min_samples", "max_dev"), [(0, 10, 0.3), (1, 10, 0.15), (2, 1, 0.05)])
def test_the_history_check_is_the_direct_iteration(seed, min_samples, max_dev):
    w, y = speeds(seed)
    fast, slow = online_scale(w, y, min_samples, max_dev), direct(w, y, min_samples, max_dev)
    np.testing.assert_array_equal(fast[2], slow[2])  # the same samples kept at every step
    np.testing.assert_array_equal(fast[3], slow[3])
    np.testing.assert_allclose(fast[0], slow[0], rtol=1e-12)
    np.testing.assert_allclose(fast[1], slow[1], rtol=1e-7)
    assert not fast[3][:3].any()  # the wrong start is left out once the others outweigh it


def test_before_min_samples_every_sample_counts():
    w, y = speeds(3, n=40)
    scale, _, n_used, _ = online_scale(w, y, 25, 0.3)
    np.testing.assert_array_equal(n_used[:24], np.arange(1, 25))
    np.testing.assert_allclose(scale[:24], np.cumsum(w * y)[:24] / np.cumsum(w * w)[:24], rtol=1e-12)


def test_a_sample_entirely_between_two_scales_does_not_stop_the_iteration_early():
    """The fit moves from the all-samples scale to the kept one across a sample whose whole interval of
    scales lies between them: kept at neither, it must not count as a change of the kept set."""
    w = np.array([1.0, 1.0, 1.0, 1.0, 10.0, 1.0])
    y = np.array([1.0, 1.0, 1.0, 1.0, 10.5, 4.0])
    lo, hi = scale_intervals(w, y, 0.1)
    np.testing.assert_allclose([lo[4], hi[4]], [1.04, 1.06])
    fast, slow = online_scale(w, y, 1, 0.1), direct(w, y, 1, 0.1)
    np.testing.assert_array_equal(fast[2], slow[2])
    np.testing.assert_allclose(fast[0], slow[0], rtol=1e-12)


def test_zero_and_negative_wheel_speed_intervals():
    lo, hi = scale_intervals(np.array([2.0, -2.0, 0.0, 0.0]), np.array([2.0, -2.0, 0.05, 0.5]), 0.1)
    np.testing.assert_allclose(lo[:2], [0.95, 0.95])
    np.testing.assert_allclose(hi[:2], [1.05, 1.05])
    assert (lo[2], hi[2]) == (-np.inf, np.inf) and (lo[3], hi[3]) == (np.inf, np.inf)


def test_zero_wheel_speeds_first_give_no_scale_and_no_error():
    w = np.array([0.0, 0.0, 5.0, 5.0, 5.0])
    y = np.array([1.2, 1.3, 4.9, 4.85, 4.8])
    with np.errstate(invalid="ignore", divide="ignore"):  # the direct fit divides 0 by 0 there
        slow = direct(w, y, 1, 0.3)
    fast = online_scale(w, y, 1, 0.3)
    assert np.isnan(fast[0][:2]).all() and np.isnan(slow[0][:2]).all()
    np.testing.assert_allclose(fast[0][2:], slow[0][2:], rtol=1e-12)
    np.testing.assert_array_equal(fast[2], slow[2])
