"""The ``dr-fg`` command line, run as a user runs it (a subprocess of the installed console script)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib

import numpy as np
import pytest
from drive_factory import make_drive, replace_row, write_toml

from dr_fg import __version__
from dr_fg.cli import _print_table
from dr_fg.frames import rot_zyx
from dr_fg.io.results import read_tum, write_tum


def dr_fg(*args: str, tmp_path) -> subprocess.CompletedProcess:
    env = dict(os.environ, DR_FG_CACHE_DIR=str(tmp_path / "cache"))
    cmd = [sys.executable, "-c", "from dr_fg.cli import app; app()", *args]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)


def test_version(tmp_path):
    res = dr_fg("--version", tmp_path=tmp_path)
    assert res.returncode == 0
    assert res.stdout.strip() == f"dr-fg {__version__}"


def test_gnss_velocity_of_the_static_station(tmp_path, esbc_obs, esbc_nav):
    out = tmp_path / "v.csv"
    res = dr_fg(
        "gnss-velocity", "--obs", str(esbc_obs), "--nav", str(esbc_nav), "--out", str(out), tmp_path=tmp_path
    )
    assert res.returncode == 0, res.stderr
    header = out.read_text().splitlines()[0]
    assert header == "t,ve_mps,vn_mps,vu_mps,clock_drift_mps,n_used,n_excluded"
    rows = np.genfromtxt(out, delimiter=",", skip_header=1)
    assert rows.shape == (120, 7)
    horizontal = np.hypot(rows[:, 1], rows[:, 2])
    assert np.median(horizontal) <= 0.03
    assert (rows[:, 5] >= 4).all()


def test_info_lists_the_streams(tmp_path):
    spec = make_drive(tmp_path / "drive")
    res = dr_fg("info", str(tmp_path / "drive"), tmp_path=tmp_path)
    assert res.returncode == 0, res.stderr
    info = {line[:20].strip(): line[20:].strip() for line in res.stdout.splitlines()}
    n_sat = np.isfinite(spec.gnss.doppler_hz).sum(axis=1)
    assert (
        info["gps satellites/epoch"] == f"min {n_sat.min()}, median {np.median(n_sat):g}, max {n_sat.max()}"
    )
    assert info["gnss epochs"] == f"{spec.gnss.n_epochs} at 1.00 Hz"
    assert info["camera frames"].startswith("2 at ")
    ref_xy = spec.ref_p_enu_m[:, :2]
    length = np.sum(np.linalg.norm(np.diff(ref_xy, axis=0), axis=1))
    assert info["reference"].endswith(f"path {length:.1f} m")
    assert info["can gaps"] == "none longer than 0.10 s"
    assert info["records not read"] == "none (every record is GPS with L1 C/A)"
    # no epoch of this drive has four pseudoranges: nothing to judge the CAN log against
    assert info["can vs doppler"].startswith("not checked: ") and "4 pseudoranges" in info["can vs doppler"]


def test_info_counts_the_records_of_other_systems(tmp_path):
    """A Galileo record beside the GPS ones in every epoch: the drive loads as before, and info says
    how many records it did not read and why."""
    make_drive(tmp_path / "drive")
    obs = tmp_path / "drive" / "gnss" / "obs.rnx"
    out = []
    for line in obs.read_text().splitlines():
        if line.startswith("END OF HEADER", 60):
            out.append(f"{'E    2 C1C D1C':<60}SYS / # / OBS TYPES")
        if line.startswith(">"):
            line = line[:32] + f"{int(line[32:35]) + 1:3d}" + line[35:]
            out += [line, "E11  24000000.000         100.000"]
            continue
        out.append(line)
    obs.write_text("\n".join(out) + "\n")
    res = dr_fg("info", str(tmp_path / "drive"), tmp_path=tmp_path)
    assert res.returncode == 0, res.stderr
    line = next(x for x in res.stdout.splitlines() if x.startswith("records not read"))
    assert line.split(None, 3)[3] == "Galileo 10 (dr-fg reads GPS L1 C/A only)", line


def test_info_stops_on_a_negated_yaw_rate(tmp_path):
    from dr_fg.sim import simulate

    path = simulate("open-sky", tmp_path / "drive", seed=0, camera=False)
    res = dr_fg("info", str(path), tmp_path=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "Doppler heading turns 1.0" in res.stdout and "ms late (3 turns, not significant)" in res.stdout
    # in open sky every simulated signal is direct: none lies 6 dB below the direct signals' C/N0
    cn0_line = next(line for line in res.stdout.splitlines() if line.startswith("c/n0 vs elevation"))
    assert " 0 of " in cn0_line and "signals (0 %) more than 6 dB below" in cn0_line, cn0_line
    fix_line = next(line for line in res.stdout.splitlines() if line.startswith("receiver fixes"))
    assert fix_line.endswith("epochs with a fix, 0 (0 %) more than 30 m off their 10 s median"), fix_line
    lines = (path / "can.csv").read_text().splitlines()
    flipped = [lines[0]] + [",".join([*r.split(",")[:2], repr(-float(r.split(",")[2]))]) for r in lines[1:]]
    (path / "can.csv").write_text("\n".join(flipped) + "\n")
    res = dr_fg("info", str(path), tmp_path=tmp_path)
    assert res.returncode == 1
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and "can.csv: yaw_rate_radps turns the opposite way" in err[0], res.stderr


def test_info_reports_the_doppler_against_the_orbits_and_stops_on_a_negated_one(tmp_path):
    import dataclasses

    from dr_fg.io import load_drive
    from dr_fg.io.rinex_write import write_obs
    from dr_fg.sim import simulate

    path = simulate("open-sky", tmp_path / "drive", seed=1, length_m=150.0, camera=False)
    res = dr_fg("info", str(path), tmp_path=tmp_path)
    assert res.returncode == 0, res.stderr
    line = " ".join(next(x for x in res.stdout.splitlines() if x.startswith("doppler vs orbits")).split())
    slope, r2 = (float(line.split(key)[1].split()[0]) for key in ("slope ", "R² "))
    assert abs(slope - 1.0) < 0.01 and r2 > 0.99, line
    gnss = load_drive(path).gnss
    flipped = dataclasses.replace(gnss, doppler_hz=-gnss.doppler_hz)
    write_obs(path / "gnss" / "obs.rnx", flipped, marker_name="flipped", moving=True)
    for command in ("info", "run"):
        res = dr_fg(command, str(path), tmp_path=tmp_path)
        err = res.stderr.strip().splitlines()
        assert res.returncode == 1 and len(err) == 1, res.stderr
        assert "obs.rnx: the L1 Doppler has the wrong sign" in err[0], err[0]


def test_info_counts_the_scattered_fixes_of_a_canyon(tmp_path):
    """The simulated canyon's NLOS pseudoranges put many fixes far off their running median: info counts
    them against the robust track's own count and suggests the dead-reckoned receiver track."""
    from dr_fg.io import load_drive
    from dr_fg.products import receiver_positions
    from dr_fg.sim import simulate

    path = simulate("shinjuku", tmp_path / "c", seed=3, length_m=250.0, camera=False)
    res = dr_fg("info", str(path), tmp_path=tmp_path)
    assert res.returncode == 0, res.stderr
    drive = load_drive(path)
    rx = receiver_positions(drive.gnss, drive.ephemerides)
    n_fix = drive.gnss.n_epochs - rx.n_held
    line = " ".join(next(x for x in res.stdout.splitlines() if x.startswith("receiver fixes")).split())
    assert f"{n_fix} epochs with a fix, {rx.n_rejected} (" in line and rx.n_rejected > 0.1 * n_fix
    assert 'receiver_track = "dead-reckoning"' in line and "exclude_long_pseudoranges = true" in line


