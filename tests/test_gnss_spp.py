"""Single-point positioning: the real ESBC00DNK antenna, noise-free synthetic pseudoranges, and epochs
without enough satellites."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dr_fg.constants import C_MPS
from dr_fg.errors import DataError
from dr_fg.gnss.ephemeris import satellite_states_at_reception
from dr_fg.gnss.spp import first_fix, single_point_positions
from dr_fg.io.rinex_nav import read_nav
from dr_fg.io.rinex_obs import read_obs


@pytest.fixture(scope="module")
def esbc(esbc_obs, esbc_nav):
    return read_obs(esbc_obs, use_cache=False), read_nav(esbc_nav)


def test_esbc_fix_is_within_20_m_of_the_marker(esbc):
    obs, eph = esbc
    pos, bias, valid = single_point_positions(obs, eph)
    assert valid.all()
    err = np.linalg.norm(pos - obs.approx_position_ecef_m, axis=1)
    assert err.max() < 20.0
    # The receiver clock is steered: one bias for the hour, within a few metres of scatter.
    assert np.std(bias) < 5.0
    np.testing.assert_allclose(first_fix(obs, eph), pos[0], rtol=0, atol=1e-6)


def test_noise_free_pseudoranges_give_the_truth(esbc):
    obs, eph = esbc
    truth = obs.approx_position_ecef_m + np.array([120.0, -340.0, 80.0])
    clock_m = 2.0e4 + 3.0 * np.arange(obs.n_epochs)
    pr = obs.pseudorange_m
    for _ in range(3):  # the transmit time depends on the pseudorange: iterate to self-consistency
        sat = satellite_states_at_reception(dataclasses.replace(obs, pseudorange_m=pr), eph, truth)
        pr = np.linalg.norm(sat.pos_ecef_m - truth, axis=-1) + clock_m[:, None] - C_MPS * sat.clock_bias_s
    pos, bias, valid = single_point_positions(dataclasses.replace(obs, pseudorange_m=pr), eph)
    assert valid.all()
    np.testing.assert_allclose(pos, np.broadcast_to(truth, pos.shape), atol=1e-3)
    np.testing.assert_allclose(bias, clock_m, atol=1e-3)


def test_too_few_satellites_is_nan_and_first_fix_raises(esbc):
    obs, eph = esbc
    pr = obs.pseudorange_m.copy()
    pr[:, 3:] = np.nan  # three satellites at most
    pr[5, :] = np.nan
    few = dataclasses.replace(obs, pseudorange_m=pr)
    pos, bias, valid = single_point_positions(few, eph)
    assert not valid.any() and np.isnan(pos).all() and np.isnan(bias).all()
    with pytest.raises(DataError, match="no epoch has a position fix") as err:
        first_fix(few, eph)
    assert err.value.path == obs.source


def test_first_fix_looks_past_the_first_block(esbc):
    obs, eph = esbc
    k = 3
    long = dataclasses.replace(
        obs,
        t_gps_s=np.tile(obs.t_gps_s, k),
        pseudorange_m=np.tile(obs.pseudorange_m, (k, 1)),
        doppler_hz=np.tile(obs.doppler_hz, (k, 1)),
        cn0_dbhz=np.tile(obs.cn0_dbhz, (k, 1)),
    )
    long.pseudorange_m[:300, 3:] = np.nan
    pos, _, valid = single_point_positions(long, eph)
    assert np.flatnonzero(valid)[0] == 300
    np.testing.assert_allclose(first_fix(long, eph), pos[300], rtol=0, atol=1e-6)
