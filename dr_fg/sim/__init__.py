"""Urban-canyon drive simulator writing the ``dr-fg/1`` dataset format.

:func:`simulate` generates one drive of a named scenario (see :mod:`dr_fg.sim.scenarios`);
:func:`demo_drive` returns the cached demo drive, generating it on first use.
"""

from __future__ import annotations

from pathlib import Path

from dr_fg.io.cache import cache_dir

DEMO_SCENARIO = "shinjuku"
DEMO_SEED = 0
DEMO_CAMERA_SCALE = 0.5


def simulate(
    scenario: str,
    out_dir: str | Path,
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
) -> Path:
    """Simulate one drive and write it as a ``dr-fg/1`` folder.

    Parameters
    ----------
    scenario
        ``"shinjuku"`` (high-rise canyon) or ``"open-sky"`` (no buildings).
    out_dir
        The drive folder to create (it must not exist, or be empty).
    seed
        Seed of every random draw; the same seed gives byte-identical files.
    length_m
        Course length in m (default 500); with ``trajectory``, the length of it to drive.
    camera_scale
        Image size relative to 1280 x 960 (0.5 gives 640 x 480).
    trajectory
        A ``reference.csv``-style or POS-export trajectory file to drive along instead of a generated
        course (its GPS times are kept).
    nav
        A RINEX broadcast navigation file to use instead of the packaged nominal constellation.
    camera
        Render camera frames (False: GNSS, CAN and reference only).
    camera_focal_error
        Calibration error of the written focal length: ``dataset.toml`` gets (1 + e) times the focal
        length the frames were rendered with (the truth keeps the rendered one).
    gyro_scale_error
        Scale-factor error of the CAN yaw rate: it reports (1 + e) times the true rate (recorded in
        ``truth/sensors.json``).
    antenna_lever_arm_m
        The GNSS antenna in the body frame (x forward from the rear axle, y left, z up), m; written to
        ``dataset.toml`` (default: 1.5 m above the rear-axle centre).
    can_latency_s
        How late the CAN stamps run against GPS time, s (recorded in ``truth/sensors.json``).
    gnss_rate_hz
        GNSS observation rate, Hz.

    Returns
    -------
    Path
        The drive folder.

    Raises
    ------
    ConfigError, DataError
        Bad arguments or unusable input files (one-line messages).
    """
    from dr_fg.sim.drive import generate
    from dr_fg.sim.scenarios import scenario as make_scenario
    from dr_fg.sim.writer import write_drive

    sc = make_scenario(
        scenario,
        seed=seed,
        length_m=length_m,
        camera_scale=camera_scale,
        trajectory=trajectory,
        nav=nav,
        camera=camera,
        camera_focal_error=camera_focal_error,
        gyro_scale_error=gyro_scale_error,
        antenna_lever_arm_m=antenna_lever_arm_m,
        can_latency_s=can_latency_s,
        gnss_rate_hz=gnss_rate_hz,
    )
    return write_drive(out_dir, generate(sc))


def demo_drive() -> Path:
    """The demo drive (``shinjuku``, seed 0, 640 x 480 camera) in ``cache_dir()/drives``.

    Generated on the first call (written under a temporary name, then renamed), reused afterwards while
    the simulator's code and data are unchanged (the folder name carries their hash).
    """
    from dr_fg.sim.writer import publish_once, source_fingerprint

    name = f"{DEMO_SCENARIO}-{source_fingerprint()[:12]}"

    def make(out: Path) -> None:
        simulate(DEMO_SCENARIO, out, seed=DEMO_SEED, camera_scale=DEMO_CAMERA_SCALE)

    return publish_once(cache_dir() / "drives" / name, make)
