"""Loader of a ``dr-fg/1`` drive folder into a validated :class:`~dr_fg.io.containers.Drive`.

Cheap checks come first (folder, every required file, ``dataset.toml``, the CSV tables and their time
order, the image list) so a broken drive fails fast; the RINEX files are parsed last, then the assembled
drive is checked as a whole. Every fault is a one-line
:class:`~dr_fg.errors.DataError` naming the file and the row or epoch.
"""

from __future__ import annotations

from pathlib import Path, PurePosixPath

import numpy as np
import pymap3d

from dr_fg.checks import COMPASS_YAW_HINT, check_time, check_yaw_follows_course
from dr_fg.errors import DataError
from dr_fg.frames import lla_to_enu
from dr_fg.gnss.time import calendar
from dr_fg.io.config import DatasetConfig, read_dataset_toml
from dr_fg.io.containers import (
    CameraCalibration,
    CameraFrames,
    CanLog,
    Drive,
    Ephemerides,
    GnssObservations,
    Origin,
    Reference,
    freeze_arrays,
)
from dr_fg.io.images import require_files
from dr_fg.io.tables import FIRST_DATA_ROW, read_csv

OBS_NAMES = ("obs.rnx", "obs.rnx.gz", "obs.crx", "obs.crx.gz")
"""Accepted names of the observation file inside ``gnss/`` (RINEX, gzipped, Hatanaka-compressed)."""
NAV_NAMES = ("nav.rnx", "nav.rnx.gz")
"""Accepted names of the broadcast navigation file inside ``gnss/``."""
NAV_MAX_AGE_S = 4.0 * 3600.0
"""An observation epoch counts as covered when some GPS ephemeris has |t - toe| within this, s."""
REFERENCE_COLUMNS = ("t", "lat_deg", "lon_deg", "height_m", "roll_deg", "pitch_deg", "yaw_deg")
REFERENCE_VELOCITY = ("ve_mps", "vn_mps", "vu_mps")


def gps_iso(t_gps_s: float) -> str:
    """GPS seconds since 1980-01-06 as an ISO date in the GPS time scale (no leap seconds)."""
    y, mo, d, h, mi, s = (a.item() for a in calendar(t_gps_s, decimals=3))
    return f"{y:04d}-{mo:02d}-{d:02d}T{h:02d}:{mi:02d}:{s:06.3f} GPST"


def _one_of(folder: Path, names: tuple[str, ...]) -> Path:
    found = [folder / n for n in names if (folder / n).is_file()]
    if not found:
        raise DataError(f"required file is missing (one of: {', '.join(names)})", folder / names[0])
    if len(found) > 1:
        raise DataError(f"more than one of {', '.join(p.name for p in found)}; keep exactly one", folder)
    return found[0]


def _read_can(path: Path) -> CanLog:
    cols = read_csv(path, ("t", "wheel_speed_mps", "yaw_rate_radps"))
    return CanLog(
        t_s=cols["t"],
        wheel_speed_mps=cols["wheel_speed_mps"],
        yaw_rate_radps=cols["yaw_rate_radps"],
        source=path,
    )


def _read_frames(path: Path, calibration: CameraCalibration) -> CameraFrames:
    cols = read_csv(path, ("t",), text=("file",))
    files = []
    for i, name in enumerate(cols["file"]):
        rel = PurePosixPath(name)
        # Images live inside camera/; an absolute or escaping path would make the drive unmovable.
        if not name or rel.is_absolute() or ".." in rel.parts:
            raise DataError(f"file {name!r} must be a path relative to camera/", path, row=i + FIRST_DATA_ROW)
        files.append(path.parent / rel)
    frames = CameraFrames(t_s=cols["t"], files=tuple(files), calibration=calibration, source=path)
    require_files(frames.files, path, FIRST_DATA_ROW)
    return frames


def _read_reference_columns(path: Path) -> dict[str, np.ndarray]:
    cols = read_csv(path, REFERENCE_COLUMNS, optional=REFERENCE_VELOCITY)
    present = [c for c in REFERENCE_VELOCITY if c in cols]
    if present and len(present) < 3:
        missing = next(c for c in REFERENCE_VELOCITY if c not in cols)
        raise DataError(f"has {present[0]!r} but no {missing!r}: give ve, vn and vu or none", path, row=1)
    return cols