@pytest.mark.parametrize(
    "args",
    [
        ("info", "{missing}"),
        ("gnss-velocity", "--obs", "{missing}", "--nav", "{missing}", "--out", "{out}"),
    ],
)
def test_known_errors_are_one_line_and_exit_1(tmp_path, args):
    missing = tmp_path / "no-such-drive"
    argv = [a.format(missing=missing, out=tmp_path / "v.csv") for a in args]
    res = dr_fg(*argv, tmp_path=tmp_path)
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("dr-fg: error: ") and str(missing) in lines[0]
    assert "Traceback" not in res.stderr


def _nan_in_can(spec):
    replace_row(spec.root / "can.csv", 5, f"{spec.can_t_s[3]:.3f},nan,0.002")
    return spec.root / "can.csv"


def _time_goes_back(spec):
    replace_row(spec.root / "can.csv", 7, f"{spec.can_t_s[4]:.3f},5.0,0.002")
    return spec.root / "can.csv"


def _unknown_key(spec):
    write_toml(spec.root, {**spec.toml, "gnss": {**spec.toml["gnss"], "lever_arm": [0, 0, 1]}})
    return spec.root / "dataset.toml"


def _unreadable_image(spec):
    (spec.root / "camera" / "000001.png").write_bytes(b"not an image at all")
    return spec.root / "camera" / "frames.csv"


