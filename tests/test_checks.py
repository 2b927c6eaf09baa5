"""Input dtypes: a float narrower than float64 is refused with its lost resolution named, integers are
widened where that is exact, and a drive built by hand is checked as a loaded one is."""

import dataclasses

import numpy as np
import pytest
from drive_factory import expect_data_error, make_drive

from dr_fg.checks import as_float64, as_times
from dr_fg.errors import DataError
from dr_fg.io import load_drive
from dr_fg.pipeline import Pipeline, RunConfig
from dr_fg.staged.calibration import fit_wheel_scale
from dr_fg.staged.dead_reckoning import dead_reckon, gyro_heading_at
from dr_fg.trajectory import Trajectory

GPS_S = 1.4e9 + np.arange(0.0, 10.0, 0.05)  # GPS seconds in 2024


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("DR_FG_CACHE_DIR", str(tmp_path / "cache"))


@pytest.fixture
def drive(tmp_path):
    return load_drive(make_drive(tmp_path / "drive").root)


def test_float32_gps_seconds_are_refused_with_their_resolution():
    # float32 holds 1.4e9 only to 128 s: the 200 epochs collapse onto one value
    assert np.unique(GPS_S.astype(np.float32)).size == 1
    with pytest.raises(DataError) as info:
        as_times("can.csv t", GPS_S.astype(np.float32))
    expected = "can.csv t is float32, which holds values only 128 apart at 1.4e+09; pass float64"
    assert str(info.value) == expected
    with pytest.raises(DataError, match="float16, which holds values only 0.5 apart at 1000"):
        as_times("t", np.array([1.0, 1000.0], dtype=np.float16))


def test_integer_times_are_widened_exactly_and_other_kinds_refused():
    t = as_times("t", np.array([1_400_000_000, 1_400_000_001], dtype=np.int64))
    assert t.dtype == np.float64 and t.tolist() == [1.4e9, 1.4e9 + 1]
    assert as_times("t", GPS_S) is GPS_S  # float64 passes through uncopied
    for bad in (np.array(["1", "2"]), np.array([True, False])):
        with pytest.raises(DataError, match="t must be numbers"):
            as_times("t", bad)


def test_a_time_fault_names_the_row_in_a_file_and_the_index_outside_one(tmp_path):
    t = np.array([0.0, 1.0, 1.0, 2.0])
    with pytest.raises(DataError) as info:
        as_times("can.csv t", t, path=tmp_path / "can.csv", first_row=2)
    expect_data_error(info, tmp_path / "can.csv", "can.csv t: time does not increase (1.0 then 1.0)", row=4)
    with pytest.raises(DataError) as info:
        as_times("t", [0.0, np.nan])
    assert info.value.epoch == 1 and "time is not finite" in str(info.value)
    assert as_times("t", t, order="non-decreasing") is t
    with pytest.raises(DataError, match=r"time decreases \(1.0 then 0.5\)"):
        as_times("t", [0.0, 1.0, 0.5], order="non-decreasing")
    with pytest.raises(DataError, match="at least 2, got shape"):
        as_times("t", [0.0], min_size=2)


def test_values_may_be_nan_but_not_narrow():
    out = as_float64("query times", [[1.0, np.nan]])
    assert out.dtype == np.float64 and out.shape == (1, 2) and np.isnan(out[0, 1])
    with pytest.raises(DataError, match="query times is float32"):
        as_float64("query times", np.array([1.0], dtype=np.float32))


@pytest.mark.parametrize(
    ("part", "name", "make", "fragment"),
    [
        ("gnss", "pseudorange_m", lambda a: a.astype(np.float32), "pseudorange_m is float32, which holds"),
        ("gnss", "t_gps_s", lambda a: a.astype(np.float32), "observation epochs is float32"),
        ("gnss", "prn", lambda a: a.astype(float), "prn must be integers, got dtype float64"),
        ("ephemerides", "iode", lambda a: a.astype(float), "'iode' must be integers"),
        ("ephemerides", "sqrt_a_sqrtm", lambda a: a.astype(np.float32), "'sqrt_a_sqrtm' is float32"),
        ("can", "t_s", lambda a: a.astype(np.float32), "can.csv t is float32"),
        ("can", "wheel_speed_mps", lambda a: np.round(a).astype(int), "'wheel_speed_mps' is int64; store"),
        ("reference", "yaw_rad", lambda a: a.astype(np.float32), "'yaw_rad' is float32"),
    ],
)
def test_a_drive_built_by_hand_must_hold_what_the_loader_holds(drive, part, name, make, fragment):
    stream = getattr(drive, part)
    changed = dataclasses.replace(stream, **{name: make(getattr(stream, name))})
    bad = dataclasses.replace(drive, **{part: changed})
    drive.check()
    with pytest.raises(DataError, match=fragment):
        bad.check()


