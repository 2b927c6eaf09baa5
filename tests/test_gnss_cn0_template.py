"""The line-of-sight C/N0 template: a synthetic sky with a known C/N0 law, the real static ESBC00DNK
station (every signal direct), its invariances and degenerate input."""

from __future__ import annotations

import numpy as np
import pytest

from dr_fg.errors import EstimationError
from dr_fg.gnss.cn0_template import learn_los_cn0_template
from dr_fg.gnss.ephemeris import satellite_states_at_reception
from dr_fg.gnss.geometry import elevation_azimuth
from dr_fg.io.rinex_nav import read_nav
from dr_fg.io.rinex_obs import read_obs


def los_law_dbhz(el_rad):
    return 34.0 + 15.0 * np.sqrt(np.sin(el_rad))


def synthetic_sky(seed, n=20_000, nlos_share=0.4, noise_db=1.0):
    """Signals at random elevations: direct ones on the law with Gaussian noise, reflected ones 8-15 dB
    weaker (the simulator's model)."""
    rng = np.random.default_rng(seed)
    el = np.radians(rng.uniform(5.0, 85.0, n))
    nlos = rng.random(n) < nlos_share
    cn0 = los_law_dbhz(el) + noise_db * rng.standard_normal(n) - np.where(nlos, rng.uniform(8, 15, n), 0.0)
    return cn0, el, nlos


def test_template_follows_the_direct_signals_and_separates_the_reflected_ones():
    cn0, el, nlos = synthetic_sky(seed=1)
    tpl = learn_los_cn0_template(cn0, el)
    # independent value: the 90 % quantile of the mixture at each bin's elevation lies on the law plus
    # the direct signals' own quantile (z = 1.28 for 90 % of them, less as reflected ones fill the
    # lower tail: 60 % direct puts 90 % of all at the direct signals' 83 %, z = 0.97)
    np.testing.assert_allclose(tpl.cn0_dbhz, los_law_dbhz(np.radians(tpl.el_deg)) + 0.97, atol=0.5)
    assert np.all(np.diff(tpl.cn0_dbhz) >= 0.0) and tpl.n_samples.sum() == cn0.size
    deficit = tpl.deficit_db(cn0, el)
    assert np.mean(deficit[~nlos] > 6.0) < 1e-3  # 6 dB is 5 sigma of the direct signals' noise
    assert np.mean(deficit[nlos] > 6.0) > 0.99
    # a fixed C/N0 threshold cannot: the best single cut misclassifies far more
    best_fixed = min(np.mean((cn0 < c) != nlos) for c in np.arange(30.0, 50.0, 0.25))
    assert np.mean((deficit > 6.0) != nlos) < best_fixed / 10
    # the flag the TC heading leaves signals out by; a signal without C/N0 or elevation is not flagged
    np.testing.assert_array_equal(tpl.weaker_than(cn0, el, 6.0), deficit > 6.0)
    assert not tpl.weaker_than(np.array([np.nan, 20.0]), np.array([0.5, np.nan]), 6.0).any()


def test_template_is_invariant_to_the_order_and_flat_beyond_its_bins():
    cn0, el, _ = synthetic_sky(seed=2)
    tpl = learn_los_cn0_template(cn0, el)
    perm = np.random.default_rng(3).permutation(cn0.size)
    again = learn_los_cn0_template(cn0[perm].reshape(100, -1), el[perm].reshape(100, -1))
    np.testing.assert_array_equal(again.cn0_dbhz, tpl.cn0_dbhz)
    assert tpl.expected_dbhz(np.radians(90.0)) == tpl.cn0_dbhz[-1]
    assert tpl.expected_dbhz(0.0) == tpl.cn0_dbhz[0]
    assert np.isnan(tpl.expected_dbhz(np.nan))
    # a shift of every C/N0 shifts the template and leaves the deficits alone
    shifted = learn_los_cn0_template(cn0 - 3.0, el)
    np.testing.assert_allclose(shifted.deficit_db(cn0 - 3.0, el), tpl.deficit_db(cn0, el), atol=1e-9)


def test_a_bin_a_reflection_dims_is_raised_to_the_one_below():
    el = np.radians(np.repeat([20.0, 40.0, 60.0], 100))
    cn0 = np.repeat([40.0, 36.0, 48.0], 100)  # the 40 deg bin holds only weak signals
    tpl = learn_los_cn0_template(cn0, el)
    np.testing.assert_allclose(tpl.cn0_dbhz, [40.0, 40.0, 48.0])


def test_the_real_static_station_has_no_signal_far_below_its_template(esbc_obs, esbc_nav):
    """ESBC00DNK: a geodetic antenna in open sky, every GPS signal direct."""
    obs, eph = read_obs(esbc_obs), read_nav(esbc_nav)
    rx = obs.approx_position_ecef_m
    sat = satellite_states_at_reception(obs, eph, rx)
    el, _ = elevation_azimuth(np.broadcast_to(rx, (obs.cn0_dbhz.shape[0], 3))[:, None, :], sat.pos_ecef_m)
    use = sat.valid & np.isfinite(obs.cn0_dbhz) & (el > np.radians(10.0))
    tpl = learn_los_cn0_template(obs.cn0_dbhz[use], el[use])
    deficit = tpl.deficit_db(obs.cn0_dbhz[use], el[use])
    assert use.sum() > 1000
    # 99 % within 3.2 dB, the weakest 5.4 dB below: the 6 dB of the TC heading's setting spares them all
    assert np.percentile(deficit, 99) < 3.5 and deficit.max() < 6.0
    # its C/N0 rises with elevation by about 12 dB from 10 to 70 deg
    assert 9.0 < tpl.cn0_dbhz[-1] - tpl.cn0_dbhz[0] < 15.0


def test_too_few_signals_or_bad_settings_raise():
    with pytest.raises(EstimationError, match="too few signals"):
        learn_los_cn0_template(np.full(40, 45.0), np.full(40, 0.5))  # one bin only
    with pytest.raises(EstimationError, match="0 usable"):
        learn_los_cn0_template(np.full(40, np.nan), np.full(40, 0.5))
    with pytest.raises(ValueError, match="same shape"):
        learn_los_cn0_template(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match="quantile"):
        learn_los_cn0_template(np.zeros(3), np.zeros(3), quantile=0.0)
