"""load_drive: a valid drive loads to the values written; each kind of bad input is one named DataError."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pymap3d
import pytest
from drive_factory import (
    IMAGE_SHAPE,
    LEVER_ARM_M,
    N_EPOCHS,
    ORIGIN,
    PRNS,
    T0_GPS_S,
    expect_data_error,
    make_drive,
    make_ephemerides,
    origin_ecef_m,
    replace_row,
    write_toml,
)

from dr_fg.errors import DataError
from dr_fg.frames import ecef_to_enu, enu_to_ecef
from dr_fg.gnss.time import gps_seconds
from dr_fg.io import load_drive
from dr_fg.io.containers import Origin


@pytest.fixture(autouse=True)
def _private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("DR_FG_CACHE_DIR", str(tmp_path / "cache"))


@pytest.fixture
def spec(tmp_path):
    return make_drive(tmp_path / "drive")


def load_error(path, **kwargs):
    with pytest.raises(DataError) as info:
        load_drive(path, **kwargs)
    return info


def rinex3_obs(codes: tuple[str, ...], values: dict[str, float]) -> str:
    """A two-epoch RINEX 3.04 GPS observation file with the given observation types."""

    def line(text: str, label: str) -> str:
        return f"{text:<60}{label:<20}\n"

    out = line(f"{'3.04':>9}{'':11}{'OBSERVATION DATA':<20}{'G':<20}", "RINEX VERSION / TYPE")
    out += line("DRFG", "MARKER NAME")
    out += line(f"G{len(codes):5d} " + " ".join(codes), "SYS / # / OBS TYPES")
    out += line(f"{2020:6d}{6:6d}{25:6d}{1:6d}{0:6d}{0.0:13.7f}{'':5}GPS", "TIME OF FIRST OBS")
    out += line("", "END OF HEADER")
    for sec in (0.0, 1.0):
        out += f"> 2020 06 25 01 00{sec:11.7f}  0{len(PRNS):3d}\n"
        for k, prn in enumerate(PRNS):
            fields = "".join(f"{values[c] + 1000.0 * k:14.3f}  " if c in values else " " * 16 for c in codes)
            out += f"G{prn:02d}{fields}".rstrip() + "\n"
    return out


# --- the valid drive ---------------------------------------------------------------------------------


def test_valid_drive_loads_as_written(spec):
    drive = load_drive(spec.root)
    assert drive.name == "tiny"
    np.testing.assert_array_equal(drive.antenna_lever_arm_m, LEVER_ARM_M)

    g = drive.gnss
    assert g.pseudorange_m.shape == g.doppler_hz.shape == g.cn0_dbhz.shape == (N_EPOCHS, PRNS.size)
    np.testing.assert_array_equal(g.prn, PRNS)
    np.testing.assert_allclose(g.t_gps_s, spec.gnss.t_gps_s, rtol=0, atol=1e-7)
    np.testing.assert_allclose(g.pseudorange_m, spec.gnss.pseudorange_m, rtol=0, atol=1e-3)
    np.testing.assert_allclose(g.doppler_hz, spec.gnss.doppler_hz, rtol=0, atol=1e-3)  # NaN where written
    assert drive.ephemerides.n_records == PRNS.size
    np.testing.assert_allclose(drive.ephemerides.toe_s, spec.ephemerides.toe_s, rtol=0, atol=1e-6)

    np.testing.assert_allclose(drive.can.t_s, spec.can_t_s, rtol=0, atol=5e-4)
    np.testing.assert_allclose(drive.can.wheel_speed_mps, spec.wheel_speed_mps, rtol=0, atol=5e-7)
    np.testing.assert_allclose(drive.can.yaw_rate_radps, spec.yaw_rate_radps, rtol=0, atol=5e-7)

    cam = drive.camera
    assert len(cam) == 2 and cam.calibration.width == IMAGE_SHAPE[1]
    np.testing.assert_allclose(cam.t_s, spec.frame_t_s, rtol=0, atol=5e-4)
    np.testing.assert_array_equal(cam.image(0), spec.images[0])
    assert cam.image(1).shape == IMAGE_SHAPE and cam.image(1).dtype == np.uint8
    np.testing.assert_array_equal(cam.calibration.T_body_camera, spec.toml["camera"]["T_body_camera"])


def test_a_loaded_drive_cannot_be_changed(spec):
    """The containers are frozen dataclasses and their arrays are read-only: a method that wrote into
    a stream would change what every later method reads."""
    drive = load_drive(spec.root)
    streams = (drive.gnss, drive.ephemerides, drive.can, drive.camera, drive.reference)
    arrays = [v for s in streams for v in vars(s).values() if isinstance(v, np.ndarray)]
    arrays.append(drive.antenna_lever_arm_m)
    assert len(arrays) >= 30 and not any(a.flags.writeable for a in arrays)
    with pytest.raises(ValueError, match="read-only"):
        drive.can.wheel_speed_mps[0] = 0.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        drive.can.wheel_speed_mps = np.zeros(3)


def test_reference_origin_defaults_to_first_row(spec):
    drive = load_drive(spec.root)
    assert drive.extra["origin_source"] == "reference.csv"
    ref = drive.reference
    np.testing.assert_allclose(ref.p_enu_m[0], 0.0, atol=1e-6)
    # The track was laid out in ENU about ORIGIN, which is its first point.
    np.testing.assert_allclose(ref.p_enu_m, spec.ref_p_enu_m, rtol=0, atol=1e-5)
    np.testing.assert_allclose(
        [drive.origin.lat_deg, drive.origin.lon_deg], [ORIGIN.lat_deg, ORIGIN.lon_deg], atol=1e-11
    )
    np.testing.assert_allclose(
        np.degrees([ref.roll_rad, ref.pitch_rad, ref.yaw_rad]).T, spec.ref_rpy_deg, atol=1e-9
    )
    np.testing.assert_allclose(ref.v_enu_mps, spec.ref_v_enu_mps, atol=1e-9)
    assert ref.path_length_m == pytest.approx(5.0 * N_EPOCHS, abs=1e-4)


def test_origin_from_dataset_toml(tmp_path):
    spec = make_drive(tmp_path / "drive")
    # An origin 100 m east and 50 m north of the track's start.
    lat, lon, h = pymap3d.enu2geodetic(100.0, 50.0, -2.0, ORIGIN.lat_deg, ORIGIN.lon_deg, ORIGIN.height_m)
    write_toml(spec.root, {**spec.toml, "origin": {"lat_deg": lat, "lon_deg": lon, "height_m": h}})
    drive = load_drive(spec.root)
    assert drive.extra["origin_source"] == "dataset.toml"
    expected = ecef_to_enu(enu_to_ecef(spec.ref_p_enu_m, ORIGIN), Origin(lat, lon, h))
    np.testing.assert_allclose(drive.reference.p_enu_m, expected, rtol=0, atol=1e-5)
    np.testing.assert_allclose(drive.reference.p_enu_m[0], [-100.0, -50.0, 2.0], atol=2e-3)


def test_origin_from_static_observation_header(tmp_path):
    spec = make_drive(
        tmp_path / "drive", reference=False, moving=False, approx_position_ecef_m=origin_ecef_m()
    )
    drive = load_drive(spec.root)
    assert drive.extra["origin_source"] == "observation header"
    assert drive.reference is None
    back = enu_to_ecef(np.zeros(3), drive.origin)
    np.testing.assert_allclose(back, origin_ecef_m(), rtol=0, atol=1e-3)  # header holds 4 decimals


def test_origin_from_first_fix_on_real_data(tmp_path, esbc_obs, esbc_nav):
    from dr_fg.io import read_nav, read_obs

    obs = read_obs(esbc_obs)
    first = dataclasses.replace(
        obs,
        t_gps_s=obs.t_gps_s[:4],
        pseudorange_m=obs.pseudorange_m[:4],
        doppler_hz=obs.doppler_hz[:4],
        cn0_dbhz=obs.cn0_dbhz[:4],
    )
    spec = make_drive(
        tmp_path / "drive",
        gnss=first,
        ephemerides=read_nav(esbc_nav),
        camera=False,
        reference=False,
        moving=True,
    )
    drive = load_drive(spec.root)
    assert drive.extra["origin_source"] == "first GNSS fix"
    station_ecef_m = np.array([3582105.2910, 532589.7313, 5232754.8054])  # the header's APPROX POSITION
    offset = ecef_to_enu(station_ecef_m, drive.origin)
    # No atmosphere model in the fix: metres horizontally, tens of metres vertically.
    assert np.linalg.norm(offset[:2]) < 5.0 and abs(offset[2]) < 25.0


def test_verify_images_reads_every_image(spec):
    drive = load_drive(spec.root, verify_images=True)
    assert len(drive.camera) == 2


def test_name_defaults_to_folder(spec):
    write_toml(spec.root, {k: v for k, v in spec.toml.items() if k != "name"})
    assert load_drive(spec.root).name == "drive"


# --- missing things ----------------------------------------------------------------------------------


def test_missing_drive_folder(tmp_path):
    expect_data_error(load_error(tmp_path / "nowhere"), tmp_path / "nowhere", "folder")


@pytest.mark.parametrize(
    "name", ["dataset.toml", "can.csv", "gnss/obs.rnx", "gnss/nav.rnx", "camera/frames.csv"]
)
def test_missing_file(spec, name):
    (spec.root / name).unlink()
    expect_data_error(load_error(spec.root), spec.root / name, "missing")


def test_missing_column(spec):
    path = spec.root / "can.csv"
    replace_row(path, 1, "t,wheel_speed_mps,yaw_rate,counter")
    expect_data_error(load_error(spec.root), path, "missing column 'yaw_rate_radps'", row=1)


def test_missing_reference_column(spec):
    path = spec.root / "reference.csv"
    replace_row(path, 1, "t,lat_deg,lon_deg,height_m,roll_deg,pitch_deg,heading_deg,ve_mps,vn_mps,vu_mps")
    expect_data_error(load_error(spec.root), path, "missing column 'yaw_deg'", row=1)


def test_partial_reference_velocity(spec):
    path = spec.root / "reference.csv"
    replace_row(path, 1, "t,lat_deg,lon_deg,height_m,roll_deg,pitch_deg,yaw_deg,ve_mps,vn_mps,v_up")
    expect_data_error(load_error(spec.root), path, "'vu_mps'", row=1)


@pytest.mark.parametrize("velocity", [True, False])
def test_a_compass_heading_in_yaw_deg_is_refused(spec, velocity):
    """The tiny drive travels 30 deg from east; written as a compass heading (60 deg clockwise from
    north), its yaw disagrees with the travel by 30 deg, against its velocity columns or, without them,
    the rate of its positions."""
    path = spec.root / "reference.csv"
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    yaw, keep = header.index("yaw_deg"), [i for i, h in enumerate(header) if velocity or h[0] != "v"]
    rows = [r.split(",") for r in lines[1:]]
    for r in rows:
        r[yaw] = repr(90.0 - float(r[yaw]))
    path.write_text("\n".join(",".join(r[i] for i in keep) for r in [header, *rows]) + "\n")
    msg = expect_data_error(load_error(spec.root), path, "reference.csv yaw_deg disagrees with the direction")
    assert f"by a median 30.0 deg over {len(spec.ref_p_enu_m)} moving samples" in msg, msg
    assert msg.endswith("(a compass heading): write yaw_deg = 90 - heading"), msg


def test_camera_folder_without_camera_section(spec):
    write_toml(spec.root, {k: v for k, v in spec.toml.items() if k != "camera"})
    expect_data_error(load_error(spec.root), spec.root / "dataset.toml", "[camera] is required")


def test_camera_section_without_camera_folder(tmp_path):
    spec = make_drive(tmp_path / "drive", camera=False)
    write_toml(spec.root, {**spec.toml, "camera": make_drive(tmp_path / "other").toml["camera"]})
    expect_data_error(load_error(spec.root), spec.root / "dataset.toml", "no camera/ folder")


def test_two_observation_files(spec):
    (spec.root / "gnss" / "obs.crx").write_text("x")
    expect_data_error(load_error(spec.root), spec.root / "gnss", "more than one of obs.rnx, obs.crx")


# --- bad values --------------------------------------------------------------------------------------


def test_nan_in_can(spec):
    path = spec.root / "can.csv"
    replace_row(path, 5, f"{spec.can_t_s[3]:.3f},nan,0.002,3")
    expect_data_error(load_error(spec.root), path, "'wheel_speed_mps' is not finite", row=5)


def test_can_time_does_not_increase(spec):
    path = spec.root / "can.csv"
    replace_row(path, 7, f"{spec.can_t_s[4]:.3f},5.0,0.002,5")  # row 7 holds sample 5; repeat sample 4's t
    t4 = float(f"{spec.can_t_s[4]:.3f}")  # the values as plain numbers, not numpy reprs
    expect_data_error(load_error(spec.root), path, f"time does not increase ({t4!r} then {t4!r})", row=7)


def test_frame_time_does_not_increase(spec):
    path = spec.root / "camera" / "frames.csv"
    replace_row(path, 3, f"{spec.frame_t_s[0]:.3f},000001.png")
    expect_data_error(load_error(spec.root), path, "time does not increase", row=3)


def test_can_time_in_wrong_scale(spec):
    path = spec.root / "can.csv"
    t_since_start = spec.can_t_s - spec.can_t_s[0]
    np.savetxt(
        path,
        np.column_stack([t_since_start, spec.wheel_speed_mps, spec.yaw_rate_radps]),
        delimiter=",",
        header="t,wheel_speed_mps,yaw_rate_radps",
        comments="",
        fmt="%.6f",
    )
    expect_data_error(load_error(spec.root), path, "do not overlap the GNSS observations")


def test_unknown_key_in_dataset_toml(spec):
    camera = {**spec.toml["camera"], "fxx": 30.0}
    write_toml(spec.root, {**spec.toml, "camera": camera})
    msg = expect_data_error(load_error(spec.root), spec.root / "dataset.toml", "unknown key 'camera.fxx'")
    assert msg == f"{spec.root / 'dataset.toml'}: unknown key 'camera.fxx'"


def test_listed_image_missing(spec):
    (spec.root / "camera" / "000001.png").unlink()
    expect_data_error(
        load_error(spec.root), spec.root / "camera" / "frames.csv", "000001.png' is missing", row=3
    )


def test_listed_image_outside_camera_folder(spec):
    replace_row(spec.root / "camera" / "frames.csv", 2, f"{spec.frame_t_s[0]:.3f},../can.csv")
    expect_data_error(
        load_error(spec.root), spec.root / "camera" / "frames.csv", "relative to camera/", row=2
    )


def test_listed_image_unreadable(spec):
    (spec.root / "camera" / "000001.png").write_bytes(np.random.default_rng(1).bytes(500))
    listing = spec.root / "camera" / "frames.csv"
    drive = load_drive(spec.root)  # existence is checked at load, decoding on first use
    with pytest.raises(DataError) as info:
        drive.camera.image(1)
    expect_data_error(info, listing, "000001.png' is not a readable PNG or JPEG image", row=3)
    expect_data_error(
        load_error(spec.root, verify_images=True), listing, "000001.png' is not a readable", row=3
    )


def test_listed_image_wrong_size(spec):
    cv2.imwrite(str(spec.root / "camera" / "000000.png"), np.zeros((10, 10), np.uint8))
    expect_data_error(
        load_error(spec.root, verify_images=True),
        spec.root / "camera" / "frames.csv",
        "is 10x10, [camera] says 32x24",
        row=2,
    )


def test_observations_without_doppler(spec):
    path = spec.root / "gnss" / "obs.rnx"
    path.write_text(rinex3_obs(("C1C", "S1C"), {"C1C": 2.1e7, "S1C": 45.0}))
    expect_data_error(load_error(spec.root), path, "Doppler")


def test_observations_with_blank_doppler(spec):
    path = spec.root / "gnss" / "obs.rnx"
    path.write_text(rinex3_obs(("C1C", "D1C", "S1C"), {"C1C": 2.1e7, "S1C": 45.0}))
    expect_data_error(load_error(spec.root), path, "Doppler")


def test_nav_does_not_cover_observations(spec):
    from dr_fg.io.rinex_write import write_nav

    # toe 4 h - 4 s before the first epoch: epochs 0..4 are covered, epoch 5 (01:00:05) is the first not.
    eph = make_ephemerides(toe_s=T0_GPS_S + 4.0 - 4 * 3600.0)
    path = spec.root / "gnss" / "nav.rnx"
    write_nav(path, eph)
    t_bad = float(gps_seconds(2020, 6, 25, 1, 0, 5.0))
    msg = expect_data_error(load_error(spec.root), path, "does not cover the observations", epoch=t_bad)
    assert "2020-06-25T01:00:05.000 GPST" in msg and f"epoch {t_bad}" in msg