def test_float32_pseudoranges_are_refused_before_any_method(drive):
    """Before, ``estimate`` ran on them: on the demo drive ``imu+gps-tc`` moved from 0.074 to 0.078 m per
    100 m, without a word."""
    pr = drive.gnss.pseudorange_m
    gnss = dataclasses.replace(drive.gnss, pseudorange_m=pr.astype(np.float32))
    bad = dataclasses.replace(drive, gnss=gnss)
    pipeline = Pipeline(drive.path, RunConfig(methods=("imu+gps-tc",)))
    with pytest.raises(DataError, match="pseudorange_m is float32, which holds values only 2 apart"):
        pipeline.estimate(bad)
    assert pipeline.timings_s == {}  # refused before the GNSS products


def test_the_lever_arm_must_be_three_finite_numbers(drive):
    for lever in (np.zeros(2), np.array([0.0, np.nan, 1.0]), np.zeros(3, dtype=np.float32)):
        with pytest.raises(DataError, match="antenna_lever_arm_m"):
            dataclasses.replace(drive, antenna_lever_arm_m=lever).check()


def test_array_functions_refuse_float32_gps_seconds():
    """Before, they widened the float32 times and then failed on the collapsed epochs with "times do
    not increase", which did not say why."""
    t32 = GPS_S.astype(np.float32)
    speed, rate = np.full(GPS_S.size, 5.0), np.zeros(GPS_S.size)
    with pytest.raises(DataError, match="wheel speed is float32, which holds values only 128 apart"):
        fit_wheel_scale(t32, speed, GPS_S, speed)
    with pytest.raises(DataError, match="CAN times is float32"):
        dead_reckon(t32, speed, rate, p0_enu_m=[0.0, 0.0], yaw0_rad=0.0)
    with pytest.raises(DataError, match="query times is float32"):
        gyro_heading_at(GPS_S, rate, t32)
    with pytest.raises(DataError, match="trajectory times is float32"):
        Trajectory(t32, np.zeros((GPS_S.size, 3)), np.tile(np.eye(3), (GPS_S.size, 1, 1))).check()
    # the same calls in float64 run
    assert fit_wheel_scale(GPS_S, speed, GPS_S, speed * 1.02).scale == pytest.approx(1.02)
    assert dead_reckon(GPS_S, speed, rate, p0_enu_m=[0.0, 0.0], yaw0_rad=0.0).p_enu_m[-1, 0] == pytest.approx(
        5.0 * (GPS_S[-1] - GPS_S[0])
    )
    Trajectory.from_yaw(GPS_S, np.zeros((GPS_S.size, 2)), rate).check()


@pytest.mark.parametrize(
    ("change", "fragment"),
    [
        ({"fx": -30.0}, "key 'fx': Input should be greater than 0"),
        ({"cx": 40.0}, "principal point (40.0, 12.0) lies outside the 32x24 image"),
        ({"distortion": np.zeros(4)}, "key 'distortion': List should have at least 5 items"),
        ({"T_body_camera": np.eye(4)[[1, 0, 2, 3]]}, "key 'T_body_camera': rotation block is not a proper"),
    ],
)
def test_a_calibration_built_by_hand_is_checked_as_dataset_toml_is(drive, change, fragment):
    cal = drive.camera.calibration
    drive.camera.check()
    bad = dataclasses.replace(drive.camera, calibration=dataclasses.replace(cal, **change))
    with pytest.raises(DataError) as info:
        bad.check()
    expect_data_error(info, drive.camera.source, f"camera calibration: {fragment}")
