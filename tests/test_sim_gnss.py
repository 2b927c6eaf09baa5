"""Simulator GNSS physics: ray tracing, the mirrored-satellite reflection, the constellation, the clock."""

from __future__ import annotations

import numpy as np
import pytest

from dr_fg.constants import GM_M3PS2
from dr_fg.frames import R_ecef_enu, enu_to_ecef
from dr_fg.gnss.ephemeris import satellite_states
from dr_fg.io.containers import Origin
from dr_fg.io.rinex_nav import read_nav
from dr_fg.sim.clock import ClockParams, simulate_clock
from dr_fg.sim.constellation import NOMINAL_DAY, SEMI_MAJOR_AXIS_M, day_start_gps_s, nominal_day_ephemerides
from dr_fg.sim.drive import nominal_nav_path
from dr_fg.sim.gnss import mirrored_satellites, path_range_rate
from dr_fg.sim.raytrace import PATH_BLOCKED, PATH_LOS, PATH_NLOS, segments_blocked, trace_paths
from dr_fg.sim.world import Buildings, facades

ORIGIN = Origin(35.6909, 139.6995, 40.0)


def _box(x0, y0, x1, y1, h) -> tuple[np.ndarray, float]:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float), h


def _buildings(*boxes) -> Buildings:
    return Buildings(
        np.array([b[0] for b in boxes]),
        np.array([b[1] for b in boxes], dtype=float),
        np.arange(len(boxes), dtype=np.int64),
    )


def _unit(az_deg, el_deg) -> np.ndarray:
    """ENU unit vector from azimuth (from north, clockwise) and elevation."""
    az, el = np.radians(az_deg), np.radians(el_deg)
    return np.array([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)])


def test_segments_blocked_matches_brute_force():
    rng = np.random.default_rng(4)
    boxes = []
    for _ in range(12):
        x, y = rng.uniform(-80, 80, 2)
        boxes.append(_box(x, y, x + rng.uniform(5, 30), y + rng.uniform(5, 30), rng.uniform(5, 60)))
    b = _buildings(*boxes)
    walls = facades(b)
    start = np.column_stack([rng.uniform(-100, 100, (200, 2)), rng.uniform(0.5, 3, 200)])
    inside = np.zeros(200, dtype=bool)
    for fp, _ in boxes:
        inside |= (
            (start[:, 0] > fp[0, 0])
            & (start[:, 0] < fp[1, 0])
            & (start[:, 1] > fp[0, 1])
            & (start[:, 1] < fp[2, 1])
        )
    start = start[~inside]
    d = np.array(
        [
            _unit(a, e)
            for a, e in zip(
                rng.uniform(0, 360, start.shape[0]), rng.uniform(5, 80, start.shape[0]), strict=True
            )
        ]
    )
    got = segments_blocked(start, d, np.full(start.shape[0], np.inf), walls, np.arange(len(walls)))
    # Independent test: march along each ray and check whether a point falls inside a prism.
    t = np.linspace(0.0, 400.0, 8001)
    expect = np.zeros(start.shape[0], dtype=bool)
    for fp, h in boxes:
        q = start[:, None, :] + t[None, :, None] * d[:, None, :]
        expect |= np.any(
            (q[..., 0] > fp[0, 0])
            & (q[..., 0] < fp[1, 0])
            & (q[..., 1] > fp[0, 1])
            & (q[..., 1] < fp[2, 1])
            & (q[..., 2] < h),
            axis=1,
        )
    assert got.sum() > 20 and (~got).sum() > 20
    assert np.array_equal(got, expect)


def test_canyon_classes_and_reflection_geometry():
    # A street along east between a tall wall to the north (y = 10) and a low one to the south (y = -5).
    north = _box(-200.0, 10.0, 200.0, 40.0, 100.0)
    south = _box(-200.0, -35.0, 200.0, -5.0, 10.0)
    walls = facades(_buildings(north, south))
    antenna = np.array([[0.0, 0.0, 1.5]])
    dirs = np.array(
        [
            [
                _unit(90.0, 20.0),  # along the street: LOS
                _unit(180.0, 30.0),  # south, low: blocked by the south wall, reflected off the north
                _unit(0.0, 30.0),  # north, low: blocked by the tall north wall, no reflector
                _unit(180.0, 75.0),
            ]
        ]
    )  # high: LOS over the south wall
    paths = trace_paths(antenna, dirs, np.ones((1, 4), dtype=bool), walls)
    assert paths.path_class[0].tolist() == [PATH_LOS, PATH_NLOS, PATH_BLOCKED, PATH_LOS]
    f = paths.reflector[0, 1]
    assert np.allclose(walls.normal_enu[f], [0.0, -1.0, 0.0])
    # Plane-wave extra path: twice the distance to the wall times the cosine of the elevation.
    assert paths.excess_m[0, 1] == pytest.approx(2 * 10.0 * np.cos(np.radians(30.0)), abs=1e-9)