def _reference(cols: dict[str, np.ndarray], origin: Origin, path: Path) -> Reference:
    has_v = REFERENCE_VELOCITY[0] in cols
    return Reference(
        t_s=cols["t"],
        p_enu_m=lla_to_enu(cols["lat_deg"], cols["lon_deg"], cols["height_m"], origin),
        roll_rad=np.radians(cols["roll_deg"]),
        pitch_rad=np.radians(cols["pitch_deg"]),
        yaw_rad=np.radians(cols["yaw_deg"]),
        v_enu_mps=np.column_stack([cols[c] for c in REFERENCE_VELOCITY]) if has_v else None,
        source=path,
    )


def check_nav_coverage(t_gps_s: np.ndarray, eph: Ephemerides, nav_path: Path | None) -> None:
    """Raise unless every observation epoch has some GPS ephemeris with ``|t - toe| <= NAV_MAX_AGE_S``.

    Parameters
    ----------
    t_gps_s
        (E,) observation epochs, GPS seconds.
    eph
        The broadcast ephemerides (``toe_s`` in GPS seconds).
    nav_path
        The navigation file, for the message.

    Raises
    ------
    DataError
        Naming the navigation file and the first uncovered epoch (GPS seconds and GPST date).
    """
    toe = np.sort(np.asarray(eph.toe_s, dtype=float))
    t = np.asarray(t_gps_s, dtype=float)
    k = np.searchsorted(toe, t)
    after = np.abs(toe[np.minimum(k, toe.size - 1)] - t)
    before = np.abs(t - toe[np.maximum(k - 1, 0)])
    uncovered = np.flatnonzero(np.minimum(after, before) > NAV_MAX_AGE_S)
    if uncovered.size:
        t_bad = float(t[uncovered[0]])
        raise DataError(
            f"does not cover the observations: no GPS ephemeris within {NAV_MAX_AGE_S / 3600:g} h of epoch "
            f"{gps_iso(t_bad)} ({uncovered.size} of {t.size} epochs uncovered; toe from "
            f"{gps_iso(toe[0])} to {gps_iso(toe[-1])})",
            nav_path,
            epoch=t_bad,
        )


def _origin_from_ecef(p_ecef_m: np.ndarray) -> Origin:
    lat, lon, h = pymap3d.ecef2geodetic(*np.asarray(p_ecef_m, dtype=float))
    return Origin(lat_deg=float(lat), lon_deg=float(lon), height_m=float(h))


def _resolve_origin(
    config: DatasetConfig, reference: dict[str, np.ndarray] | None, obs: GnssObservations, eph: Ephemerides
) -> tuple[Origin, str]:
    """The ENU origin and where it came from, in the documented order of precedence."""
    if config.origin is not None:
        return config.origin.origin(), "dataset.toml"
    if reference is not None:
        return Origin(
            float(reference["lat_deg"][0]), float(reference["lon_deg"][0]), float(reference["height_m"][0])
        ), "reference.csv"
    if obs.approx_position_ecef_m is not None:  # None for a moving receiver (see read_obs)
        return _origin_from_ecef(obs.approx_position_ecef_m), "observation header"
    from dr_fg.gnss.spp import first_fix

    return _origin_from_ecef(first_fix(obs, eph)), "first GNSS fix"


def _check_overlap(t_s: np.ndarray, obs: GnssObservations, path: Path) -> None:
    t0, t1 = obs.t_gps_s[0], obs.t_gps_s[-1]
    if t_s[-1] < t0 or t_s[0] > t1:
        raise DataError(
            f"times {t_s[0]:.3f} to {t_s[-1]:.3f} s do not overlap the GNSS observations "
            f"({t0:.3f} to {t1:.3f} s, {gps_iso(t0)}); every t column is GPS seconds since 1980-01-06",
            path,
        )


