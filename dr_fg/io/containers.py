"""Frozen, self-validating containers for the streams of one drive.

Each container holds one sensor stream as numpy arrays (a batch, not one object per sample). Field names
carry unit and frame. ``check()`` validates shape, finiteness and increasing time and raises
:class:`~dr_fg.errors.DataError` naming the source file and the first offending row or epoch; the loader
calls it once, and so may anyone who builds a container by hand.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, is_dataclass
from pathlib import Path

import numpy as np

from dr_fg.checks import check_time, require_float64, require_integer
from dr_fg.errors import DataError

# Ephemeris fields in IS-GPS-200 naming, each an array over ephemeris records.
EPHEMERIS_FIELDS = (
    "toc_s",
    "af0_s",
    "af1",
    "af2_per_s",
    "toe_s",
    "sqrt_a_sqrtm",
    "e",
    "i0_rad",
    "omega0_rad",
    "omega_rad",
    "m0_rad",
    "delta_n_radps",
    "idot_radps",
    "omega_dot_radps",
    "cuc_rad",
    "cus_rad",
    "crc_m",
    "crs_m",
    "cic_rad",
    "cis_rad",
    "tgd_s",
    "health",
    "iode",
)
INTEGER_EPHEMERIS_FIELDS = ("health", "iode")


def check_finite(name: str, values: np.ndarray, n: int, path: Path | None, first_row: int = 2) -> None:
    """Raise unless ``values`` is float64 with ``n`` rows and every entry is finite."""
    values = np.asarray(values)
    require_float64(f"column {name!r}", values, path)
    if values.shape[:1] != (n,):
        raise DataError(f"column {name!r} has {values.shape[:1]} rows, expected {n}", path)
    bad = ~np.isfinite(values)
    if bad.ndim > 1:
        bad = bad.reshape(n, -1).any(axis=1)
    idx = np.flatnonzero(bad)
    if idx.size:
        raise DataError(f"column {name!r} is not finite (NaN or inf)", path, row=int(idx[0]) + first_row)


@dataclass(frozen=True)
class GnssObservations:
    """GPS L1 C/A observations, dense over epochs x satellites.

    A missing observation is NaN. Epoch times are GPS seconds since 1980-01-06 (continuous).

    Attributes
    ----------
    t_gps_s : (E,) receiver epoch times, GPS seconds.
    prn : (S,) GPS PRN of each column.
    pseudorange_m : (E, S) C1C pseudorange, m.
    doppler_hz : (E, S) D1C Doppler, Hz (positive for an approaching satellite).
    cn0_dbhz : (E, S) S1C carrier-to-noise density, dB-Hz.
    approx_position_ecef_m : (3,) header APPROX POSITION XYZ, or None (a moving receiver).
    records_not_read : satellite records of the file that dr-fg does not read, by what they are
        (``"Galileo"``, ``"GLONASS"``, ... and ``"GPS without L1 C/A"``): it reads GPS L1 C/A only.
    source : the observation file.
    """

    t_gps_s: np.ndarray
    prn: np.ndarray
    pseudorange_m: np.ndarray
    doppler_hz: np.ndarray
    cn0_dbhz: np.ndarray
    approx_position_ecef_m: np.ndarray | None = None
    records_not_read: dict[str, int] = field(default_factory=dict)
    source: Path | None = None

    def check(self) -> None:
        check_time(self.t_gps_s, self.source, "observation epochs", first_row=None)
        require_integer("prn", self.prn, self.source)
        shape = (self.t_gps_s.size, self.prn.size)
        for name in ("pseudorange_m", "doppler_hz", "cn0_dbhz"):
            require_float64(name, getattr(self, name), self.source)
            if getattr(self, name).shape != shape:
                raise DataError(
                    f"{name} has shape {getattr(self, name).shape}, expected {shape}", self.source
                )
        if not np.isfinite(self.doppler_hz).any():
            raise DataError("no GPS L1 Doppler (D1C / D1) observations in the file", self.source)

    @property
    def n_epochs(self) -> int:
        return int(self.t_gps_s.size)


@dataclass(frozen=True)
class Ephemerides:
    """GPS broadcast ephemeris records, one entry per record in every array.

    Times ``toc_s`` and ``toe_s`` are GPS seconds since 1980-01-06 (week folded in), so records from
    different weeks compare directly. Angles are radians, rates rad/s. ``health`` is the SV health word
    (0 = healthy).
    """

    prn: np.ndarray
    toc_s: np.ndarray
    af0_s: np.ndarray
    af1: np.ndarray
    af2_per_s: np.ndarray
    toe_s: np.ndarray
    sqrt_a_sqrtm: np.ndarray
    e: np.ndarray
    i0_rad: np.ndarray
    omega0_rad: np.ndarray
    omega_rad: np.ndarray
    m0_rad: np.ndarray
    delta_n_radps: np.ndarray
    idot_radps: np.ndarray
    omega_dot_radps: np.ndarray
    cuc_rad: np.ndarray
    cus_rad: np.ndarray
    crc_m: np.ndarray
    crs_m: np.ndarray
    cic_rad: np.ndarray
    cis_rad: np.ndarray
    tgd_s: np.ndarray
    health: np.ndarray
    iode: np.ndarray
    source: Path | None = None

    def check(self) -> None:
        n = self.prn.size
        if n == 0:
            raise DataError("no GPS ephemeris records in the navigation file", self.source)
        require_integer("ephemeris field 'prn'", self.prn, self.source)
        for name in EPHEMERIS_FIELDS:
            values = np.asarray(getattr(self, name))
            check_dtype = require_integer if name in INTEGER_EPHEMERIS_FIELDS else require_float64
            check_dtype(f"ephemeris field {name!r}", values, self.source)
            if values.shape != (n,):
                raise DataError(
                    f"ephemeris field {name!r} has shape {values.shape}, expected ({n},)", self.source
                )
            bad = np.flatnonzero(~np.isfinite(values))
            if bad.size:
                i = int(bad[0])
                raise DataError(
                    f"ephemeris record {i} (PRN {int(self.prn[i])}): {name} is not finite", self.source
                )

    @property
    def n_records(self) -> int:
        return int(self.prn.size)


@dataclass(frozen=True)
class CanLog:
    """Vehicle CAN stream: wheel speed and gyro yaw rate as the car reports them (scale error and bias
    included)."""

    t_s: np.ndarray
    wheel_speed_mps: np.ndarray
    yaw_rate_radps: np.ndarray
    source: Path | None = None

    def check(self) -> None:
        check_time(self.t_s, self.source, "can.csv t")
        check_finite("wheel_speed_mps", self.wheel_speed_mps, self.t_s.size, self.source)
        check_finite("yaw_rate_radps", self.yaw_rate_radps, self.t_s.size, self.source)

    def gap_threshold_s(self) -> float:
        """The spacing above which two consecutive samples leave a gap (:func:`gap_threshold_s`)."""
        return gap_threshold_s(self.t_s)

    def gaps(self) -> np.ndarray:
        """(K, 2) start and end times (s) of the gaps between consecutive samples (:func:`gaps`)."""
        return gaps(self.t_s)


def gap_threshold_s(t_s: np.ndarray) -> float:
    """The spacing above which two consecutive samples of a stream leave a gap: 5 median periods, at
    least 0.1 s."""
    period = float(np.median(np.diff(t_s))) if t_s.size > 1 else 0.0
    return max(0.1, 5.0 * period)


def gaps(t_s: np.ndarray) -> np.ndarray:
    """(K, 2) start and end times (s) of the gaps of a stream sampled at ``t_s`` (wider than
    :func:`gap_threshold_s`): there its values can only be interpolated."""
    wide = np.flatnonzero(np.diff(t_s) > gap_threshold_s(t_s))
    return np.stack([t_s[wide], t_s[wide + 1]], axis=1)


def time_in_gaps(gap_intervals: np.ndarray, t_s) -> np.ndarray:
    """Seconds of the (K, 2) gaps that lie before each time ``t_s`` (M,)."""
    t = np.asarray(t_s, dtype=float)
    width = gap_intervals[:, 1] - gap_intervals[:, 0]
    return np.clip(t[:, None] - gap_intervals[None, :, 0], 0.0, width[None, :]).sum(axis=1)


@dataclass(frozen=True)
class CameraCalibration:
    """Pinhole-radtan intrinsics (pixels) and the body-from-camera extrinsic."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: np.ndarray  # (5,) OpenCV order k1 k2 p1 p2 k3
    T_body_camera: np.ndarray  # (4, 4) maps camera-frame points into the body frame

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class CameraFrames:
    """Image list; images are read on demand by :meth:`image`."""

    t_s: np.ndarray
    files: tuple[Path, ...]
    calibration: CameraCalibration
    source: Path | None = None

    def check(self) -> None:
        from dr_fg.io.config import check_calibration  # the schema module imports this one

        check_time(self.t_s, self.source, "camera/frames.csv t")
        if len(self.files) != self.t_s.size:
            raise DataError(f"{len(self.files)} files for {self.t_s.size} frame times", self.source)
        check_calibration(self.calibration, self.source)

    def image(self, i: int) -> np.ndarray:
        """Frame ``i`` as an 8-bit grayscale array (H, W)."""
        from dr_fg.io.images import read_gray

        return read_gray(self.files[i], row=i + 2, listing=self.source)

    def __len__(self) -> int:
        return int(self.t_s.size)