def test_mirrored_satellite_range_rate_by_hand():
    """A single wall at y = 10 m facing south; receiver and satellite placed by hand."""
    walls = facades(_buildings(_box(-200.0, 10.0, 200.0, 40.0, 100.0)))
    f = int(np.flatnonzero(np.isclose(walls.normal_enu[:, 1], -1.0))[0])
    antenna_enu = np.array([3.0, 1.0, 1.5])
    v_rx_enu = np.array([8.0, 1.0, 0.0])
    sat_enu = np.array([2.0e6, -1.5e7, 1.2e7])  # south, up: the reflection off the wall reaches the antenna
    v_sat_enu = np.array([1500.0, 2500.0, -900.0])
    R = R_ecef_enu(ORIGIN.lat_deg, ORIGIN.lon_deg)
    rx_ecef = enu_to_ecef(antenna_enu, ORIGIN)
    sat_ecef = enu_to_ecef(sat_enu, ORIGIN)
    pos, vel = mirrored_satellites(
        sat_ecef[None, None],
        (R @ v_sat_enu)[None, None],
        np.array([[f]]),
        walls,
        rx_ecef[None],
        antenna_enu[None],
        R,
    )
    rng_m, rate = path_range_rate(pos, vel, rx_ecef[None, None], (R @ v_rx_enu)[None, None])
    # By hand, in ENU: mirror in y = 10 flips the north coordinate about 10 and the north velocity.
    sat_m = np.array([sat_enu[0], 20.0 - sat_enu[1], sat_enu[2]])
    v_m = np.array([v_sat_enu[0], -v_sat_enu[1], v_sat_enu[2]])
    los = (sat_m - antenna_enu) / np.linalg.norm(sat_m - antenna_enu)
    assert rng_m[0, 0] == pytest.approx(np.linalg.norm(sat_m - antenna_enu), abs=1e-3)
    assert rate[0, 0] == pytest.approx(los @ (v_m - v_rx_enu), abs=1e-6)
    # The reflected path is longer than the direct one by about 2 d cos(el) (d = 9 m to the wall).
    direct = np.linalg.norm(sat_enu - antenna_enu)
    el = np.arcsin((sat_enu - antenna_enu)[2] / direct)
    assert rng_m[0, 0] - direct == pytest.approx(2 * 9.0 * (-(sat_enu - antenna_enu)[1] / direct), abs=1e-3)
    assert 0 < el < np.pi / 2


def test_packaged_nav_is_the_nominal_constellation():
    eph = read_nav(nominal_nav_path())
    ref = nominal_day_ephemerides(*NOMINAL_DAY)
    assert np.array_equal(eph.prn, ref.prn) and np.array_equal(eph.toe_s, ref.toe_s)
    prn = np.arange(1, 32)
    t = day_start_gps_s(*NOMINAL_DAY) + np.array([[1800.0], [40000.0]]) + np.zeros((1, 31))
    st = satellite_states(eph, prn, t)
    assert st.valid.all()
    r = np.linalg.norm(st.pos_ecef_m, axis=-1)
    assert np.all(np.abs(r - SEMI_MAJOR_AXIS_M) < 0.013 * SEMI_MAJOR_AXIS_M)
    # Inclination 55 deg: the orbit normal r x v (inertial velocity) makes 55 deg with the z axis.
    v_inertial = st.vel_ecef_mps + np.cross([0.0, 0.0, 7.2921151467e-5], st.pos_ecef_m)
    h = np.cross(st.pos_ecef_m, v_inertial)
    inc = np.degrees(np.arccos(h[..., 2] / np.linalg.norm(h, axis=-1)))
    assert np.allclose(inc, 55.0, atol=0.01)
    # Circular-ish orbit speed sqrt(GM / a).
    assert np.allclose(np.linalg.norm(v_inertial, axis=-1), np.sqrt(GM_M3PS2 / SEMI_MAJOR_AXIS_M), rtol=0.015)
    # Six orbital planes.
    normals = np.round(np.degrees(np.arctan2(h[0, :, 1], h[0, :, 0])) / 5.0)
    assert len(np.unique(normals)) == 6


def test_clock_bias_integrates_drift():
    t = np.arange(0.0, 300.0, 0.05)
    clk = simulate_clock(t, ClockParams(), np.random.default_rng(2))
    assert np.max(np.abs(np.gradient(clk.bias_s, t) - clk.drift)) < 1e-10
    assert 0.5e-7 <= abs(clk.drift[0]) <= 1.5e-7
    # The drift wanders over minutes (c x drift, m/s) but is close to linear over a 2 s window.
    drift_mps = 299_792_458.0 * clk.drift
    assert 0.05 < np.ptp(drift_mps) < 5.0
    window = drift_mps[: 40 * (drift_mps.size // 40)].reshape(-1, 40)
    tw = np.arange(40) * 0.05
    resid = [w - np.polyval(np.polyfit(tw, w, 1), tw) for w in window]
    assert np.sqrt(np.mean(np.square(resid))) < 0.005


def test_the_observation_rate_is_chosen_and_checked(tmp_path):
    from dr_fg.errors import ConfigError
    from dr_fg.io import load_drive
    from dr_fg.sim import simulate
    from dr_fg.sim.scenarios import scenario

    assert scenario("open-sky").gnss.period_s == 0.05
    assert scenario("open-sky", gnss_rate_hz=5.0).gnss.period_s == 0.2
    for bad in (0.1, 60.0, "5"):
        with pytest.raises(ConfigError, match="gnss_rate_hz"):
            scenario("open-sky", gnss_rate_hz=bad)
    drive = load_drive(
        simulate("open-sky", tmp_path / "d", seed=0, camera=False, gnss_rate_hz=1.0, length_m=100)
    )
    assert np.allclose(np.diff(drive.gnss.t_gps_s), 1.0)
