"""One simulated drive, end to end in memory: course, world, truth motion, GNSS, CAN and camera poses.

Each component draws from its own random stream (spawned from the scenario's seed), so switching the
camera off or changing the camera scale leaves the GNSS and CAN data unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from dr_fg.errors import DataError
from dr_fg.frames import R_ecef_enu, enu_to_ecef, lla_to_enu
from dr_fg.gnss.ephemeris import MAX_EPHEMERIS_AGE_S
from dr_fg.io.containers import CameraCalibration, CanLog, Ephemerides, GnssObservations, Origin
from dr_fg.io.rinex_nav import read_nav
from dr_fg.sim import camera as cam
from dr_fg.sim.can import CanTruth, simulate_can
from dr_fg.sim.clock import ClockTruth, simulate_clock
from dr_fg.sim.constellation import NOMINAL_DAY, RECORD_SPACING_S, day_start_gps_s, nominal_ephemerides
from dr_fg.sim.gnss import GnssTruth, simulate_gnss
from dr_fg.sim.motion import TRUTH_PERIOD_S, Motion, RecordedPoint, drive_route, follow_trajectory
from dr_fg.sim.route import random_route
from dr_fg.sim.scenarios import Scenario
from dr_fg.sim.trajectory import read_trajectory
from dr_fg.sim.world import Buildings, Road, World, facades, lay_buildings_along

NOMINAL_NAV = "gps_nominal.rnx"
"""Packaged RINEX navigation file of the nominal constellation on :data:`NOMINAL_DAY`."""
_CENTRELINE_STEP_M = 2.0
_STREAMS = ("route", "speed", "buildings", "clock", "gnss", "can", "camera")
_DAY_S = 86_400.0


@dataclass(frozen=True)
class CameraTrack:
    """Camera frames to render: calibration, GPS times, poses in the buildings' frame, exposure."""

    calibration: CameraCalibration
    t_gps_s: np.ndarray
    R_enu_camera: np.ndarray
    p_enu_camera_m: np.ndarray
    exposure_gain: np.ndarray


@dataclass(frozen=True)
class SimulatedDrive:
    """Everything a drive folder is written from."""

    scenario: Scenario
    origin: Origin
    t0_gps_s: float
    motion: Motion
    world: World
    ephemerides: Ephemerides
    gnss: GnssObservations
    gnss_truth: GnssTruth
    clock: ClockTruth
    can: CanLog
    can_truth: CanTruth
    camera: CameraTrack | None
    recorded_point: RecordedPoint | None


def nominal_nav_path() -> Path:
    """The packaged nominal navigation file (written by ``scripts/make_nominal_nav.py``)."""
    return Path(str(resources.files("dr_fg") / "data" / NOMINAL_NAV))


def _centreline(p_m: np.ndarray) -> np.ndarray:
    """Vertices at least :data:`_CENTRELINE_STEP_M` apart along a dense path (M, 2)."""
    seg = np.linalg.norm(np.diff(p_m, axis=0), axis=1)
    travelled = np.concatenate([[0.0], np.cumsum(seg)])
    marks = np.floor(travelled / _CENTRELINE_STEP_M)
    keep = np.flatnonzero(np.concatenate([[True], np.diff(marks) > 0]))
    if keep[-1] != p_m.shape[0] - 1 and travelled[-1] > travelled[keep[-1]]:
        keep = np.append(keep, p_m.shape[0] - 1)
    return p_m[keep]


def _course(
    sc: Scenario, rngs: dict
) -> tuple[Origin, Motion, np.ndarray, np.ndarray, float | None, RecordedPoint | None]:
    """(origin, motion, centreline (M, 2), street width (M,), recorded start GPS time or None, where the
    recorded poses sat on the car or None)."""
    if sc.trajectory is None:
        route = random_route(sc.route, rngs["route"])
        motion = drive_route(route, sc.speed, rngs["speed"])
        _, line, width = route.centreline(_CENTRELINE_STEP_M)
        return Origin(*sc.origin), motion, line, width, None, None
    traj = read_trajectory(sc.trajectory)
    origin = Origin(float(traj.lat_deg[0]), float(traj.lon_deg[0]), float(traj.height_m[0]))
    p = lla_to_enu(traj.lat_deg, traj.lon_deg, traj.height_m, origin)
    n = traj.t_gps_s.size
    if sc.trajectory_length_m is not None:
        travelled = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1))])
        n = max(int(np.searchsorted(travelled, sc.trajectory_length_m, side="right")), 4)
    motion, point = follow_trajectory(
        traj.t_gps_s[:n], p[:n], traj.yaw_rad[:n], traj.pitch_rad[:n], traj.roll_rad[:n]
    )
    line = _centreline(motion.p_enu_m[:, :2])
    if line.shape[0] < 2:
        raise DataError("the trajectory does not move (no course to lay buildings along)", traj.source)
    width = np.full(line.shape[0], rngs["route"].uniform(*sc.route.street_width_range_m))
    return origin, motion, line, width, float(traj.t_gps_s[0]), point


