"""Recorded trajectories to drive a simulation along.

Two layouts are read:

- this project's ``reference.csv`` (``t,lat_deg,lon_deg,height_m,roll_deg,pitch_deg,yaw_deg`` with
  optional ``ve_mps,vn_mps,vu_mps``; GPS seconds; yaw from east, counter-clockwise; REP-103 pitch);
- the layout of a POS-type reference export (``GPS TOW (s), GPS Week, Latitude (deg), Longitude (deg),
  Ellipsoid Height (m), ..., Roll (deg), Pitch (deg), Heading (deg), East/North/Up Velocity (m/s)``) whose
  attitude is in the north-east-down convention: heading clockwise from north, pitch positive nose up,
  roll positive right side down. It is converted to this project's convention (yaw = 90 deg - heading,
  pitch = -pitch, roll unchanged), and the converted yaw is checked against the direction of the recorded
  velocity.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dr_fg.checks import COMPASS_YAW_HINT, as_times, check_yaw_follows_course
from dr_fg.constants import SECONDS_PER_WEEK
from dr_fg.errors import DataError
from dr_fg.frames import lla_to_enu
from dr_fg.io.containers import Origin
from dr_fg.io.tables import read_csv, read_lines

_NED_COLUMNS = {
    "tow": "GPS TOW (s)",
    "week": "GPS Week",
    "lat": "Latitude (deg)",
    "lon": "Longitude (deg)",
    "h": "Ellipsoid Height (m)",
    "roll": "Roll (deg)",
    "pitch": "Pitch (deg)",
    "heading": "Heading (deg)",
    "ve": "East Velocity (m/s)",
    "vn": "North Velocity (m/s)",
}
_REFERENCE_COLUMNS = ("t", "lat_deg", "lon_deg", "height_m", "roll_deg", "pitch_deg", "yaw_deg")


@dataclass(frozen=True)
class Trajectory:
    """Recorded poses in this project's conventions.

    Attributes
    ----------
    t_gps_s : (K,) GPS seconds since 1980-01-06.
    lat_deg, lon_deg, height_m : (K,) WGS-84 position.
    roll_rad, pitch_rad, yaw_rad : (K,) ``R_enu_body = Rz(yaw) Ry(pitch) Rx(roll)``, yaw from east CCW.
    source : the file.
    """

    t_gps_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    height_m: np.ndarray
    roll_rad: np.ndarray
    pitch_rad: np.ndarray
    yaw_rad: np.ndarray
    source: Path


def read_trajectory(path: str | Path) -> Trajectory:
    """Read a trajectory file in either supported layout (chosen by its header).

    Raises
    ------
    DataError
        Unknown layout, a missing column, a malformed row, fewer than 4 rows, times that do not increase,
        or a yaw (heading) that does not follow the direction of travel.
    """
    path = Path(path)
    header = [c.strip() for c in read_lines(path)[0].split(",")]
    if all(c in header for c in _REFERENCE_COLUMNS):
        cols = read_csv(path, _REFERENCE_COLUMNS, optional=("ve_mps", "vn_mps"))
        t = as_times("reference.csv t", cols["t"], path=path, first_row=2, min_size=4)
        yaw = np.radians(cols["yaw_deg"])
        lat, lon, h = cols["lat_deg"], cols["lon_deg"], cols["height_m"]
        roll, pitch = np.radians(cols["roll_deg"]), np.radians(cols["pitch_deg"])
        has_v = "ve_mps" in cols and "vn_mps" in cols
        check_yaw_follows_course(
            "yaw_deg",
            t,
            yaw,
            path,
            swapped_hint=COMPASS_YAW_HINT,
            v_en_mps=np.column_stack([cols["ve_mps"], cols["vn_mps"]]) if has_v else None,
            p_en_m=None if has_v else lla_to_enu(lat, lon, h, Origin(lat[0], lon[0], h[0]))[:, :2],
        )
    elif all(c in header for c in _NED_COLUMNS.values()):
        cols = read_csv(path, tuple(_NED_COLUMNS.values()))
        c = {k: cols[v] for k, v in _NED_COLUMNS.items()}
        t_gps = c["week"] * SECONDS_PER_WEEK + c["tow"]
        t = as_times("GPS TOW (s)", t_gps, path=path, first_row=2, min_size=4)
        yaw = np.radians(90.0 - c["heading"])
        check_yaw_follows_course(
            "heading",
            t,
            yaw,
            path,
            swapped_hint="the column holds a yaw from east, counter-clockwise: write heading = 90 deg - yaw",
            v_en_mps=np.column_stack([c["ve"], c["vn"]]),
        )
        lat, lon, h = c["lat"], c["lon"], c["h"]
        roll, pitch = np.radians(c["roll"]), -np.radians(c["pitch"])
    else:
        raise DataError(
            "unknown trajectory layout: expected the reference.csv columns "
            f"({','.join(_REFERENCE_COLUMNS)}) or {', '.join(_NED_COLUMNS.values())}",
            path,
            row=1,
        )
    return Trajectory(
        t_gps_s=t,
        lat_deg=lat,
        lon_deg=lon,
        height_m=h,
        roll_rad=roll,
        pitch_rad=pitch,
        yaw_rad=yaw,
        source=path,
    )
