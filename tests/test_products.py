"""GNSS products of a drive: the receiver track for the line of sight, and the ENU geometry."""

from __future__ import annotations

import numpy as np
import pytest

from dr_fg.frames import ecef_to_enu
from dr_fg.gnss.spp import single_point_positions
from dr_fg.io import load_drive
from dr_fg.products import gnss_products, receiver_positions
from dr_fg.sim import simulate


@pytest.fixture(scope="module")
def canyon(tmp_path_factory):
    path = simulate("shinjuku", tmp_path_factory.mktemp("sim") / "c", seed=3, length_m=250.0, camera=False)
    return load_drive(path)


def _truth_at_epochs(drive):
    ref = drive.reference
    return np.column_stack([np.interp(drive.gnss.t_gps_s, ref.t_s, ref.p_enu_m[:, k]) for k in range(3)])


def test_robust_track_beats_raw_fixes_in_the_canyon(canyon):
    truth = _truth_at_epochs(canyon)
    raw, _, valid = single_point_positions(canyon.gnss, canyon.ephemerides)
    raw_err = np.linalg.norm(ecef_to_enu(raw[valid], canyon.origin) - truth[valid], axis=1)
    rx = receiver_positions(canyon.gnss, canyon.ephemerides)
    err = np.linalg.norm(ecef_to_enu(rx.pos_ecef_m, canyon.origin) - truth, axis=1)
    assert np.isfinite(err).all()
    assert rx.n_rejected > 0  # NLOS pseudoranges do put fixes far off here
    assert np.count_nonzero(rx.source == 1) + rx.n_held + rx.n_rejected == canyon.gnss.n_epochs
    assert np.percentile(err, 90) < np.percentile(raw_err, 90)
    assert err.max() < raw_err.max()


def test_enu_line_of_sight_matches_elevation_and_azimuth(canyon):
    g = gnss_products(canyon.gnss, canyon.ephemerides, canyon.origin)
    ok = np.isfinite(g.el_rad)
    u = g.los_enu[ok]
    assert np.allclose(np.linalg.norm(u, axis=1), 1.0)
    # ENU of the drive's origin and of the receiver differ by < 1 km: directions agree to ~1e-4 rad
    assert np.allclose(np.arcsin(u[:, 2]), g.el_rad[ok], atol=2e-4)
    az = np.arctan2(u[:, 0], u[:, 1])
    assert np.allclose(np.angle(np.exp(1j * (az - g.az_rad[ok]))), 0.0, atol=2e-3)


def test_first_fix_is_the_track_at_its_first_own_epoch(canyon):
    """The default start: the track at the first epoch that is not merely held (here a real fix), within
    the canyon's single-point error of the true start."""
    rx = receiver_positions(canyon.gnss, canyon.ephemerides)
    _, _, valid = single_point_positions(canyon.gnss, canyon.ephemerides)
    first = int(np.flatnonzero(valid)[0])  # the first epoch with 4 pseudoranges, found independently
    p0 = rx.first_fix_enu_m(canyon.origin)
    np.testing.assert_allclose(p0, ecef_to_enu(rx.pos_ecef_m[first], canyon.origin))
    assert np.linalg.norm(p0[:2] - _truth_at_epochs(canyon)[first, :2]) < 30.0