def _ephemerides(sc: Scenario, duration_s: float, recorded_t0: float | None) -> tuple[Ephemerides, float]:
    """(broadcast records to simulate with, GPS start time of the drive)."""
    if sc.nav is not None:
        eph = read_nav(sc.nav)
        toe = eph.toe_s[eph.health == 0]
        if toe.size == 0:
            raise DataError("no healthy GPS ephemeris in the navigation file", sc.nav)
        lo, hi = toe.min() - 0.5 * RECORD_SPACING_S, toe.max() + 0.5 * RECORD_SPACING_S
        t0 = recorded_t0 if recorded_t0 is not None else np.floor(0.5 * (lo + hi - duration_s) / 60.0) * 60.0
        if t0 < lo or t0 + duration_s > hi:
            raise DataError(
                f"the navigation file covers GPS {lo:.0f}-{hi:.0f} s, not the drive's "
                f"{t0:.0f}-{t0 + duration_s:.0f} s",
                sc.nav,
            )
        return eph, float(t0)
    if recorded_t0 is None:
        t0 = day_start_gps_s(*NOMINAL_DAY) + sc.start_of_day_s
        return read_nav(nominal_nav_path()), float(t0)
    # A recorded trajectory keeps its own time: the nominal constellation of its day.
    first = np.floor(recorded_t0 / RECORD_SPACING_S) * RECORD_SPACING_S - RECORD_SPACING_S
    n = int(np.ceil((recorded_t0 + duration_s + RECORD_SPACING_S - first) / RECORD_SPACING_S)) + 1
    anchor = np.floor(recorded_t0 / _DAY_S) * _DAY_S
    return nominal_ephemerides(float(anchor), float(first), n), float(recorded_t0)


def _records_near(eph: Ephemerides, t0: float, t1: float) -> Ephemerides:
    """The records a receiver may use between t0 and t1 (those within the ephemeris age limit)."""
    keep = (eph.toe_s >= t0 - MAX_EPHEMERIS_AGE_S) & (eph.toe_s <= t1 + MAX_EPHEMERIS_AGE_S)
    fields = {k: (v[keep] if isinstance(v, np.ndarray) else v) for k, v in vars(eph).items()}
    return Ephemerides(**fields)


def generate(sc: Scenario) -> SimulatedDrive:
    """Simulate the drive of scenario ``sc`` in memory.

    Raises
    ------
    ConfigError, DataError
        Bad parameters, unreadable or unsuitable input files.
    """
    rngs = {
        name: np.random.default_rng(s)
        for name, s in zip(_STREAMS, np.random.SeedSequence(sc.seed).spawn(len(_STREAMS)), strict=True)
    }
    origin, motion, line, width, recorded_t0, recorded_point = _course(sc, rngs)
    if sc.buildings is None:
        buildings = Buildings(np.empty((0, 4, 2)), np.empty(0), np.empty(0, dtype=np.int64))
    else:
        b = sc.buildings
        buildings = lay_buildings_along(
            line,
            street_width_m=width,
            height_range_m=b.height_range_m,
            block_length_range_m=b.block_length_range_m,
            depth_range_m=b.depth_range_m,
            gap_range_m=b.gap_range_m,
            rng=rngs["buildings"],
            sidewalk_m=b.sidewalk_m,
        )
    world = World(buildings=buildings, road=Road(line, width))
    eph, t0 = _ephemerides(sc, motion.duration_s, recorded_t0)

    # Antenna at the GNSS epochs: position and velocity (the lever arm turns with the body).
    g = sc.gnss
    t_rel = np.arange(int(np.floor(motion.duration_s / g.period_s + 1e-9)) + 1) * g.period_s
    lever_enu = motion.R_enu_body @ np.asarray(g.antenna_lever_arm_m)
    lever_rate = np.gradient(lever_enu, TRUTH_PERIOD_S, axis=0)
    at = motion.interpolate(t_rel)
    lever_e = np.column_stack([np.interp(t_rel, motion.t_s, lever_enu[:, k]) for k in range(3)])
    lever_rate_e = np.column_stack([np.interp(t_rel, motion.t_s, lever_rate[:, k]) for k in range(3)])
    ant_enu = at["p_enu_m"] + lever_e
    ant_world = ant_enu - at["p_enu_m"] * np.array([0.0, 0.0, 1.0])
    R = R_ecef_enu(origin.lat_deg, origin.lon_deg)
    clock = simulate_clock(t_rel, sc.clock, rngs["clock"])
    obs, gnss_truth = simulate_gnss(
        t0 + t_rel,
        enu_to_ecef(ant_enu, origin),
        (at["v_enu_mps"] + lever_rate_e) @ R.T,
        ant_world,
        R,
        eph,
        facades(buildings) if len(buildings) else None,
        clock,
        g,
        rngs["gnss"],
    )
    can_log, can_truth = simulate_can(t0, motion, sc.can, rngs["can"])

    track = None
    if sc.camera_enabled:
        calib = cam.calibration(sc.camera, sc.camera_scale)
        # Frames stop at the last CAN sample (less the CSV's 1 ms rounding): every frame has wheel odometry.
        t_f = cam.frame_times(can_log.t_s[-1] - t0 - 1e-3, sc.camera)
        R_cam, p_cam = cam.camera_poses(motion, t_f, calib.T_body_camera)
        track = CameraTrack(
            calibration=calib,
            t_gps_s=t0 + t_f,
            R_enu_camera=R_cam,
            p_enu_camera_m=p_cam,
            exposure_gain=cam.exposure_gains(t_f.size, sc.camera, rngs["camera"]),
        )
    return SimulatedDrive(
        scenario=sc,
        origin=origin,
        t0_gps_s=t0,
        motion=motion,
        world=world,
        ephemerides=_records_near(eph, t0, t0 + motion.duration_s),
        gnss=obs,
        gnss_truth=gnss_truth,
        clock=clock,
        can=can_log,
        can_truth=can_truth,
        camera=track,
        recorded_point=recorded_point,
    )
