"""Named simulation scenarios and the resolved parameter set of one simulation.

- ``shinjuku``: a ~500 m course of streets 12-30 m wide between buildings 20-150 m tall, with turns,
  stops at lights and speeds up to 50 km/h (the high-rise canyon of the paper's evaluation course).
- ``open-sky``: the same kind of course with no buildings (a control).

Either can instead follow a recorded trajectory, with buildings of the scenario laid along it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

from dr_fg.errors import ConfigError
from dr_fg.sim.camera import CameraParams
from dr_fg.sim.can import CanParams
from dr_fg.sim.clock import ClockParams
from dr_fg.sim.gnss import GnssParams
from dr_fg.sim.motion import SpeedParams
from dr_fg.sim.route import RouteParams

SHINJUKU_ORIGIN = (35.6909, 139.6995, 40.0)
"""Default origin (lat deg, lon deg, ellipsoidal height m): Nishi-Shinjuku, Tokyo."""

NOMINAL_START_OF_DAY_S = 2.0 * 3600.0 + 600.0
"""Start of a drive on the nominal constellation day, seconds after 00:00 GPST."""


@dataclass(frozen=True)
class BuildingParams:
    """Buildings laid along the route (m; see :func:`dr_fg.sim.world.lay_buildings_along`)."""

    height_range_m: tuple[float, float] = (20.0, 150.0)
    block_length_range_m: tuple[float, float] = (20.0, 60.0)
    depth_range_m: tuple[float, float] = (15.0, 40.0)
    gap_range_m: tuple[float, float] = (2.0, 10.0)
    sidewalk_m: float = 3.0


@dataclass(frozen=True)
class Scenario:
    """Every parameter of one simulation (written to ``truth/scenario.toml``).

    ``buildings`` is None for open sky; ``trajectory`` and ``nav`` are file paths or None (generated
    course, packaged nominal constellation); ``trajectory_length_m`` crops a trajectory (None: all of it).
    """

    name: str
    seed: int
    origin: tuple[float, float, float] = SHINJUKU_ORIGIN
    route: RouteParams = field(default_factory=RouteParams)
    speed: SpeedParams = field(default_factory=SpeedParams)
    buildings: BuildingParams | None = field(default_factory=BuildingParams)
    gnss: GnssParams = field(default_factory=GnssParams)
    clock: ClockParams = field(default_factory=ClockParams)
    can: CanParams = field(default_factory=CanParams)
    camera: CameraParams = field(default_factory=CameraParams)
    camera_enabled: bool = True
    camera_scale: float = 1.0
    trajectory: str | None = None
    trajectory_length_m: float | None = None
    nav: str | None = None
    start_of_day_s: float = NOMINAL_START_OF_DAY_S

    @property
    def drive_name(self) -> str:
        where = "trajectory" if self.trajectory else f"{self.route.length_m:g}m"
        return f"{self.name}-sim-{where}-seed{self.seed}"

    def as_dict(self) -> dict:
        """Plain nested dict of every parameter (None entries dropped by the TOML writer)."""
        return dataclasses.asdict(self)


SCENARIOS = ("shinjuku", "open-sky")


def scenario(
    name: str,
    *,
    seed: int = 0,
    length_m: float | None = None,
    camera_scale: float = 1.0,
    trajectory: str | Path | None = None,
    nav: str | Path | None = None,
    camera: bool = True,
    camera_focal_error: float = 0.0,
    gyro_scale_error: float = 0.0,
    antenna_lever_arm_m: tuple[float, float, float] | None = None,
    can_latency_s: float = 0.0,
    gnss_rate_hz: float = 20.0,
) -> Scenario:
    """The resolved parameters of a named scenario.

    Parameters
    ----------
    name
        One of :data:`SCENARIOS`.
    seed
        Seed of every random draw (route, traffic, buildings, clock, noise, textures).
    length_m
        Course length, m (default 500); with a trajectory, only its first ``length_m`` metres are driven.
    camera_scale
        Image size relative to 1280 x 960.
    trajectory
        A ``reference.csv``-style or POS-export trajectory file to follow instead of a generated course
        (its GPS times are kept).
    nav
        Broadcast navigation file to use instead of the nominal constellation.
    camera
        Whether to render camera frames (False: GNSS, CAN and reference only).
    camera_focal_error
        Calibration error of the focal length written to ``dataset.toml`` (fraction; |e| < 0.1): it gets
        (1 + e) times the focal length the frames are rendered with (the truth keeps the rendered one).
    gyro_scale_error
        Scale-factor error of the CAN yaw rate (fraction; |e| < 0.1): it reports (1 + e) times the true
        rate.
    antenna_lever_arm_m
        The GNSS antenna's position in the body frame (x forward from the rear axle, y left, z up), m,
        each within 10 m (default: 1.5 m above the rear-axle centre).
    can_latency_s
        How late the CAN stamps run against GPS time, s (|latency| < 1 s): a bus or logger delay that
        the data format asks users to remove, and that ``dr-fg run`` estimates.
    gnss_rate_hz
        GNSS observation rate, Hz (0.2-50; the paper's receiver gave 20).

    Raises
    ------
    ConfigError
        Unknown scenario, or a parameter out of range.
    """
    if name not in SCENARIOS:
        raise ConfigError(f"unknown scenario {name!r}; choose one of {', '.join(SCENARIOS)}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
    route = RouteParams() if length_m is None else RouteParams(length_m=float(length_m))
    route.check()
    if not (isinstance(camera_scale, int | float) and 0 < camera_scale <= 4):
        raise ConfigError(f"camera_scale must be in (0, 4], got {camera_scale!r}")
    if not (isinstance(camera_focal_error, int | float) and abs(camera_focal_error) < 0.1):
        raise ConfigError(f"camera_focal_error must be a fraction in (-0.1, 0.1), got {camera_focal_error!r}")
    if not (isinstance(gyro_scale_error, int | float) and abs(gyro_scale_error) < 0.1):
        raise ConfigError(f"gyro_scale_error must be a fraction in (-0.1, 0.1), got {gyro_scale_error!r}")
    if not (isinstance(can_latency_s, int | float) and abs(can_latency_s) < 1.0):
        raise ConfigError(f"can_latency_s must be in (-1, 1) s, got {can_latency_s!r}")
    if not (isinstance(gnss_rate_hz, int | float) and 0.2 <= gnss_rate_hz <= 50.0):
        raise ConfigError(f"gnss_rate_hz must be in [0.2, 50] Hz, got {gnss_rate_hz!r}")
    gnss = GnssParams()
    if gnss_rate_hz != 20.0:
        gnss = dataclasses.replace(gnss, period_s=1.0 / float(gnss_rate_hz))
    if antenna_lever_arm_m is not None:
        try:
            lever = tuple(float(v) for v in antenna_lever_arm_m)
        except (TypeError, ValueError):
            lever = ()
        if len(lever) != 3 or not all(math.isfinite(v) and abs(v) <= 10.0 for v in lever):
            raise ConfigError(f"antenna lever arm must be 3 numbers within 10 m, got {antenna_lever_arm_m!r}")
        gnss = dataclasses.replace(gnss, antenna_lever_arm_m=lever)
    for what, p in (("trajectory", trajectory), ("nav", nav)):
        if p is not None and not Path(p).is_file():
            raise ConfigError(f"{what} file {p} does not exist")
    return Scenario(
        name=name,
        seed=seed,
        route=route,
        buildings=None if name == "open-sky" else BuildingParams(),
        gnss=gnss,
        camera=CameraParams(focal_error=float(camera_focal_error)),
        can=CanParams(gyro_scale_error=float(gyro_scale_error), latency_s=float(can_latency_s)),
        camera_enabled=bool(camera),
        camera_scale=float(camera_scale),
        trajectory=None if trajectory is None else str(Path(trajectory).resolve()),
        trajectory_length_m=None if trajectory is None or length_m is None else float(length_m),
        nav=None if nav is None else str(Path(nav).resolve()),
    )