@dataclass(frozen=True)
class Reference:
    """Ground truth, for evaluation only.

    Positions are in the drive's local ENU frame; ``yaw_rad`` is the body x axis from east,
    counter-clockwise positive; attitude is ``R_enu_body = Rz(yaw) Ry(pitch) Rx(roll)``.
    """

    t_s: np.ndarray
    p_enu_m: np.ndarray  # (N, 3)
    roll_rad: np.ndarray
    pitch_rad: np.ndarray
    yaw_rad: np.ndarray
    v_enu_mps: np.ndarray | None = None  # (N, 3), when the file has ve/vn/vu
    source: Path | None = None

    def check(self) -> None:
        check_time(self.t_s, self.source, "reference.csv t")
        n = self.t_s.size
        for name in ("p_enu_m", "roll_rad", "pitch_rad", "yaw_rad"):
            check_finite(name, getattr(self, name), n, self.source)
        if self.v_enu_mps is not None:
            check_finite("v_enu_mps", self.v_enu_mps, n, self.source)

    @property
    def path_length_m(self) -> float:
        """Horizontal path length, m."""
        return float(np.sum(np.linalg.norm(np.diff(self.p_enu_m[:, :2], axis=0), axis=1)))


@dataclass(frozen=True)
class Origin:
    """The geodetic origin of the drive's local ENU frame (WGS-84)."""

    lat_deg: float
    lon_deg: float
    height_m: float


