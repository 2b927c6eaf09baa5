"""Conventional Doppler velocity: the static ESBC00DNK antenna, the range-rate model against
gtsam.DopplerFactor on real measurements, an exact synthetic fix, fault exclusion and degenerate input."""

from __future__ import annotations

import dataclasses

import gtsam
import numpy as np
import pymap3d
import pytest

from dr_fg.constants import C_MPS, GPS_L1_WAVELENGTH_M, OMEGA_E_RADPS
from dr_fg.errors import ConfigError
from dr_fg.gnss.ephemeris import satellite_states_at_reception
from dr_fg.gnss.velocity import DopplerVelocityConfig, doppler_velocity, range_rate_mps
from dr_fg.io.rinex_nav import read_nav
from dr_fg.io.rinex_obs import read_obs


@pytest.fixture(scope="module")
def eph(esbc_nav):
    return read_nav(esbc_nav)


@pytest.fixture(scope="module")
def esbc(esbc_obs, eph):
    obs = read_obs(esbc_obs, use_cache=False)
    rx = obs.approx_position_ecef_m
    return obs, satellite_states_at_reception(obs, eph, rx), rx


def _speed_stats(vel) -> tuple[float, float]:
    speed = np.linalg.norm(vel.v_ecef_mps, axis=1)
    return float(np.median(speed)), float(np.percentile(speed, 95))


def test_static_antenna_has_zero_velocity(esbc):
    obs, sat, rx = esbc
    vel = doppler_velocity(obs, sat, rx)
    assert vel.valid.all() and vel.v_ecef_mps.shape == (120, 3) and vel.cov.shape == (120, 4, 4)
    median, p95 = _speed_stats(vel)
    assert median <= 0.03 and p95 <= 0.06
    np.testing.assert_allclose(vel.speed_mps, np.linalg.norm(vel.v_ecef_mps, axis=1), rtol=1e-12)
    assert np.all(vel.n_used >= 6) and vel.n_excluded.sum() == 0
    # The 10 degree mask removes low satellites; they are counted, not excluded.
    assert vel.n_below_mask.sum() > 0 and not (vel.used & vel.excluded).any()
    assert np.all(vel.n_used + vel.n_below_mask + vel.n_unusable == np.isfinite(obs.doppler_hz).sum(axis=1))
    # The formal sigma of the velocity is of the size of the scatter.
    sigma = np.sqrt(np.trace(vel.cov[:, :3, :3], axis1=1, axis2=2))
    assert 0.3 < np.median(sigma) / median < 10.0


def test_range_rate_model_equals_gtsam_doppler_factor(esbc):
    obs, sat, rx = esbc
    vel = doppler_velocity(obs, sat, rx)
    model = gtsam.noiseModel.Isotropic.Sigma(1, 0.1)
    dt = 0.05
    ours, theirs = [], []
    for e, s in np.argwhere(vel.used):
        v = vel.v_ecef_mps[e]
        p_s, v_s = sat.pos_ecef_m[e, s], sat.vel_ecef_mps[e, s]
        factor = gtsam.DopplerFactor(
            0, 1, 2, obs.doppler_hz[e, s], GPS_L1_WAVELENGTH_M, p_s, v_s, rx, dt, sat.clock_drift[e, s], model
        )
        values = gtsam.Values()
        values.insert(0, v)
        values.insert(1, 0.0)  # its clock states are biases in seconds; drift = (curr - prev) / dt
        values.insert(2, vel.clock_drift_mps[e] / C_MPS * dt)
        # gtsam adds the Earth-rotation range-rate term to the prediction: remove it.
        sagnac = OMEGA_E_RADPS / C_MPS * (v_s[1] * rx[0] + p_s[1] * v[0] - v_s[0] * rx[1] - p_s[0] * v[1])
        theirs.append(factor.unwhitenedError(values)[0] + sagnac)
        prr = -GPS_L1_WAVELENGTH_M * obs.doppler_hz[e, s]
        ours.append(
            range_rate_mps(
                rx,
                v,
                vel.clock_drift_mps[e],
                dataclasses.replace(sat, pos_ecef_m=p_s, vel_ecef_mps=v_s, clock_drift=sat.clock_drift[e, s]),
            )
            - prr
        )
    assert len(ours) > 900
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-6)
    # ... and our residuals are these errors with the opposite sign.
    np.testing.assert_allclose(-vel.residual_mps[vel.used], ours, rtol=0, atol=1e-6)


def test_noise_free_measurements_give_the_true_velocity(esbc):
    obs, sat, rx = esbc
    v_true = np.array([8.0, -3.0, 0.5])
    drift_true = 120.0
    prr = range_rate_mps(rx, v_true, drift_true, sat)
    synth = dataclasses.replace(obs, doppler_hz=-prr / GPS_L1_WAVELENGTH_M)
    vel = doppler_velocity(synth, sat, rx)
    np.testing.assert_allclose(vel.v_ecef_mps, np.broadcast_to(v_true, (120, 3)), atol=1e-8)
    np.testing.assert_allclose(vel.clock_drift_mps, drift_true, atol=1e-8)
    lat, lon, _ = pymap3d.ecef2geodetic(*rx)
    v_enu = np.array(pymap3d.ecef2enuv(*v_true, lat, lon))
    np.testing.assert_allclose(vel.v_enu_mps, np.broadcast_to(v_enu, (120, 3)), atol=1e-8)
    np.testing.assert_allclose(vel.heading_rad, np.arctan2(v_enu[1], v_enu[0]), atol=1e-9)
    np.testing.assert_allclose(vel.residual_mps[vel.used], 0.0, atol=1e-8)


