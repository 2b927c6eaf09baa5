"""The Doppler against the orbits: slope 1 on a real station, the three faults of a converted log called
by their slope, a receiver clock drift that changes nothing, and too little data that calls nothing."""

import dataclasses

import numpy as np
import pytest

from dr_fg.constants import GPS_L1_WAVELENGTH_M
from dr_fg.errors import DataError
from dr_fg.gnss.doppler_check import MIN_EPOCHS, check_doppler, fit_doppler
from dr_fg.io import load_drive, read_nav, read_obs
from dr_fg.io.containers import Origin
from dr_fg.io.rinex_write import write_obs
from dr_fg.pipeline import Pipeline, RunConfig
from dr_fg.products import conventional_velocity, gnss_products
from dr_fg.sim import simulate

ESBC_ORIGIN = Origin(lat_deg=55.4936, lon_deg=8.4568, height_m=60.0)


@pytest.fixture(scope="module")
def esbc(esbc_obs, esbc_nav):
    return read_obs(esbc_obs, use_cache=False), read_nav(esbc_nav)


def _doppler(obs, doppler_hz):
    return dataclasses.replace(obs, doppler_hz=doppler_hz)


def test_a_real_station_s_doppler_follows_the_orbits_with_slope_one(esbc):
    obs, eph = esbc
    fit = gnss_products(obs, eph, ESBC_ORIGIN).doppler_fit
    assert fit.slope == pytest.approx(1.0, abs=1e-4) and fit.r2 > 0.9999
    assert fit.n_epochs == 120 and fit.n_signals == np.isfinite(obs.doppler_hz).sum() == 1293


@pytest.mark.parametrize(
    ("scale", "fragment"),
    [
        (
            -1.0,
            "the L1 Doppler has the wrong sign: -lambda*D follows the satellites' range rates with slope "
            "-1.000 over 120 epochs",
        ),
        (
            -GPS_L1_WAVELENGTH_M,
            "holds a range rate in m/s, not a Doppler in Hz: -lambda*D follows the "
            "satellites' range rates with slope -0.1903",
        ),
        (GPS_L1_WAVELENGTH_M, "holds a negated range rate in m/s, not a Doppler in Hz"),
    ],
)
def test_the_faults_of_a_converted_log_are_called_by_their_slope(esbc, esbc_obs, scale, fragment):
    """The Doppler negated, or the pseudorange rate -lambda*D (or its negative) in its place: the slope is
    the fault's, R² unchanged, and both the products and the conventional velocity stop, naming the file."""
    obs, eph = esbc
    good = gnss_products(obs, eph, ESBC_ORIGIN)
    bad = _doppler(obs, scale * obs.doppler_hz)
    x = good.los_dot_sat_vel_mps - good.sat_clock_drift_mps
    fit = fit_doppler(scale * good.prr_mps, x)
    assert fit.slope == pytest.approx(scale * good.doppler_fit.slope, rel=1e-9)
    assert fit.r2 == pytest.approx(good.doppler_fit.r2, rel=1e-9)
    for make in (lambda: gnss_products(bad, eph, ESBC_ORIGIN), lambda: conventional_velocity(bad, eph)):
        with pytest.raises(DataError) as info:
            make()
        assert info.value.path == esbc_obs and fragment in str(info.value), str(info.value)


def test_a_receiver_clock_drift_changes_nothing():
    """Any drift common to one epoch's signals (a TCXO's, hundreds of m/s) leaves the fit as it is."""
    rng = np.random.default_rng(4)
    x = rng.uniform(-700.0, 700.0, (60, 7))  # satellites' range rates, m/s
    car = rng.normal(0.0, 10.0, x.shape)  # the car's share, -u . v_rx
    x[rng.random(x.shape) < 0.2] = np.nan
    prr = x + car
    drift = rng.uniform(-300.0, 300.0, (60, 1))
    a, b = fit_doppler(prr, x), fit_doppler(prr + drift, x)
    assert b.slope == pytest.approx(a.slope, abs=1e-9) and b.r2 == pytest.approx(a.r2, abs=1e-9)
    assert a.slope == pytest.approx(1.0, abs=0.01) and a.r2 > 0.99
    kept = np.isfinite(x).sum(axis=1) >= 3  # epochs of fewer signals say nothing after the median
    assert a.n_epochs == kept.sum() == 59 and a.n_signals == np.isfinite(x[kept]).sum()


def test_too_little_or_unclear_data_calls_nothing():
    rng = np.random.default_rng(5)
    x = rng.uniform(-700.0, 700.0, (MIN_EPOCHS - 1, 5))
    few = fit_doppler(-x, x)
    assert few.slope == pytest.approx(-1.0) and few.n_epochs == MIN_EPOCHS - 1
    check_doppler(few)  # too few epochs to call the sign
    x = rng.uniform(-700.0, 700.0, (200, 5))
    noise = fit_doppler(-x + rng.normal(0.0, 2000.0, x.shape), x)
    assert noise.r2 < 0.9
    check_doppler(noise)  # a slope that explains little is not called
    none = fit_doppler(np.full((5, 2), np.nan), np.zeros((5, 2)))
    assert none.n_epochs == 0 and np.isnan(none.slope)
    check_doppler(none)
    with pytest.raises(DataError, match="must be one"):
        fit_doppler(np.zeros((5, 3)), np.zeros((5, 2)))


def test_a_run_on_a_negated_doppler_stops_before_any_method(tmp_path):
    """Before, it ran: a canyon drive's imu+gps-tc came out at 181 m per 100 m and 172 deg heading RMS,
    with no word but that the wheel scale found no reference."""
    path = simulate("open-sky", tmp_path / "open", seed=1, length_m=150.0, camera=False)
    drive = load_drive(path)
    run = Pipeline(path, RunConfig.build(methods=("imu+gps-tc",)))
    _, _, metrics = run.estimate(drive)
    assert metrics["doppler_fit"]["slope"] == pytest.approx(1.0, abs=0.01)
    obs_path = path / "gnss" / "obs.rnx"
    write_obs(obs_path, _doppler(drive.gnss, -drive.gnss.doppler_hz), marker_name="flipped", moving=True)
    with pytest.raises(DataError, match="the L1 Doppler has the wrong sign") as info:
        Pipeline(path, RunConfig.build(methods=("imu+gps-tc",))).run(tmp_path / "out")
    assert info.value.path == obs_path
    assert not (tmp_path / "out").exists()
