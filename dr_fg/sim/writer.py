"""Write a simulated drive as a ``dr-fg/1`` folder (shared/DATASET.md), plus its ``truth/`` subfolder.

The folder is assembled under a temporary name beside the target and renamed into place at the end, so
a reader never sees half a drive. Every file is a pure function of the simulation: no time stamps of
its own (the TOML, JSON, CSV, PNG and NPZ writers here are deterministic).

Camera frames are rendered by :class:`dr_fg.sim.render.Renderer`, in worker processes when asked;
each frame depends only on its index, so the images do not depend on the number of processes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import multiprocessing
import os
import shutil
import tempfile
import zipfile
from datetime import UTC, datetime, timedelta
from importlib import resources
from pathlib import Path

import cv2
import numpy as np

from dr_fg.constants import C_MPS
from dr_fg.errors import ConfigError
from dr_fg.frames import enu_to_lla, wrap_angle
from dr_fg.io.results import write_json, write_toml
from dr_fg.io.rinex_write import write_nav, write_obs
from dr_fg.sim.camera import as_calibrated
from dr_fg.sim.drive import CameraTrack, SimulatedDrive
from dr_fg.sim.raytrace import PATH_BLOCKED, PATH_LOS, PATH_NLOS
from dr_fg.sim.render import Renderer
from dr_fg.sim.world import World

FORMAT = "dr-fg/1"
PNG_COMPRESSION = 1
"""zlib level of the PNG frames (a fast level: the textured images compress little anyway)."""
_MIN_FRAMES_PER_PROCESS = 16
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


def _write_csv(path: Path, header: str, columns: list[np.ndarray], formats: list[str]) -> None:
    """A CSV file from numeric columns with one printf format each."""
    buf = io.StringIO()
    np.savetxt(buf, np.column_stack(columns), fmt=formats, delimiter=",", header=header, comments="")
    path.write_text(buf.getvalue())


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Uncompressed ``.npz`` readable by :func:`numpy.load`, byte-identical for identical arrays (fixed zip
    dates, sorted entries), which :func:`numpy.savez` does not guarantee."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED) as zf:
        for name in sorted(arrays):
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.ascontiguousarray(arrays[name]), allow_pickle=False)
            zf.writestr(zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_DATE), buf.getvalue())


def _dataset_toml(sim: SimulatedDrive) -> dict:
    sc = sim.scenario
    doc = {
        "format": FORMAT,
        "name": sc.drive_name,
        "origin": {
            "lat_deg": sim.origin.lat_deg,
            "lon_deg": sim.origin.lon_deg,
            "height_m": sim.origin.height_m,
        },
        "gnss": {"antenna_lever_arm_m": [float(v) for v in sc.gnss.antenna_lever_arm_m]},
    }
    if sim.camera is not None:
        c = as_calibrated(sc.camera, sim.camera.calibration)
        doc["camera"] = {
            "model": "pinhole-radtan",
            "width": int(c.width),
            "height": int(c.height),
            "fx": float(c.fx),
            "fy": float(c.fy),
            "cx": float(c.cx),
            "cy": float(c.cy),
            "distortion": [float(v) for v in c.distortion],
            "T_body_camera": [[float(v) for v in row] for row in c.T_body_camera],
        }
    return doc


def _write_reference(path: Path, sim: SimulatedDrive) -> None:
    m = sim.motion
    lat, lon, h = enu_to_lla(m.p_enu_m, sim.origin)
    yaw_deg = np.degrees(wrap_angle(m.yaw_rad))
    _write_csv(
        path,
        "t,lat_deg,lon_deg,height_m,roll_deg,pitch_deg,yaw_deg,ve_mps,vn_mps,vu_mps",
        [
            sim.t0_gps_s + m.t_s,
            lat,
            lon,
            h,
            np.degrees(m.roll_rad),
            np.degrees(m.pitch_rad),
            yaw_deg,
            m.v_enu_mps[:, 0],
            m.v_enu_mps[:, 1],
            m.v_enu_mps[:, 2],
        ],
        ["%.3f", "%.10f", "%.10f", "%.4f", "%.6f", "%.6f", "%.6f", "%.5f", "%.5f", "%.5f"],
    )


# Rendering workers: one Renderer per process, built once by the pool initializer.
_WORKER: dict = {}


def _init_worker(world: World, track: CameraTrack, seed: int, folder: str) -> None:
    cv2.setNumThreads(1)
    c = track.calibration
    _WORKER.update(renderer=Renderer(world, c.K, c.width, c.height, seed), track=track, folder=Path(folder))


def _render_one(i: int) -> None:
    track = _WORKER["track"]
    img = _WORKER["renderer"].render(
        track.R_enu_camera[i], track.p_enu_camera_m[i], i, float(track.exposure_gain[i])
    )
    ok, png = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION])
    if not ok:
        raise RuntimeError(f"PNG encoding of frame {i} failed")
    (_WORKER["folder"] / frame_file(i)).write_bytes(png.tobytes())


def frame_file(i: int) -> str:
    """File name of frame ``i`` inside ``camera/``."""
    return f"{i:06d}.png"


def render_frames(folder: Path, world: World, track: CameraTrack, seed: int, processes: int) -> None:
    """Render and write every frame of ``track`` into ``folder`` as PNG."""
    n = track.t_gps_s.size
    procs = max(1, min(processes, os.cpu_count() or 1, n // _MIN_FRAMES_PER_PROCESS))
    if procs == 1:
        _init_worker(world, track, seed, str(folder))
        try:
            for i in range(n):
                _render_one(i)
        finally:
            _WORKER.clear()
        return
    # forkserver: workers start from a clean process (no inherited threads), not a copy of the caller.
    ctx = multiprocessing.get_context(
        "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
    )
    with ctx.Pool(procs, initializer=_init_worker, initargs=(world, track, seed, str(folder))) as pool:
        for _ in pool.imap_unordered(_render_one, range(n), chunksize=8):
            pass


def _truth_files(folder: Path, sim: SimulatedDrive) -> None:
    folder.mkdir()
    b = sim.world.buildings
    write_json(
        folder / "buildings.json",
        {
            "frame": "ENU of dataset.toml's origin, ground at u = 0; footprints counter-clockwise from above",
            "footprint_enu_m": b.footprint_enu_m,
            "height_m": b.height_m,
            "seed_id": b.seed_id,
            "road_centreline_enu_m": sim.world.road.centreline_enu_m,
            "road_width_m": sim.world.road.width_m,
        },
    )
    g = sim.gnss_truth
    write_npz(
        folder / "gnss_truth.npz",
        {
            "t_gps_s": g.t_gps_s,
            "prn": g.prn,
            "path_class": g.path_class,
            "tracked": g.tracked,
            "reflector": g.reflector,
            "excess_path_m": g.excess_path_m,
            "elevation_rad": g.elevation_rad,
            "azimuth_rad": g.azimuth_rad,
            "range_m": g.range_m,
            "range_rate_mps": g.range_rate_mps,
            "prr_mps": g.prr_mps,
            "doppler_outlier": g.doppler_outlier,
            "cn0_dbhz": g.cn0_dbhz,
            "clock_bias_s": g.clock_bias_s,
            "clock_drift": g.clock_drift,
            "clock_drift_slope": sim.clock.slope,
        },
    )
    ct = sim.can_truth
    write_npz(
        folder / "sensors.npz",
        {
            "t_gps_s": sim.can.t_s,
            "gyro_bias_radps": ct.gyro_bias_radps,
            "speed_mps": ct.speed_mps,
            "yaw_rate_radps": ct.yaw_rate_radps,
        },
    )
    bias = np.degrees(ct.gyro_bias_radps)
    camera = (
        {}
        if sim.camera is None
        else {
            "camera": {
                "rendered_fx_px": sim.camera.calibration.fx,
                "rendered_fy_px": sim.camera.calibration.fy,
                "focal_error": sim.scenario.camera.focal_error,
            }
        }
    )
    recorded = (
        {} if sim.recorded_point is None else {"recorded_point": dataclasses.asdict(sim.recorded_point)}
    )
    write_json(
        folder / "sensors.json",
        {
            **camera,
            **recorded,
            "wheel_scale": ct.wheel_scale,
            "gyro_scale_error": sim.scenario.can.gyro_scale_error,
            "can_latency_s": sim.scenario.can.latency_s,
            "gyro_bias_degps": {
                "start": bias[0],
                "end": bias[-1],
                "mean": bias.mean(),
                "min": bias.min(),
                "max": bias.max(),
            },
            "clock_drift_mps": {"start": C_MPS * g.clock_drift[0], "end": C_MPS * g.clock_drift[-1]},
            "gnss": gnss_statistics(sim),
        },
    )
    write_toml(folder / "scenario.toml", sim.scenario.as_dict())


def gnss_statistics(sim: SimulatedDrive) -> dict:
    """Per-drive GNSS figures: epochs, fraction of epochs with < 4 tracked LOS satellites, NLOS share of
    the measurements, mean satellites per epoch (LOS, NLOS), blocked share of traced paths."""
    g = sim.gnss_truth
    los = (g.path_class == PATH_LOS) & g.tracked
    nlos = (g.path_class == PATH_NLOS) & g.tracked
    traced = g.path_class > 0
    n_los = los.sum(axis=1)
    return {
        "epochs": int(g.t_gps_s.size),
        "fraction_epochs_lt4_los": float(np.mean(n_los < 4)),
        "fraction_epochs_ge6_tracked": float(np.mean(g.tracked.sum(axis=1) >= 6)),
        "nlos_fraction_of_measurements": float(nlos.sum() / max(int(g.tracked.sum()), 1)),
        "mean_los_per_epoch": float(n_los.mean()),
        "mean_nlos_per_epoch": float(nlos.sum(axis=1).mean()),
        "blocked_fraction_of_paths": float((g.path_class == PATH_BLOCKED).sum() / max(int(traced.sum()), 1)),
        "doppler_outliers": int(g.doppler_outlier.sum()),
    }


def _write_contents(folder: Path, sim: SimulatedDrive) -> None:
    write_toml(folder / "dataset.toml", _dataset_toml(sim))
    (folder / "gnss").mkdir()
    # The drive's own start as the files' date keeps same-seed drives byte-identical.
    created = datetime(1980, 1, 6, tzinfo=UTC) + timedelta(seconds=float(sim.t0_gps_s))
    write_obs(
        folder / "gnss" / "obs.rnx",
        sim.gnss,
        marker_name=sim.scenario.drive_name,
        moving=True,
        created=created,
    )
    write_nav(folder / "gnss" / "nav.rnx", sim.ephemerides, created=created)
    can = sim.can
    _write_csv(
        folder / "can.csv",
        "t,wheel_speed_mps,yaw_rate_radps",
        [can.t_s, can.wheel_speed_mps, can.yaw_rate_radps],
        ["%.3f", "%.6f", "%.8f"],
    )
    _write_reference(folder / "reference.csv", sim)
    if sim.camera is not None:
        cam_dir = folder / "camera"
        cam_dir.mkdir()
        (cam_dir / "frames.csv").write_text(
            "t,file\n" + "".join(f"{t:.6f},{frame_file(i)}\n" for i, t in enumerate(sim.camera.t_gps_s))
        )
        render_frames(cam_dir, sim.world, sim.camera, sim.scenario.seed, sim.scenario.camera.processes)
    _truth_files(folder / "truth", sim)


def write_drive(out_dir: str | Path, sim: SimulatedDrive) -> Path:
    """Write ``sim`` as the drive folder ``out_dir`` (created; it must not exist or be empty).

    Returns
    -------
    Path
        The drive folder.

    Raises
    ------
    ConfigError
        ``out_dir`` exists and is not an empty folder.
    """
    out = Path(out_dir)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ConfigError(f"output folder {out} already exists and is not empty; choose a new one")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        _write_contents(tmp, sim)
        if out.exists():
            out.rmdir()
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


def publish_once(target: Path, make) -> Path:
    """``target`` if it already holds a drive, else ``make(tmp)`` into a temporary sibling renamed to
    ``target`` (if another process got there first, its drive is kept and ours discarded)."""
    if (target / "dataset.toml").is_file():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        make(tmp / "drive")
        try:
            (tmp / "drive").rename(target)
        except OSError:
            if not (target / "dataset.toml").is_file():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return target


def source_fingerprint() -> str:
    """Hash of the simulator's code and packaged data, and of the OpenCV and numpy versions: a cached
    drive is reused only while they match. The versions count because the frames depend on them: the
    demo drive rendered with opencv-python-headless 5.0.0.93 and 5.1.0.95 differs in 728 of 1,222
    frames (one grey level, a few pixels each), enough to move its ``vo`` from 0.062 to 0.107 m per 100 m."""
    h = hashlib.sha256()
    h.update(f"opencv {cv2.__version__} numpy {np.__version__}".encode())
    pkg = resources.files("dr_fg")
    for sub, pattern in (("sim", "*.py"), ("gnss", "*.py"), ("io", "*.py"), ("data", "*")):
        base = Path(str(pkg / sub))
        for p in sorted(base.glob(pattern)):
            h.update(p.name.encode())
            h.update(p.read_bytes())
    return h.hexdigest()
