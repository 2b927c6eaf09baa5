"""Whole simulated drives: the folder loads, the GNSS statistics of the scenarios, Doppler physics on
LOS epochs, determinism, a real navigation file and a recorded trajectory."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import shared_path

from dr_fg.errors import ConfigError, DataError
from dr_fg.frames import R_ecef_enu, enu_to_ecef, lla_to_enu, rot_zyx
from dr_fg.gnss.ephemeris import satellite_states_at_reception
from dr_fg.gnss.time import gps_seconds
from dr_fg.gnss.velocity import doppler_velocity
from dr_fg.io.loader import load_drive
from dr_fg.sim import simulate
from dr_fg.sim.drive import generate
from dr_fg.sim.raytrace import PATH_LOS, PATH_NLOS
from dr_fg.sim.scenarios import scenario
from dr_fg.sim.writer import gnss_statistics, publish_once

LEVER_M = np.array([0.0, 0.0, 1.5])


def _truth_columns(drive_dir: Path, prn: np.ndarray) -> dict[str, np.ndarray]:
    """The drive's GNSS truth, columns aligned to the observation file's PRNs."""
    with np.load(drive_dir / "truth" / "gnss_truth.npz") as npz:
        tr = {k: npz[k] for k in npz.files}
    cols = np.searchsorted(tr["prn"], prn)
    assert np.array_equal(tr["prn"][cols], prn)
    return {k: (v[:, cols] if v.ndim == 2 else v) for k, v in tr.items()}


@pytest.fixture(scope="module")
def small_drive(tmp_path_factory) -> Path:
    return simulate(
        "shinjuku", tmp_path_factory.mktemp("sim") / "drive", seed=1, length_m=130.0, camera_scale=0.05
    )


def test_generated_drive_loads(small_drive):
    drive = load_drive(small_drive, verify_images=True)
    assert drive.name == "shinjuku-sim-130m-seed1"
    assert drive.camera is not None and len(drive.camera) > 100
    assert drive.camera.calibration.width == 64 and drive.camera.image(0).shape == (48, 64)
    assert np.allclose(np.diff(drive.gnss.t_gps_s), 0.05, atol=1e-6)
    assert np.allclose(np.diff(drive.reference.t_s), 0.005, atol=1e-6)
    assert np.allclose(np.diff(drive.camera.t_s), 1 / 15, atol=1e-5)
    assert drive.gnss.approx_position_ecef_m is None
    np.testing.assert_allclose(drive.antenna_lever_arm_m, LEVER_M)
    # The reference is the simulated truth: travelled distance = the course length.
    assert drive.reference.path_length_m == pytest.approx(130.0, abs=1.0)
    assert (small_drive / "truth" / "buildings.json").is_file()


def test_same_seed_same_files_other_seed_differs(small_drive, tmp_path):
    again = simulate("shinjuku", tmp_path / "again", seed=1, length_m=130.0, camera_scale=0.05)
    files = sorted(p.relative_to(small_drive) for p in small_drive.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(again) for p in again.rglob("*") if p.is_file())
    assert sum(f.suffix == ".png" for f in files) > 100
    for f in files:
        a, b = (small_drive / f).read_bytes(), (again / f).read_bytes()
        assert a == b, f"{f} differs between two runs with the same seed"
    other = simulate("shinjuku", tmp_path / "other", seed=2, length_m=130.0, camera=False)
    assert (other / "can.csv").read_bytes() != (small_drive / "can.csv").read_bytes()
    assert (other / "gnss" / "obs.rnx").read_bytes() != (small_drive / "gnss" / "obs.rnx").read_bytes()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_shinjuku_canyon_statistics(seed):
    stats = gnss_statistics(generate(scenario("shinjuku", seed=seed, camera=False)))
    assert stats["fraction_epochs_lt4_los"] >= 0.30
    assert stats["nlos_fraction_of_measurements"] > 0.05


def test_open_sky_statistics():
    sim = generate(scenario("open-sky", seed=0, camera=False))
    stats = gnss_statistics(sim)
    assert stats["fraction_epochs_ge6_tracked"] >= 0.95
    assert stats["nlos_fraction_of_measurements"] == 0.0
    assert len(sim.world.buildings) == 0


def _antenna_truth(drive):
    """Antenna ECEF position and velocity at the GNSS epochs, from reference.csv."""
    ref = drive.reference
    idx = np.searchsorted(ref.t_s, drive.gnss.t_gps_s - 1e-6)
    assert np.allclose(ref.t_s[idx], drive.gnss.t_gps_s, atol=1e-6)
    R = rot_zyx(ref.yaw_rad[idx], ref.pitch_rad[idx], ref.roll_rad[idx])
    ant_ecef = enu_to_ecef(ref.p_enu_m[idx] + R @ LEVER_M, drive.origin)
    v_ecef = ref.v_enu_mps[idx] @ R_ecef_enu(drive.origin.lat_deg, drive.origin.lon_deg).T
    return ant_ecef, v_ecef


def test_los_doppler_gives_the_true_velocity(tmp_path):
    path = simulate("open-sky", tmp_path / "open", seed=3, length_m=250.0, camera=False)
    drive = load_drive(path)
    tr = _truth_columns(path, drive.gnss.prn)
    ant_ecef, v_true = _antenna_truth(drive)
    sat = satellite_states_at_reception(drive.gnss, drive.ephemerides, ant_ecef)
    fix = doppler_velocity(drive.gnss, sat, ant_ecef)
    tracked = np.isfinite(drive.gnss.doppler_hz)
    assert np.array_equal(tracked, tr["tracked"])
    los_only = ~np.any(tracked & (tr["path_class"] != PATH_LOS), axis=1)
    # Epochs with an injected gross Doppler error test the exclusion, not the LOS physics: left out.
    clean = los_only & (tracked.sum(axis=1) >= 5) & ~np.any(tr["doppler_outlier"], axis=1) & fix.valid
    assert clean.mean() > 0.8
    err = fix.v_ecef_mps[clean] - v_true[clean]
    assert np.sqrt(np.mean(np.sum(err**2, axis=1))) <= 0.05
    drift_err = fix.clock_drift_mps[clean] - 299_792_458.0 * tr["clock_drift"][clean]
    assert np.sqrt(np.mean(drift_err**2)) <= 0.05
    # Noise-free truth in the file agrees with the model prr = u.(v_sat - v_rx) + c dtr_dot - c dts_dot.
    prr = -drive.gnss.doppler_hz * 299_792_458.0 / 1575.42e6
    assert np.nanmedian(np.abs(prr - tr["prr_mps"])) < 0.05


def test_nlos_paths_are_the_mirrored_satellite():
    sim = generate(scenario("shinjuku", seed=0, length_m=200.0, camera=False))
    tr = sim.gnss_truth
    nlos = (tr.path_class == PATH_NLOS) & tr.tracked
    assert nlos.sum() > 100 and np.all(tr.excess_path_m[nlos] > 0)
    # The range rate is the time derivative of the path length (the mirrored satellite's range on NLOS
    # paths), wherever the same path (class and reflector) persists over three epochs.
    rate_num = (tr.range_m[2:] - tr.range_m[:-2]) / (2 * 0.05)
    same = (
        (tr.path_class[2:] == tr.path_class[1:-1])
        & (tr.path_class[:-2] == tr.path_class[1:-1])
        & (tr.reflector[2:] == tr.reflector[1:-1])
        & (tr.reflector[:-2] == tr.reflector[1:-1])
    )
    for cls in (PATH_LOS, PATH_NLOS):
        sel = same & (tr.path_class[1:-1] == cls)
        assert sel.sum() > 100
        assert np.max(np.abs(rate_num - tr.range_rate_mps[1:-1])[sel]) < 0.01
    # Pseudorange = path + c dtr - c dts + noise: after the path and the receiver clock, what is left
    # (the satellite clock) is the same on LOS and NLOS measurements of a satellite.
    left = sim.gnss.pseudorange_m - tr.range_m - 299_792_458.0 * tr.clock_bias_s[:, None]
    los = (tr.path_class == PATH_LOS) & tr.tracked
    both = np.flatnonzero((los.sum(axis=0) > 50) & (nlos.sum(axis=0) > 50))
    assert both.size >= 1
    for s in both:
        assert abs(np.median(left[nlos[:, s], s]) - np.median(left[los[:, s], s])) < 1.5


def test_real_navigation_file(tmp_path, esbc_nav):
    path = simulate("shinjuku", tmp_path / "esbc", seed=0, length_m=120.0, camera=False, nav=esbc_nav)
    drive = load_drive(path)
    day = gps_seconds(2020, 6, 25, 0, 0, 0.0)
    assert day <= drive.gnss.t_gps_s[0] and drive.gnss.t_gps_s[-1] < day + 86_400.0
    assert drive.origin.lat_deg == pytest.approx(35.6909) and drive.origin.lon_deg == pytest.approx(139.6995)
    assert drive.gnss.prn.size >= 6
    assert set(drive.ephemerides.prn.tolist()) >= set(drive.gnss.prn.tolist())


def test_a_recorded_heading_in_the_wrong_convention_is_refused(tmp_path):
    """The Nagoya export's heading is clockwise from north and follows its velocity once converted;
    the same column holding the yaw from east instead (90 deg - heading) is refused, saying so."""
    from dr_fg.sim.trajectory import read_trajectory

    src = shared_path("trajectories", "nagoya_taroz", "reference.csv")
    read_trajectory(src)
    lines = src.read_text().splitlines()
    rows = [r.split(",") for r in lines[1:]]
    for r in rows:
        r[10] = f"{90.0 - float(r[10]):.3f}"
    bad = tmp_path / "reference.csv"
    bad.write_text("\n".join([lines[0], *(",".join(r) for r in rows)]) + "\n")
    with pytest.raises(DataError) as info:
        read_trajectory(bad)
    msg = str(info.value)
    assert info.value.path == bad and "heading disagrees with the direction of travel by a median" in msg
    assert msg.endswith("the column holds a yaw from east, counter-clockwise: write heading = 90 deg - yaw")


@pytest.mark.parametrize("velocity", [True, False])
def test_a_reference_layout_trajectory_with_a_compass_yaw_is_refused(tmp_path, velocity):
    """The tiny drive's reference.csv (travel 30 deg from east) drives a simulation as it is; with its
    yaw written as a compass heading it is refused, against its velocity columns or its positions."""
    from drive_factory import make_drive

    from dr_fg.sim.trajectory import read_trajectory

    path = make_drive(tmp_path / "drive").root / "reference.csv"
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    keep = [i for i, name in enumerate(header) if velocity or not name.startswith("v")]
    rows = [r.split(",") for r in lines[1:]]
    path.write_text("\n".join(",".join(r[i] for i in keep) for r in [header, *rows]) + "\n")
    assert read_trajectory(path).yaw_rad == pytest.approx(np.radians(30.0))
    yaw = header.index("yaw_deg")
    for r in rows:
        r[yaw] = repr(90.0 - float(r[yaw]))
    path.write_text("\n".join(",".join(r[i] for i in keep) for r in [header, *rows]) + "\n")
    with pytest.raises(DataError) as info:
        read_trajectory(path)
    msg = str(info.value)
    assert "yaw_deg disagrees with the direction of travel by a median 30.0 deg" in msg, msg
    assert msg.endswith("write yaw_deg = 90 - heading"), msg


def test_recorded_trajectory(tmp_path):
    src = shared_path("trajectories", "nagoya_taroz", "reference.csv")
    path = simulate("shinjuku", tmp_path / "nagoya", seed=0, length_m=250.0, camera=False, trajectory=src)
    drive = load_drive(path)
    raw = np.genfromtxt(src, delimiter=",", skip_header=1)
    t_file = raw[:, 1] * 604_800.0 + raw[:, 0]
    assert drive.gnss.t_gps_s[0] == pytest.approx(t_file[0], abs=1e-6)
    ref = drive.reference
    # The recorded point sits ahead of the rear axle, where the truth is put (no sideslip there).
    point = json.loads((path / "truth" / "sensors.json").read_text())["recorded_point"]
    assert 0.5 < point["lever_x_m"] < 1.5 and abs(point["crab_rad"]) < np.radians(1.0)
    assert point["residual_rms_mps"] < 0.3 * point["lateral_rms_mps"]
    # its pitch is 2.2 deg off the car's climb (the unit's mounting): turned, the car climbs along body x
    assert np.degrees(abs(point["pitch_offset_rad"])) > 1.0
    R = rot_zyx(ref.yaw_rad, ref.pitch_rad, ref.roll_rad)
    up = np.einsum("ni,ni->n", ref.v_enu_mps, R[:, :, 2])
    fwd = np.einsum("ni,ni->n", ref.v_enu_mps, R[:, :, 0])
    assert abs(np.sum(up[fwd > 2.0]) / np.sum(fwd[fwd > 2.0])) < np.radians(0.2)
    # Truth positions follow the recorded ones, moved back along the heading (light smoothing only), at
    # the file's own times.
    sel = (t_file >= ref.t_s[0]) & (t_file <= ref.t_s[-1])
    p_file = lla_to_enu(raw[sel, 2], raw[sel, 3], raw[sel, 4], drive.origin)
    p_sim = np.column_stack([np.interp(t_file[sel], ref.t_s, ref.p_enu_m[:, k]) for k in range(3)])
    yaw_sim = np.interp(t_file[sel], ref.t_s, np.unwrap(ref.yaw_rad))
    forward = np.column_stack([np.cos(yaw_sim), np.sin(yaw_sim), np.zeros_like(yaw_sim)])
    assert np.max(np.linalg.norm(p_sim + point["lever_x_m"] * forward - p_file, axis=1)) < 0.3
    assert ref.path_length_m == pytest.approx(250.0, abs=5.0)
    # Yaw (from east, counter-clockwise) agrees with the velocity direction while moving.
    moving = np.hypot(ref.v_enu_mps[:, 0], ref.v_enu_mps[:, 1]) > 3.0
    course = np.arctan2(ref.v_enu_mps[moving, 1], ref.v_enu_mps[moving, 0])
    assert np.median(np.abs(np.angle(np.exp(1j * (ref.yaw_rad[moving] - course))))) < np.radians(3.0)
    sideways = -np.sin(ref.yaw_rad) * ref.v_enu_mps[:, 0] + np.cos(ref.yaw_rad) * ref.v_enu_mps[:, 1]
    assert np.sqrt(np.mean(sideways[moving] ** 2)) < 0.03


def test_bad_arguments_raise_clear_errors(tmp_path):
    with pytest.raises(ConfigError, match="unknown scenario 'tokyo'"):
        simulate("tokyo", tmp_path / "x")
    with pytest.raises(ConfigError, match="does not exist"):
        simulate("shinjuku", tmp_path / "x", trajectory=tmp_path / "missing.csv")
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    with pytest.raises(DataError, match="unknown trajectory layout"):
        simulate("shinjuku", tmp_path / "x", trajectory=bad, camera=False)
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "f").write_text("")
    with pytest.raises(ConfigError, match="not empty"):
        simulate("shinjuku", tmp_path / "full", length_m=120.0, camera=False)


def test_publish_once_builds_then_reuses(tmp_path):
    calls = []

    def make(out: Path) -> None:
        calls.append(out)
        out.mkdir()
        (out / "dataset.toml").write_text('format = "dr-fg/1"\n')

    target = tmp_path / "drives" / "demo-abc"
    assert publish_once(target, make) == target
    assert publish_once(target, make) == target
    assert len(calls) == 1 and (target / "dataset.toml").is_file()
    assert [p.name for p in target.parent.iterdir()] == ["demo-abc"]  # no temporary folder left behind