def test_weighted_fix_equals_a_direct_least_squares_solution(esbc):
    obs, sat, rx = esbc
    config = DopplerVelocityConfig()
    vel = doppler_velocity(obs, sat, rx, config=config)
    e = 37
    s = np.flatnonzero(vel.used[e])
    u = sat.pos_ecef_m[e, s] - rx
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    prr = -GPS_L1_WAVELENGTH_M * obs.doppler_hz[e, s]
    y = prr - np.sum(u * sat.vel_ecef_mps[e, s], axis=1) + C_MPS * sat.clock_drift[e, s]
    H = np.column_stack([-u, np.ones(s.size)])
    sigma = np.sqrt(config.sigma_floor_mps**2 + config.cn0_coeff_m2hz_ps2 * 10 ** (-obs.cn0_dbhz[e, s] / 10))
    x, *_ = np.linalg.lstsq(H / sigma[:, None], y / sigma, rcond=None)
    np.testing.assert_allclose(vel.v_ecef_mps[e], x[:3], atol=1e-10)
    np.testing.assert_allclose(vel.clock_drift_mps[e], x[3], atol=1e-10)
    np.testing.assert_allclose(
        vel.cov[e], np.linalg.inv((H / sigma[:, None]).T @ (H / sigma[:, None])), rtol=1e-8
    )


def test_faulty_satellite_is_excluded(esbc):
    obs, sat, rx = esbc
    clean = doppler_velocity(obs, sat, rx)
    col = int(np.argmax(clean.used.sum(axis=0)))
    doppler = obs.doppler_hz.copy()
    doppler[:, col] += 1.0 / GPS_L1_WAVELENGTH_M  # a 1 m/s range-rate fault (multipath / NLOS)
    vel = doppler_velocity(dataclasses.replace(obs, doppler_hz=doppler), sat, rx)
    was_used = clean.used[:, col]
    assert vel.excluded[was_used, col].mean() > 0.95
    assert np.array_equal(vel.n_excluded, vel.excluded.sum(axis=1)) and vel.n_excluded.max() >= 1
    np.testing.assert_array_equal(vel.n_used + vel.n_excluded, clean.n_used)
    median, p95 = _speed_stats(vel)
    assert median <= 0.03 and p95 <= 0.06
    # Without exclusion the fault would show in the velocity.
    no_raim = doppler_velocity(
        dataclasses.replace(obs, doppler_hz=doppler),
        sat,
        rx,
        config=DopplerVelocityConfig(false_alarm_probability=1e-300),
    )
    assert _speed_stats(no_raim)[0] > 0.1


def test_degenerate_epochs_give_nan_not_an_exception(esbc, eph):
    obs, sat, rx = esbc
    doppler, pr = obs.doppler_hz.copy(), obs.pseudorange_m.copy()
    keep3 = np.flatnonzero(np.isfinite(doppler[0]))[:3]
    doppler[0, np.setdiff1d(np.arange(obs.prn.size), keep3)] = np.nan  # 3 satellites
    doppler[1] = np.nan  # none
    lacking_pr = np.flatnonzero(np.isfinite(doppler[3]))[:2]
    pr[3, lacking_pr] = np.nan
    bad = dataclasses.replace(obs, doppler_hz=doppler, pseudorange_m=pr)
    bad_sat = satellite_states_at_reception(bad, eph, rx)
    rx_epochs = np.tile(rx, (obs.n_epochs, 1))
    rx_epochs[2] = np.nan
    vel = doppler_velocity(bad, bad_sat, rx_epochs)
    assert vel.valid.tolist()[:4] == [False, False, False, True] and vel.valid[4:].all()
    assert np.isnan(vel.v_ecef_mps[:3]).all() and np.isnan(vel.cov[:3]).all()
    assert np.isnan(vel.speed_mps[:3]).all() and np.isnan(vel.heading_rad[:3]).all()
    assert vel.n_used[1] == 0 and vel.n_used[0] <= 3
    assert vel.n_unusable[2] == np.isfinite(doppler[2]).sum()
    assert vel.n_unusable[3] == 2 and vel.n_excluded[:4].sum() == 0

    masked = doppler_velocity(obs, sat, rx, config=DopplerVelocityConfig(elevation_mask_deg=89.9))
    assert not masked.valid.any() and masked.n_used.sum() == 0
    np.testing.assert_array_equal(masked.n_below_mask, np.isfinite(obs.doppler_hz).sum(axis=1))


def test_equal_weighting_needs_no_cn0(esbc):
    obs, sat, rx = esbc
    no_cn0 = dataclasses.replace(obs, cn0_dbhz=np.full_like(obs.cn0_dbhz, np.nan))
    assert not doppler_velocity(no_cn0, sat, rx).valid.any()
    vel = doppler_velocity(no_cn0, sat, rx, config=DopplerVelocityConfig(weighting="equal"))
    assert vel.valid.all() and _speed_stats(vel)[0] <= 0.03


@pytest.mark.parametrize(
    "bad",
    [
        dict(elevation_mask_deg=95.0),
        dict(sigma_floor_mps=0.0),
        dict(cn0_coeff_m2hz_ps2=-1.0),
        dict(weighting="snr"),
        dict(false_alarm_probability=1.0),
        dict(max_condition=0.5),
    ],
)
def test_bad_config_is_a_config_error(bad):
    with pytest.raises(ConfigError):
        DopplerVelocityConfig(**bad)
