"""A synthetic run written into a test's folder: a results folder as ``dr-fg run`` writes it, and the drive
it belongs to (with a simulator-style ``truth/``), built from known arrays so tests compare against them.

The estimates follow the drive's reference with a known heading drift per method: the yaw of method
``m`` is ``yaw_ref + HEADING_DRIFT_RADPS[m] * (t - t0)``, its position is the reference velocity rotated
by that drift and integrated; ``joint`` has no drift (it equals the reference). Every method has its own
pose rate, so pose counts differ.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from drive_factory import make_drive

from dr_fg.evaluate import availability, evaluate_trajectory, reference_trajectory
from dr_fg.frames import rot_zyx
from dr_fg.io import load_drive
from dr_fg.io.containers import CameraFrames, Drive, Reference
from dr_fg.io.results import write_json, write_toml, write_tum
from dr_fg.sim.raytrace import PATH_BLOCKED, PATH_LOS, PATH_NLOS
from dr_fg.trajectory import Trajectory

METHODS = ("vo", "vo+gps", "vo+gps-tc", "joint")
HEADING_DRIFT_RADPS = {
    "vo": np.radians(0.05),
    "vo+gps": np.radians(-0.03),
    "vo+gps-tc": np.radians(0.01),
    "joint": 0.0,
}
POSE_RATE_HZ = {"vo": 15.0, "vo+gps": 10.0, "vo+gps-tc": 5.0, "joint": 4.0}
PRNS = np.array([3, 7, 12, 19, 24, 31])
TRUTH_PRNS = np.array([31, 1, 24, 19, 12, 7, 3])  # a superset in another order: matched by PRN
GNSS_RATE_HZ = 5.0
TRACKS_PER_FRAME = 6
OUTLIER_TRACK = 0  # the track reported as an outlier in every frame
FOOTPRINTS_ENU_M = np.array(
    [
        [[10.0, 15.0], [40.0, 15.0], [40.0, 35.0], [10.0, 35.0]],
        [[60.0, -40.0], [90.0, -40.0], [90.0, -15.0], [60.0, -15.0]],
        [[-30.0, 20.0], [-10.0, 20.0], [-10.0, 50.0], [-30.0, 50.0]],
    ]
)
HEIGHTS_M = np.array([45.0, 80.0, 20.0])


@dataclass
class SyntheticRun:
    """What was written: the run folder, the drive (as the viz code receives it), and the arrays."""

    results_dir: Path
    drive: Drive
    methods: tuple[str, ...]
    trajectories: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]  # t_s, p_enu_m, R_enu_body
    gnss: dict[str, np.ndarray]
    truth_path_class: np.ndarray  # (E, S) in the results' PRN order
    states: dict[str, dict[str, np.ndarray]]
    tracks: dict[str, np.ndarray]
    metrics: dict


def curved_reference(
    t0_s: float, duration_s: float = 60.0, rate_hz: float = 20.0, speed_mps: float = 6.0
) -> Reference:
    """A level drive at constant speed: straight, a 90 deg left turn, straight (yaw from 20 deg)."""
    t = t0_s + np.arange(int(duration_s * rate_hz) + 1) / rate_hz
    tau = t - t0_s
    yaw = np.radians(20.0) + np.radians(90.0) * np.clip((tau - 20.0) / 15.0, 0.0, 1.0)
    v = speed_mps * np.column_stack([np.cos(yaw), np.sin(yaw)])
    p = np.vstack([[0.0, 0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) / rate_hz, axis=0)])
    zeros = np.zeros(t.size)
    return Reference(t_s=t, p_enu_m=np.column_stack([p, zeros]), roll_rad=zeros, pitch_rad=zeros, yaw_rad=yaw)


def drifted(ref: Reference, t_s: np.ndarray, drift_radps: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The reference at times ``t_s`` with a heading drift: yaw + drift (t - t0), velocity rotated by it."""
    yaw_ref = np.interp(t_s, ref.t_s, np.unwrap(ref.yaw_rad))
    p_ref = np.column_stack([np.interp(t_s, ref.t_s, ref.p_enu_m[:, k]) for k in range(3)])
    delta = drift_radps * (t_s - t_s[0])
    c, s = np.cos(delta[1:]), np.sin(delta[1:])
    step = np.diff(p_ref[:, :2], axis=0)
    rotated = np.column_stack([c * step[:, 0] - s * step[:, 1], s * step[:, 0] + c * step[:, 1]])
    en = p_ref[0, :2] + np.vstack([[0.0, 0.0], np.cumsum(rotated, axis=0)])
    p = np.column_stack([en, p_ref[:, 2]])
    return t_s, p, rot_zyx(yaw_ref + delta, np.zeros_like(delta), np.zeros_like(delta))


