"""The CAN log's units and signs against Doppler references (dr_fg.can_units): real recordings pass as
logged and fail negated or rescaled; a run refuses a faulty log in one line naming it."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import rav4_speeds, shared_path

from dr_fg.can_units import MIN_SAMPLES, can_unit_ratios, check_can_units
from dr_fg.errors import DataError


def adis():
    """The rtklibexplorer car drive's ADIS16465 yaw rate (z up) and RTK course and speed (fixed, above
    3 m/s), on the IMU's clock mapped onto its GPST span (as in test_can_timing)."""
    folder = shared_path("drives", "rtklibexplorer_drive_0708")
    imu = np.loadtxt(folder / "imu_1934.csv", delimiter=",")
    tick = imu[:, 6]
    t_imu = 70461.854 + (tick - tick[0]) / (tick[-1] - tick[0]) * 548.731
    rows = [r.split() for r in (folder / "gnss_1934_sf.pos").read_text().splitlines()]
    rows = [r for r in rows if r and not r[0].startswith("%")]
    t = np.array([[float(x) for x in r[1].split(":")] for r in rows]) @ [3600.0, 60.0, 1.0]
    q = np.array([float(r[5]) for r in rows])
    vn, ve = (np.array([float(r[k]) for r in rows]) for k in (15, 16))
    ok = (q == 1) & (np.hypot(vn, ve) > 3.0)
    return t_imu, np.radians(imu[:, 5]), t[ok], np.hypot(vn, ve)[ok], np.arctan2(vn, ve)[ok]


def test_a_real_imu_and_rtk_pass_as_logged_and_fail_negated_or_in_degrees():
    t_imu, rate, t, speed, course = adis()
    # the IMU has no wheel speed: the RTK speed itself stands in, so the speed ratio is 1
    wheel = np.interp(t_imu, t, speed)
    units = can_unit_ratios(t_imu, wheel, rate, t, speed, course)
    assert units.yaw_ratios.size > 100 and units.yaw_ratio == pytest.approx(1.0, abs=0.05)
    check_can_units(units)
    with pytest.raises(DataError, match="opposite way"):
        check_can_units(can_unit_ratios(t_imu, wheel, -rate, t, speed, course))
    with pytest.raises(DataError, match="deg/s"):
        check_can_units(can_unit_ratios(t_imu, wheel, np.degrees(rate), t, speed, course))


def test_the_rav4_can_speed_passes_in_m_per_s_and_fails_in_km_per_h():
    t_can, can, t_ref, speed = rav4_speeds()
    heading = np.full(t_ref.size, np.nan)  # the speed check alone
    units = can_unit_ratios(t_can, can, np.zeros(t_can.size), t_ref, speed, heading)
    assert units.speed_ratio == pytest.approx(1.0088, abs=0.01) and units.yaw_ratios.size == 0
    check_can_units(units)
    with pytest.raises(DataError, match="km/h"):
        check_can_units(can_unit_ratios(t_can, 3.6 * can, np.zeros(t_can.size), t_ref, speed, heading))


def test_too_few_ratios_judge_nothing():
    t = np.arange(0.0, 30.0, 0.01)
    rate = -0.3 * np.sin(2 * np.pi * t / 15.0)  # negated
    heading = np.cumsum(-rate) * 0.01
    keep = np.arange(0, t.size, 100)[: MIN_SAMPLES // 2]
    units = can_unit_ratios(t, np.full(t.size, 5.0), rate, t[keep], np.full(keep.size, 5.0), heading[keep])
    assert 0 < units.yaw_ratios.size < MIN_SAMPLES and units.yaw_ratio == pytest.approx(-1.0, abs=0.05)
    check_can_units(units)  # no verdict on so little


def test_a_run_refuses_a_negated_yaw_rate_in_one_line(tmp_path):
    from dr_fg.pipeline import Pipeline, RunConfig
    from dr_fg.sim import simulate

    path = simulate("open-sky", tmp_path / "drive", seed=0, camera=False)
    lines = (path / "can.csv").read_text().splitlines()
    flipped = [lines[0]] + [",".join([*r.split(",")[:2], repr(-float(r.split(",")[2]))]) for r in lines[1:]]
    (path / "can.csv").write_text("\n".join(flipped) + "\n")
    with pytest.raises(DataError, match=r"can\.csv: yaw_rate_radps turns the opposite way"):
        Pipeline(path, RunConfig.build(methods=("imu+gps-tc",))).run(tmp_path / "out")
