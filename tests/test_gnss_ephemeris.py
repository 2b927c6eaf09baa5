"""Broadcast ephemeris on the real ESBC00DNK navigation file: analytic rates against finite differences,
consecutive broadcast fits against each other, the relativistic term against -2 r.v / c^2, record
selection, and the Earth-rotation correction against the Sagnac range formula."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dr_fg.constants import C_MPS, OMEGA_E_RADPS
from dr_fg.gnss.ephemeris import (
    MAX_EPHEMERIS_AGE_S,
    earth_rotation_correction,
    satellite_states,
    satellite_states_at_reception,
    states_from_records,
)
from dr_fg.io.rinex_nav import read_nav
from dr_fg.io.rinex_obs import read_obs


@pytest.fixture(scope="module")
def eph(esbc_nav):
    return read_nav(esbc_nav)


@pytest.fixture(scope="module")
def obs(esbc_obs):
    return read_obs(esbc_obs, use_cache=False)


def _hour_times(obs) -> np.ndarray:
    """Transmit-like times over the ESBC hour, one per (epoch, satellite)."""
    return obs.t_gps_s[:, None] - 0.075 + np.zeros((1, obs.prn.size))


def test_velocity_and_clock_drift_equal_central_differences(eph, obs):
    t = _hour_times(obs)
    s = satellite_states(eph, obs.prn, t)
    assert s.valid.all() and s.pos_ecef_m.shape == t.shape + (3,)
    h = 0.5
    plus, minus = satellite_states(eph, obs.prn, t + h), satellite_states(eph, obs.prn, t - h)
    fd_vel = (plus.pos_ecef_m - minus.pos_ecef_m) / (2 * h)
    np.testing.assert_allclose(s.vel_ecef_mps, fd_vel, rtol=0, atol=1e-3)
    fd_drift = (plus.clock_bias_s - minus.clock_bias_s) / (2 * h)
    np.testing.assert_allclose(s.clock_drift, fd_drift, rtol=0, atol=1e-16)
    # GPS orbits: semi-major axis ~26,560 km, eccentricity below 0.03.
    r = np.linalg.norm(s.pos_ecef_m, axis=-1)
    assert np.all((r > 2.55e7) & (r < 2.75e7))


def test_consecutive_broadcast_fits_agree_at_their_midpoint(eph):
    pairs = []
    for p in np.unique(eph.prn):
        rows = np.flatnonzero(eph.prn == p)
        rows = rows[np.argsort(eph.toe_s[rows])]
        pairs += [
            (a, b) for a, b in zip(rows[:-1], rows[1:], strict=True) if eph.toe_s[b] - eph.toe_s[a] == 7200.0
        ]
    pairs = np.array(pairs)
    assert len(pairs) > 50
    t_mid = eph.toe_s[pairs].mean(axis=1)
    ok = np.ones(len(pairs), dtype=bool)
    a = states_from_records(eph, pairs[:, 0], ok, t_mid)
    b = states_from_records(eph, pairs[:, 1], ok, t_mid)
    assert np.linalg.norm(a.pos_ecef_m - b.pos_ecef_m, axis=1).max() < 2.0
    assert np.linalg.norm(a.vel_ecef_mps - b.vel_ecef_mps, axis=1).max() < 3e-3
    assert np.abs(a.clock_bias_s - b.clock_bias_s).max() < 2e-9
    assert np.abs(a.clock_drift - b.clock_drift).max() < 3e-15


def test_clock_bias_carries_relativity_and_tgd(eph):
    idx = np.arange(eph.n_records)
    t = eph.toe_s + np.linspace(-7200.0, 7200.0, idx.size)
    ok = np.ones(idx.size, dtype=bool)
    s = states_from_records(eph, idx, ok, t)
    dt = t - eph.toc_s
    polynomial = eph.af0_s + eph.af1 * dt + eph.af2_per_s * dt**2
    v_inertial = s.vel_ecef_mps + np.cross([0.0, 0.0, OMEGA_E_RADPS], s.pos_ecef_m)
    relativistic = -2.0 * np.sum(s.pos_ecef_m * v_inertial, axis=-1) / C_MPS**2
    assert np.abs(relativistic).max() > 1e-8  # the term is not negligible here
    np.testing.assert_allclose(s.clock_bias_s, polynomial + relativistic - eph.tgd_s, rtol=0, atol=2e-10)


def test_selection_takes_the_nearest_healthy_record_within_its_fit(eph):
    prn = np.array([5])
    rows = np.flatnonzero(eph.prn == 5)
    rows = rows[np.argsort(eph.toe_s[rows])]
    t = np.array([[eph.toe_s[rows[1]] + 1000.0]])
    nearest = states_from_records(eph, np.array([[rows[1]]]), np.ones((1, 1), bool), t)
    np.testing.assert_array_equal(satellite_states(eph, prn, t).pos_ecef_m, nearest.pos_ecef_m)

    sick = eph.health.copy()
    sick[eph.toe_s == eph.toe_s[rows[1]]] = 1
    unhealthy = dataclasses.replace(eph, health=sick)
    chosen = satellite_states(unhealthy, prn, t)
    assert chosen.valid.all()
    assert not np.allclose(chosen.clock_bias_s, nearest.clock_bias_s, rtol=0, atol=1e-15)

    far = np.array([[eph.toe_s[rows].min() - MAX_EPHEMERIS_AGE_S - 1.0, np.nan]]).T
    out = satellite_states(eph, prn, far)
    assert not out.valid.any() and np.isnan(out.pos_ecef_m).all() and np.isnan(out.clock_drift).all()
    all_sick = dataclasses.replace(eph, health=np.ones_like(eph.health))
    assert not satellite_states(all_sick, prn, t).valid.any()
    absent = satellite_states(eph, np.array([4, 33]), np.full((1, 2), eph.toe_s[0]))
    assert absent.valid.tolist() == [[bool(np.any((eph.prn == 4) & (eph.health == 0))), False]]


def test_earth_rotation_correction_turns_the_frame_eastward():
    pos = np.array([[2.6e7, 0.0, 1.0e6]])
    vel = np.array([[0.0, 3.0e3, 1.0]])
    tau = np.array([0.07])
    p, v = earth_rotation_correction(pos, vel, tau)
    th = OMEGA_E_RADPS * 0.07
    np.testing.assert_allclose(p, [[2.6e7 * np.cos(th), -2.6e7 * np.sin(th), 1.0e6]], rtol=1e-15)
    np.testing.assert_allclose(v, [[3.0e3 * np.sin(th), 3.0e3 * np.cos(th), 1.0]], rtol=1e-15)


def test_states_at_reception_match_sagnac_range_and_pseudoranges(eph, obs):
    rx = obs.approx_position_ecef_m
    sat = satellite_states_at_reception(obs, eph, rx)
    has_pr = np.isfinite(obs.pseudorange_m)
    np.testing.assert_array_equal(sat.valid, has_pr)
    # Range in the reception frame = range in the transmit frame + the Sagnac term.
    t_tx = obs.t_gps_s[:, None] - obs.pseudorange_m / C_MPS - sat.clock_bias_s
    raw = satellite_states(eph, obs.prn, t_tx)
    sagnac = OMEGA_E_RADPS / C_MPS * (raw.pos_ecef_m[..., 0] * rx[1] - raw.pos_ecef_m[..., 1] * rx[0])
    rho = np.linalg.norm(sat.pos_ecef_m - rx, axis=-1)
    rho_raw = np.linalg.norm(raw.pos_ecef_m - rx, axis=-1)
    np.testing.assert_allclose(rho, rho_raw + sagnac, rtol=0, atol=1e-3)
    assert np.nanmax(np.abs(sagnac)) > 5.0
    # Pseudoranges minus the model leave a common receiver clock and a few metres of atmosphere.
    res = obs.pseudorange_m - (rho - C_MPS * sat.clock_bias_s)
    res -= np.nanmedian(res, axis=1, keepdims=True)
    assert np.nanstd(res) < 15.0
    # A receiver position per epoch gives the same states as a fixed one.
    per_epoch = satellite_states_at_reception(obs, eph, np.tile(rx, (obs.n_epochs, 1)))
    np.testing.assert_array_equal(per_epoch.pos_ecef_m, sat.pos_ecef_m)