def freeze_arrays(obj) -> None:
    """Make every numpy array a container holds read-only, walking nested containers, dicts, lists and
    tuples. The dataclasses are frozen; this freezes their contents too, so that no method can change
    a stream that another method reads after it. The loader calls it on every drive it returns."""
    seen: set[int] = set()
    pending = [obj]
    while pending:
        item = pending.pop()
        if id(item) in seen:
            continue
        seen.add(id(item))
        if isinstance(item, np.ndarray):
            item.flags.writeable = False
        elif is_dataclass(item) and not isinstance(item, type):
            pending.extend(getattr(item, f.name) for f in fields(item))
        elif isinstance(item, dict):
            pending.extend(item.values())
        elif isinstance(item, (list, tuple)):
            pending.extend(item)


@dataclass(frozen=True)
class Drive:
    """Everything the estimators may read about one drive, plus the reference for evaluation."""

    path: Path
    name: str
    origin: Origin
    antenna_lever_arm_m: np.ndarray  # (3,) antenna in the body frame
    gnss: GnssObservations
    ephemerides: Ephemerides
    can: CanLog
    camera: CameraFrames | None = None
    reference: Reference | None = None
    extra: dict = field(default_factory=dict)

    def check(self) -> None:
        for part in (self.gnss, self.ephemerides, self.can, self.camera, self.reference):
            if part is not None:
                part.check()
        require_float64("antenna_lever_arm_m", self.antenna_lever_arm_m, self.path)
        lever = self.antenna_lever_arm_m
        if lever.shape != (3,) or not np.isfinite(lever).all():
            raise DataError(f"antenna_lever_arm_m must be 3 finite numbers, got {lever}", self.path)