def _pose_times(ref: Reference, rate_hz: float) -> np.ndarray:
    return ref.t_s[0] + np.arange(int((ref.t_s[-1] - ref.t_s[0]) * rate_hz) + 1) / rate_hz


def synthetic_gnss(t0_s: float, t1_s: float, rng: np.random.Generator) -> tuple[dict, np.ndarray]:
    """gnss.npz arrays over [t0, t1] and the truth path classes (E, S) in the same PRN order."""
    t = t0_s + np.arange(int((t1_s - t0_s) * GNSS_RATE_HZ) + 1) / GNSS_RATE_HZ
    e, s = t.size, PRNS.size
    tau = (t - t0_s)[:, None]
    el = np.radians(np.linspace(15.0, 75.0, s))[None, :] + np.radians(0.01) * tau
    az = np.radians(np.linspace(0.0, 300.0, s))[None, :] + np.radians(0.02) * tau
    cls = rng.choice([PATH_LOS, PATH_NLOS, PATH_BLOCKED], size=(e, s), p=[0.6, 0.2, 0.2])
    cls[: e // 4, :] = PATH_LOS  # a stretch of open sky
    seen = cls != PATH_BLOCKED
    el, az = np.where(seen, el, np.nan), np.where(seen, az, np.nan)
    n_visible = seen.sum(axis=1)
    conv_excluded = seen & (cls == PATH_NLOS) & (rng.random((e, s)) < 0.5)
    conv_used = seen & ~conv_excluded
    conv_valid = conv_used.sum(axis=1) >= 4
    tc_excluded = seen & (cls == PATH_NLOS)
    tc_used = seen & ~tc_excluded
    tc_accepted = (tc_used.sum(axis=1) >= 3) & (rng.random(e) < 0.9)
    heading = np.radians(20.0) + 0.001 * (t - t0_s)
    arrays = {
        "t_gps_s": t,
        "prn": PRNS.copy(),
        "el_rad": el,
        "az_rad": az,
        "n_visible": n_visible,
        "conv_used": conv_used,
        "conv_excluded": conv_excluded,
        "conv_valid": conv_valid,
        "conv_heading_rad": np.where(conv_valid, heading, np.nan),
        "tc_accepted": tc_accepted,
        "tc_heading_rad": np.where(tc_accepted, heading, np.nan),
        "tc_sigma_rad": np.where(tc_accepted, np.radians(0.3), np.nan),
        "tc_reason": np.where(tc_accepted, 0, 8).astype(np.int8),  # 8: TcReason.UNRELIABLE
        "tc_speed_scale_error": np.where(tc_accepted, 0.001, np.nan),
        "tc_used": tc_used,
        "tc_excluded": tc_excluded,
        "rx_enu_m": np.column_stack([5.0 * (t - t0_s), np.full(e, 3.0), np.full(e, 1.5)]),
        "rx_source": np.ones(e, dtype=int),
    }
    return arrays, cls


def write_truth(drive_path: Path, gnss: dict, path_class: np.ndarray) -> None:
    """``truth/buildings.json`` and ``truth/gnss_truth.npz`` (columns in TRUTH_PRNS order), as the simulator
    writes them."""
    truth = drive_path / "truth"
    truth.mkdir(parents=True, exist_ok=True)
    write_json(
        truth / "buildings.json",
        {"footprint_enu_m": FOOTPRINTS_ENU_M, "height_m": HEIGHTS_M, "seed_id": np.arange(HEIGHTS_M.size)},
    )
    col = {int(p): k for k, p in enumerate(PRNS)}
    pc = np.zeros((gnss["t_gps_s"].size, TRUTH_PRNS.size), dtype=np.int8)
    for k, prn in enumerate(TRUTH_PRNS):
        if int(prn) in col:
            pc[:, k] = path_class[:, col[int(prn)]]
    np.savez(
        truth / "gnss_truth.npz",
        t_gps_s=gnss["t_gps_s"],
        prn=TRUTH_PRNS,
        path_class=pc,
        tracked=pc == PATH_LOS,
        elevation_rad=np.zeros(pc.shape),
    )


def write_frames(folder: Path, t_s: np.ndarray, drive: Drive) -> CameraFrames:
    """Camera frames at ``t_s``: smooth gray PNGs of the drive's calibrated size, brighter frame by frame."""
    folder.mkdir(parents=True, exist_ok=True)
    cal = drive.camera.calibration
    ramp = np.add.outer(np.arange(cal.height) * 2.0, np.arange(cal.width) * 3.0)
    files = []
    for i in range(t_s.size):
        files.append(folder / f"{i:06d}.png")
        assert cv2.imwrite(str(files[-1]), (ramp + 15.0 * i).astype(np.uint8))
    return CameraFrames(t_s=t_s, files=tuple(files), calibration=cal, source=folder / "frames.csv")


def synthetic_tracks(frame_t_s: np.ndarray) -> dict[str, np.ndarray]:
    """TRACKS_PER_FRAME features per frame, listed frame by frame but last frame first (order must not
    matter)."""
    n = frame_t_s.size
    frame_index = np.repeat(np.arange(n)[::-1], TRACKS_PER_FRAME)
    track_id = np.tile(np.arange(TRACKS_PER_FRAME), n)
    uv = np.column_stack([4.0 + 3.0 * track_id + 0.5 * frame_index, 5.0 + 2.0 * track_id])
    return {
        "frame_t_s": frame_t_s,
        "frame_index": frame_index,
        "track_id": track_id,
        "uv_px": uv,
        "inlier": track_id != OUTLIER_TRACK,
    }


def write_results(
    run_dir: Path,
    drive: Drive,
    *,
    methods: tuple[str, ...] = METHODS,
    seed: int = 0,
    with_gnss: bool = True,
    with_metrics: bool = True,
    with_truth: bool = True,
) -> SyntheticRun:
    """Write a results folder for ``drive`` into ``run_dir`` (the drive's reference gives the estimates)."""
    rng = np.random.default_rng(seed)
    ref = drive.reference
    run_dir.mkdir(parents=True, exist_ok=True)
    write_toml(
        run_dir / "run.toml",
        {"methods": list(methods), "drive": {"path": str(drive.path.resolve()), "name": drive.name}},
    )
    trajectories = {}
    for m in methods:
        trajectories[m] = drifted(ref, _pose_times(ref, POSE_RATE_HZ[m]), HEADING_DRIFT_RADPS[m])
        write_tum(run_dir / f"trajectory_{m}.tum", *trajectories[m])

    gnss, path_class = synthetic_gnss(ref.t_s[0], ref.t_s[-1], rng)
    if with_gnss:
        np.savez(run_dir / "gnss.npz", **gnss)
    if with_truth:
        write_truth(drive.path, gnss, path_class)

    states = {}
    for m in ("vo+gps-tc", "joint"):
        if m in methods:
            t = trajectories[m][0]
            s = {
                "wheel_scale": 1.02 - 0.01 * np.exp(-(t - t[0]) / 10.0),
                "gyro_bias_radps": np.full(t.size, np.radians(0.1)),
            }
            if m == "joint":
                s |= {
                    "clock_drift_mps": 50.0 + 0.1 * (t - t[0]),
                    "clock_drift_slope_mps2": np.full(t.size, 0.1),
                }
            states[m] = s
            np.savez(run_dir / f"states_{m}.npz", t_s=t, **s)

    tracks = synthetic_tracks(drive.camera.t_s) if drive.camera is not None else {}
    if tracks:
        np.savez(run_dir / "vo_tracks.npz", **tracks)

    ref_traj = reference_trajectory(ref)
    metrics = {
        "drive": {"name": drive.name, "path_length_m": ref.path_length_m},
        "methods": {m: evaluate_trajectory(Trajectory(*trajectories[m]), ref_traj) for m in methods},
        "availability": {
            "conventional": {
                str(k): v["fraction"] for k, v in availability(gnss["conv_valid"], gnss["n_visible"]).items()
            },
            "tc": {
                str(k): v["fraction"] for k, v in availability(gnss["tc_accepted"], gnss["n_visible"]).items()
            },
        },
    }
    if with_metrics:
        write_json(run_dir / "metrics.json", metrics)
    return SyntheticRun(run_dir, drive, methods, trajectories, gnss, path_class, states, tracks, metrics)


def long_drive(root: Path, n_frames: int = 7) -> Drive:
    """A drive for display tests: the tiny on-disk drive of ``drive_factory`` (so ``drive.path`` is a real
    folder), with a 60 s, 360 m curved reference and ``n_frames`` camera frames spread over it."""
    tiny = load_drive(make_drive(root / "drive").root)
    ref = curved_reference(tiny.gnss.t_gps_s[0])
    frames = write_frames(root / "frames", np.linspace(ref.t_s[0] + 1.0, ref.t_s[-1] - 1.0, n_frames), tiny)
    return dataclasses.replace(tiny, reference=ref, camera=frames)


def make_run(root: Path, **kwargs) -> SyntheticRun:
    """:func:`long_drive` plus its results folder ``root/results/run``."""
    return write_results(root / "results" / "run", long_drive(root), **kwargs)