def check_images(frames: CameraFrames) -> None:
    """Read every listed image and check its size against the calibration.

    Raises
    ------
    DataError
        Naming ``frames.csv``, the row and the image that cannot be read or has the wrong size.
    """
    cal = frames.calibration
    for i in range(len(frames)):
        image = frames.image(i)
        if image.shape != (cal.height, cal.width):
            raise DataError(
                f"listed image {str(frames.files[i])!r} is {image.shape[1]}x{image.shape[0]}, "
                f"[camera] says {cal.width}x{cal.height}",
                frames.source,
                row=i + FIRST_DATA_ROW,
            )


def load_drive(path: str | Path, *, verify_images: bool = False, use_cache: bool = True) -> Drive:
    """Load and validate one drive folder in the ``dr-fg/1`` format.

    Parameters
    ----------
    path
        The drive folder.
    verify_images
        Also read every listed image now (and check its size against ``[camera]``); by default images
        are only checked to exist here and are decoded when first read.
    use_cache
        Let the RINEX observation reader use its parsed-file cache.

    Returns
    -------
    Drive
        All streams; times in GPS seconds, reference positions in the ENU frame about ``origin``
        (``extra["origin_source"]`` says where the origin came from), reference angles in radians.

    Raises
    ------
    DataError
        Anything missing or malformed, naming the file and the row or epoch.
    """
    from dr_fg.io.rinex_nav import read_nav
    from dr_fg.io.rinex_obs import read_obs

    root = Path(path)
    if not root.is_dir():
        raise DataError("drive folder is missing or not a folder", root)
    toml_path, can_path, ref_path = root / "dataset.toml", root / "can.csv", root / "reference.csv"
    camera_dir = root / "camera"
    for required in (toml_path, can_path):
        if not required.is_file():
            raise DataError("required file is missing", required)
    obs_path = _one_of(root / "gnss", OBS_NAMES)
    nav_path = _one_of(root / "gnss", NAV_NAMES)

    config = read_dataset_toml(toml_path)
    if camera_dir.exists() and config.camera is None:
        raise DataError("section [camera] is required because the drive has a camera/ folder", toml_path)
    if config.camera is not None and not camera_dir.is_dir():
        raise DataError("has a [camera] section but the drive has no camera/ folder", toml_path)
    can = _read_can(can_path)
    can.check()
    camera = _read_frames(camera_dir / "frames.csv", config.camera.calibration()) if config.camera else None
    if camera is not None:
        camera.check()
    ref_cols = _read_reference_columns(ref_path) if ref_path.exists() else None
    if ref_cols is not None:
        check_time(ref_cols["t"], ref_path, "reference.csv t")

    obs = read_obs(obs_path, use_cache=use_cache)
    eph = read_nav(nav_path)
    obs.check()
    eph.check()
    check_nav_coverage(obs.t_gps_s, eph, nav_path)
    origin, origin_source = _resolve_origin(config, ref_cols, obs, eph)

    drive = Drive(
        path=root,
        name=config.name if config.name is not None else root.resolve().name,
        origin=origin,
        antenna_lever_arm_m=np.asarray(config.gnss.antenna_lever_arm_m, dtype=float),
        gnss=obs,
        ephemerides=eph,
        can=can,
        camera=camera,
        reference=_reference(ref_cols, origin, ref_path) if ref_cols is not None else None,
        extra={"origin_source": origin_source},
    )
    drive.check()
    ref = drive.reference
    if ref is not None:  # a compass heading as yaw_deg would make every heading error a convention's
        check_yaw_follows_course(
            "reference.csv yaw_deg",
            ref.t_s,
            ref.yaw_rad,
            ref.source,
            swapped_hint=COMPASS_YAW_HINT,
            v_en_mps=None if ref.v_enu_mps is None else ref.v_enu_mps[:, :2],
            p_en_m=ref.p_enu_m[:, :2],
        )
    for stream in (drive.can, drive.camera, drive.reference):
        if stream is not None:
            _check_overlap(stream.t_s, obs, stream.source)
    if verify_images and camera is not None:
        check_images(camera)
    freeze_arrays(drive)
    return drive