def _missing_can(spec):
    (spec.root / "can.csv").unlink()
    return spec.root / "can.csv"


@pytest.mark.parametrize(
    "breaker", [_nan_in_can, _time_goes_back, _unknown_key, _unreadable_image, _missing_can]
)
def test_bad_drive_is_one_line_naming_the_file(tmp_path, breaker):
    spec = make_drive(tmp_path / "drive")
    culprit = breaker(spec)
    res = dr_fg("info", str(spec.root), tmp_path=tmp_path)
    assert res.returncode == 1, res.stdout
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert str(culprit) in lines[0]


def test_simulate_run_evaluate_view_report(tmp_path):
    """The user's path through the tool on a short drive, every step a subprocess."""
    drive = tmp_path / "drive"
    res = dr_fg(
        "simulate",
        "--out",
        str(drive),
        "--seed",
        "4",
        "--length-m",
        "120",
        "--camera-scale",
        "0.25",
        tmp_path=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    res = dr_fg(
        "run", str(drive), "--method", "vo,imu+gps-tc", "--out", str(tmp_path / "results"), tmp_path=tmp_path
    )
    assert res.returncode == 0, res.stderr
    (run_dir,) = (tmp_path / "results").iterdir()
    assert "imu+gps-tc" in res.stdout and str(run_dir) in res.stdout
    metrics = json.loads((run_dir / "metrics.json").read_text())
    # the VO's tracking statistics are reported with it
    vo_stats = metrics["diagnostics"]["vo"]
    assert vo_stats["n_frames"] == len((drive / "camera" / "frames.csv").read_text().splitlines()) - 1
    assert vo_stats["tracks_per_frame"] > 50 and 0.5 < vo_stats["inlier_ratio"] <= 1.0
    assert 0.0 < vo_stats["reprojection_rms_px"] < 2.0
    assert {"n_keyframes", "n_rejected_pnp", "n_wheel_placed", "n_reinitialisations"} <= set(vo_stats)
    assert abs(vo_stats["crab_deg"]) < 0.2
    # the mounting it found is the drive's, turned by that small crab angle
    calibrated = np.array(tomllib.loads((drive / "dataset.toml").read_text())["camera"]["T_body_camera"])
    found = np.array(vo_stats["T_body_camera"])
    cos_turn = (np.trace(found[:3, :3] @ calibrated[:3, :3].T) - 1.0) / 2.0
    assert np.degrees(np.arccos(min(cos_turn, 1.0))) < 0.2
    assert vo_stats["mounting_yaw_change_deg"] == pytest.approx(-vo_stats["crab_deg"], abs=1e-9)
    assert "estimated the camera mounting" not in " ".join(res.stdout.split())

    res = dr_fg("evaluate", str(drive), str(run_dir), "--json", str(tmp_path / "e.json"), tmp_path=tmp_path)
    assert res.returncode == 0, res.stderr
    scored = json.loads((tmp_path / "e.json").read_text())["methods"]
    for method in ("vo", "imu+gps-tc"):
        row = next(line for line in res.stdout.splitlines() if f" {method} " in line)
        value = float(row.split("│")[2])
        assert value == pytest.approx(metrics["methods"][method]["error_per_100m_m"], rel=0.01, abs=1e-3)
        # the file holds the figures of metrics.json, the per-piece split included (to the TUM file's um)
        for key in ("error_per_piece_m", "along_track_per_piece_m", "cross_track_per_piece_m"):
            np.testing.assert_allclose(scored[method][key], metrics["methods"][method][key], atol=1e-5)
        split = np.hypot(scored[method]["along_track_per_piece_m"], scored[method]["cross_track_per_piece_m"])
        np.testing.assert_allclose(split, scored[method]["error_per_piece_m"], rtol=1e-9)
    # another tool's file: times from the drive's start, poses in its own level frame
    t, pos, R = read_tum(run_dir / "trajectory_vo.tum")
    Rz = rot_zyx(2.0, 0.0, 0.0)
    write_tum(tmp_path / "theirs.tum", t - t[0], (pos - pos[0]) @ Rz.T, Rz @ R)
    res = dr_fg("evaluate", str(drive), str(tmp_path / "theirs.tum"), tmp_path=tmp_path)
    assert res.returncode == 1 and f"--time-offset {t[0]:.3f}" in res.stderr, res.stderr
    figures = {}
    for name, extra in (("trajectory_vo.tum", []), ("theirs.tum", ["--time-offset", repr(float(t[0]))])):
        out = tmp_path / f"{name}.json"
        args = ("evaluate", str(drive), str(tmp_path / name if extra else run_dir / name), "--align-start")
        res = dr_fg(*args, *extra, "--json", str(out), tmp_path=tmp_path)
        assert res.returncode == 0, res.stderr
        figures[name] = json.loads(out.read_text())["methods"]
    ours, theirs = figures["trajectory_vo.tum"]["vo"], figures["theirs.tum"]["theirs"]
    for key in ("error_per_100m_m", "final_error_m", "heading_rms_deg", "path_length_m"):
        assert theirs[key] == pytest.approx(ours[key], abs=1e-5), key
    # a file that covers part of the drive is noted with what it leaves out
    half = t <= t[0] + 0.5 * (t[-1] - t[0])
    write_tum(tmp_path / "half.tum", t[half], pos[half], R[half])
    res = dr_fg("evaluate", str(drive), str(tmp_path / "half.tum"), tmp_path=tmp_path)
    assert res.returncode == 0 and "note: half is scored on" in res.stdout, res.stdout
    # an output file that cannot be written is one line naming it (it was a FileNotFoundError traceback)
    nowhere = tmp_path / "no-such-folder" / "e.json"
    res = dr_fg("evaluate", str(drive), str(run_dir), "--json", str(nowhere), tmp_path=tmp_path)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 1 and len(lines) == 1, res.stderr
    assert lines[0] == f"dr-fg: error: {nowhere}: No such file or directory"

    res = dr_fg("view", str(run_dir), "--save", str(tmp_path / "x.rrd"), tmp_path=tmp_path)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "x.rrd").stat().st_size > 10_000
    res = dr_fg("report", str(run_dir), tmp_path=tmp_path)
    assert res.returncode == 0, res.stderr
    pngs = sorted((run_dir / "figures").glob("*.png"))
    assert len(pngs) == 4


def test_run_takes_a_config_file_and_the_no_vo_ablation(tmp_path):
    """Settings from a TOML file reach the run (and its run.toml, which can be passed back in);
    --no-vo runs the joint graph without its camera; a bad setting is one line naming the file."""
    drive = tmp_path / "drive"
    res = dr_fg(
        "simulate", "--out", str(drive), "--seed", "3", "--length-m", "120", "--camera-scale", "0.25",
        "--gyro-scale-error", "0.01", tmp_path=tmp_path,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert json.loads((drive / "truth" / "sensors.json").read_text())["gyro_scale_error"] == 0.01
    cfg = tmp_path / "settings.toml"
    cfg.write_text('methods = ["joint"]\n[graph.smoother]\nlag_s = 3.0\n')
    res = dr_fg(
        "run", str(drive), "--config", str(cfg), "--no-vo", "--out", str(tmp_path / "a"), tmp_path=tmp_path
    )
    assert res.returncode == 0, res.stderr
    (run_dir,) = (tmp_path / "a").iterdir()
    written = tomllib.loads((run_dir / "run.toml").read_text())["config"]
    assert written["methods"] == ["joint"]
    assert written["graph"]["smoother"]["lag_s"] == 3.0
    assert written["graph"]["camera"]["enabled"] is False
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["diagnostics"]["joint"]["n_keyframe_nodes"] == 0
    assert metrics["diagnostics"]["joint"]["n_frames"] == 0

    # the run.toml of that run reproduces it; --method overrides its methods
    res = dr_fg(
        "run", str(drive), "--config", str(run_dir / "run.toml"), "--method", "joint,joint-novo",
        "--out", str(tmp_path / "b"), tmp_path=tmp_path,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    (again,) = (tmp_path / "b").iterdir()
    m2 = json.loads((again / "metrics.json").read_text())["methods"]
    assert m2["joint"]["error_per_100m_m"] == pytest.approx(metrics["methods"]["joint"]["error_per_100m_m"])
    assert m2["joint-novo"]["error_per_100m_m"] == pytest.approx(m2["joint"]["error_per_100m_m"])

    cfg.write_text("[graph.smoother]\nlag_s = -1.0\n")
    res = dr_fg("run", str(drive), "--config", str(cfg), "--out", str(tmp_path / "c"), tmp_path=tmp_path)
    assert res.returncode == 1
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and str(cfg) in lines[0] and "lag_s" in lines[0], res.stderr


SCORED_DRIVE = {"name": "d", "reference_path_length_m": 500.0}
"""A drive with a reference: the table's notes then say nothing of scoring."""


@pytest.mark.parametrize(("change_pct", "noted"), [(-0.55, True), (0.3, True), (0.23, False), (None, False)])
def test_the_table_notes_an_estimated_focal_length(capsys, change_pct, noted):
    found = {} if change_pct is None else {"focal_length_change_pct": [change_pct, change_pct]}
    found |= {"fx_px": 682.4, "fy_px": 682.5} if found else {}
    diagnostics = {"joint": {"n_blocks": 3}, "joint-batch": found}
    _print_table({"drive": SCORED_DRIVE, "methods": {}, "diagnostics": diagnostics})
    out = " ".join(capsys.readouterr().out.split())  # the console wraps long lines
    assert ("note: " in out) is noted
    if noted:
        assert f"note: joint-batch estimated the focal length {change_pct:+.2f} % from dataset.toml's" in out
        assert "(fx 682.4 px, fy 682.5 px;" in out


@pytest.mark.parametrize(("yaw_deg", "noted"), [(-0.99, True), (0.2, True), (0.02, False), (None, False)])
@pytest.mark.parametrize("estimator", ["vo", "joint"])
def test_the_table_notes_an_estimated_camera_mounting(capsys, estimator, yaw_deg, noted):
    found = {}
    if yaw_deg is not None:
        found = {"mounting_rotation_change_deg": 1.03, "mounting_yaw_change_deg": yaw_deg}
    quiet = {"mounting_rotation_change_deg": 0.03, "mounting_yaw_change_deg": 0.01}
    diagnostics = {"joint": quiet, "vo": quiet, "imu+gps-tc": {"n_blocks": 40}} | {estimator: found}
    metrics = {"drive": SCORED_DRIVE, "methods": {}, "diagnostics": diagnostics}
    _print_table(metrics)
    out = " ".join(capsys.readouterr().out.split())  # the console wraps long lines
    assert ("note: " in out) is noted
    assert (f"note: {estimator} estimated the camera mounting" in out) is noted
    if noted:
        assert f"{yaw_deg:+.2f} deg about body z from T_body_camera (1.03 deg in all" in out


def test_the_table_counts_the_signals_the_c_n0_template_left_out(capsys):
    """The demo drive's figures with [tc] nlos_cn0_deficit_db = 6."""
    tc_cn0 = {"deficit_db": 6.0, "in_force_s": 30.0, "n_signals_excluded": 1042, "n_signals": 6476}
    _print_table({"drive": SCORED_DRIVE, "methods": {}, "tc_cn0": tc_cn0})
    out = " ".join(capsys.readouterr().out.split())
    assert "note: the TC heading left out 1042 of 6476 signals (16 %) as likely reflected, from 30 s" in out
    _print_table({"drive": SCORED_DRIVE, "methods": {}})
    assert "note:" not in capsys.readouterr().out


def test_the_table_notes_the_dead_reckoned_receiver_track(capsys):
    """The demo drive's figures with receiver_track = "dead-reckoning", and a first pass that failed."""
    shift = {"shift_enu_m": [4.017, -0.901, -1.919], "n_pseudoranges": 6474, "n_inliers": 5066}
    track = {"source": "dead-reckoning", "n_fixes": 1364, "n_fixes_used": 682, "change_median_m": 33.26}
    track |= {"change_max_m": 200.46, "pseudorange_shift": shift}
    _print_table({"drive": SCORED_DRIVE, "methods": {}, "receiver_track": track})
    out = " ".join(capsys.readouterr().out.split())
    assert (
        "moved onto 682 of 1364 single-point fixes, then shifted 4.5 m by the pseudoranges (5066 of 6474 "
        "consistent with it): 33.3 m from the fixes' track at the median, 200 m at most" in out
    )
    long = {"long_pseudoranges": {"n_dopplers_excluded": 1560, "n_dopplers": 10751}}  # camera-less seed 1
    _print_table({"drive": SCORED_DRIVE, "methods": {}, "receiver_track": track | long})
    out = " ".join(capsys.readouterr().out.split())
    assert "note: 1560 of 10751 Dopplers left out of the TC heading and the joint graph" in out
    unjudged = {"long_pseudoranges": {"reason": "no pseudorange shift to judge them by"}}
    _print_table({"drive": SCORED_DRIVE, "methods": {}, "receiver_track": track | unjudged})
    out = " ".join(capsys.readouterr().out.split())
    assert "note: no Doppler was left out by its pseudorange: no pseudorange shift to judge them by" in out
    no_shift = track | {"pseudorange_shift": {"reason": "no window of the drive has a pseudorange geometry"}}
    _print_table({"drive": SCORED_DRIVE, "methods": {}, "receiver_track": no_shift})
    out = " ".join(capsys.readouterr().out.split())
    assert "fixes, not shifted by the pseudoranges: no window of the drive has a pseudorange geometry:" in out
    failed = {"source": "fixes", "reason": "the first imu+gps-tc pass failed: no accepted absolute heading"}
    _print_table({"drive": SCORED_DRIVE, "methods": {}, "receiver_track": failed})
    out = " ".join(capsys.readouterr().out.split())
    assert "note: the receiver track through the fixes stands: the first imu+gps-tc pass failed" in out


def test_the_table_notes_a_calibration_without_references(capsys):
    """A 1 Hz receiver in the simulated canyon (seed 0) left the wheel-scale fit 6 conventional fixes,
    none of them with two more within the 1 s variation window."""
    reason = (
        "not calibrated: wheel-scale fit: no usable reference speed (76 invalid, 0 below 1.0 m/s, 6 varying)"
    )
    metrics = {
        "drive": {"name": "d"},
        "methods": {},
        "calibration": {"wheel_scale": reason, "gyro_bias_radps": -0.003},
    }
    _print_table(metrics)
    out = " ".join(capsys.readouterr().out.split())
    assert f"note: the staged wheel scale is {reason}; the staged methods use the CAN speed as it is" in out
    assert "gyro bias" not in out
    metrics["calibration"] = {"wheel_scale": 1.03, "gyro_bias_radps": -0.003}
    _print_table(metrics)
    assert "note:" not in capsys.readouterr().out
    # with [wheel_scale] refine_with_tc the TC windows give the scale even without the paper's fit
    refined = {"wheel_scale_tc": 1.0288, "wheel_scale_tc_windows": 1042, "wheel_scale_tc_in_force_s": 11.0}
    metrics["calibration"] = {"wheel_scale": reason, "gyro_bias_radps": -0.003} | refined
    _print_table(metrics)
    out = " ".join(capsys.readouterr().out.split())
    assert f"the staged wheel scale is {reason}; the staged methods use the scale the TC windows give" in out
    assert "refined by 1042 TC windows to 1.02880 (the paper's fit had no references)" in out


def test_the_table_notes_the_refined_wheel_scale(capsys):
    """Seed 8 with [wheel_scale] refine_with_tc (measured): 1188 windows, 1.03841 against the paper's
    1.03874; and a drive where too few windows were accepted says that the paper's fit stands."""
    cal = {"wheel_scale": 1.0387378, "wheel_scale_tc": 1.0384086, "wheel_scale_tc_windows": 1188}
    cal["wheel_scale_tc_in_force_s"] = 11.0
    _print_table({"drive": SCORED_DRIVE, "methods": {}, "calibration": cal})
    out = " ".join(capsys.readouterr().out.split())
    assert (
        "note: the staged wheel scale is refined by 1188 TC windows to 1.03841 (the paper's fit 1.03874, "
        "-0.032 %), in force from 11.0 s ([wheel_scale] refine_with_tc)"
    ) in out
    cal["wheel_scale_tc_passes"] = 3
    _print_table({"drive": SCORED_DRIVE, "methods": {}, "calibration": cal})
    assert "refined by 1188 TC windows (the last of 3 passes) to 1.03841" in " ".join(
        capsys.readouterr().out.split()
    )
    cal |= {"wheel_scale_tc": None, "wheel_scale_tc_windows": 12, "wheel_scale_tc_in_force_s": None}
    _print_table({"drive": SCORED_DRIVE, "methods": {}, "calibration": cal})
    out = " ".join(capsys.readouterr().out.split())
    assert "refine_with_tc found 12 accepted TC windows, fewer than tc_min_windows: the staged wheel" in out
    _print_table({"drive": SCORED_DRIVE, "methods": {}, "calibration": {"wheel_scale": 1.03}})
    assert "note:" not in capsys.readouterr().out


@pytest.mark.parametrize(("late", "noted"), [(750, True), (374, False), (19, False)])
def test_the_table_notes_a_calibration_locked_out_by_its_history(capsys, late, noted):
    """Nagoya (19 minutes): the gyro-bias fit turned away 750 of its last 750 candidate headings."""
    candidates = 750 if late > 100 else 30
    cal = {
        "gyro_bias_radps": -0.006,
        "gyro_bias_late_rejected": late,
        "gyro_bias_late_candidates": candidates,
    }
    _print_table({"drive": {"name": "d"}, "methods": {}, "calibration": cal})
    out = " ".join(capsys.readouterr().out.split())
    expected = (
        f"note: the staged gyro-bias fit turned away {late} of the last {candidates} Doppler references as "
        "off its growing-history fit: what it calibrates has probably drifted since, and the fit reports the "
        "old value ([gyro_bias] bias_walk_radps = 1.75e-5 in a --config file tracks it; README, long drives)"
    )
    assert (expected in out) is noted and ("note:" in out) is noted


@pytest.mark.parametrize(
    ("timing", "expected"),
    [
        ({"applied_offset_s": 0.0, "significant": False}, None),
        (
            {
                "applied_offset_s": 0.0,
                "significant": True,
                "estimated_offset_s": 0.0493,
                "estimated_sigma_s": 0.0006,
                "lever_x_equivalent_m": 0.412,
                "turns": [{}, {}, {}],
            },
            "note: the CAN stamps run +49 +- 1 ms late against the Doppler headings in 3 turns; correct "
            "can.csv's times, or set can_time_offset = 'estimate' (or the offset in s) in a --config file. "
            "The same would come from the antenna about +0.41 m further ahead than dataset.toml's lever "
            "arm says",
        ),
        ({"applied_offset_s": 0.0493, "significant": True}, "note: the CAN stamps were moved -49 ms"),
    ],
)
def test_the_table_notes_the_can_timing(capsys, timing, expected):
    _print_table({"drive": {"name": "d"}, "methods": {}, "can_timing": timing})
    out = " ".join(capsys.readouterr().out.split())
    assert ("note:" in out) is (expected is not None)
    if expected:
        assert expected in out


@pytest.mark.parametrize(
    ("lag_s", "best", "stamped", "applied", "expected"),
    [
        (0.0, 0.11, 0.11, 0.0, None),
        (0.04, 0.11, 0.18, 0.0, None),  # under 50 ms
        (0.25, 0.30, 0.40, 0.0, None),  # barely better than as stamped
        (None, None, None, 0.0, None),  # nothing to compare
        (
            -0.25,
            0.11,
            0.95,
            0.0,
            "note: the camera's frames match the gyro best -250 ms from their stamps (mean mismatch 0.11 "
            "against 0.95 deg/s as stamped); correct camera/frames.csv's times, or give camera_time_offset",
        ),
        (0.0, 0.11, 0.11, -18.0, "note: the frame stamps were moved +18.000 s (camera_time_offset)"),
        (
            0.0,
            0.11,
            0.11,
            0.054,
            "note: the frame stamps were moved -0.054 s (camera_time_offset, estimated from the images' "
            "turns); 1 frame(s) it moved past the CAN log's ends left out",
        ),
    ],
)
def test_the_table_notes_the_camera_clock(capsys, lag_s, best, stamped, applied, expected):
    clock = {"lag_s": lag_s, "mismatch_degps": best, "mismatch_as_stamped_degps": stamped}
    clock |= {"applied_offset_s": applied, "n_frames_left_out": 0, "estimate": None}
    if applied == 0.054:
        clock |= {"n_frames_left_out": 1, "estimate": {"lag_s": 0.054}}
    _print_table({"drive": {"name": "d"}, "methods": {}, "camera_clock": clock})
    out = " ".join(capsys.readouterr().out.split())
    assert ("note:" in out) is (expected is not None)
    if expected:
        assert expected in out


def test_the_table_notes_gaps_in_the_can_log(capsys):
    gaps = {"threshold_s": 0.1, "count": 2, "total_s": 3.5, "longest_s": 3.01, "longest_start_t_s": 1000.25}
    _print_table({"drive": {"name": "d"}, "methods": {}, "can_gaps": gaps})
    out = " ".join(capsys.readouterr().out.split())
    assert (
        "note: can.csv has 2 gap(s) longer than 0.10 s (3.50 s in all, the longest 3.01 s from t = 1000.25)"
        in out
    )
    _print_table({"drive": {"name": "d"}, "methods": {}, "can_gaps": {**gaps, "count": 0}})
    assert "note:" not in capsys.readouterr().out


def test_run_on_a_drive_without_camera_or_reference(tmp_path):
    """The default ('all') on a camera-less drive runs the methods that need no images and says, under
    the table, which it did not run and why; without reference.csv the methods are listed unscored."""
    drive = tmp_path / "drive"
    res = dr_fg(
        "simulate", "--out", str(drive), "--seed", "4", "--length-m", "150", "--no-camera", tmp_path=tmp_path
    )
    assert res.returncode == 0, res.stderr
    res = dr_fg("run", str(drive), "--out", str(tmp_path / "results"), tmp_path=tmp_path)
    assert res.returncode == 0, res.stderr
    rows = [line.split("│")[1].strip() for line in res.stdout.splitlines() if line.count("│") == 5]
    assert rows == ["imu+gps-tc", "joint", "joint-batch"]
    out = " ".join(res.stdout.split())
    assert "note: not run: vo, vo+gps, vo+gps-tc (the drive has no camera images)" in out
    assert "note: not run: joint-novo (without camera images it is joint)" in out

    # without reference.csv the methods are still listed, unscored, and the table says why
    (drive / "reference.csv").unlink()
    res = dr_fg("run", str(drive), "--method", "imu+gps-tc", "--out", str(tmp_path / "r2"), tmp_path=tmp_path)
    assert res.returncode == 0, res.stderr
    rows = [line.split("│")[1:3] for line in res.stdout.splitlines() if line.count("│") == 5]
    assert [(a.strip(), b.strip()) for a, b in rows] == [("imu+gps-tc", "no reference")]
    assert "note: the drive has no reference.csv: the trajectories are written, not scored" in " ".join(
        res.stdout.split()
    )
