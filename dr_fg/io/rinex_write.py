"""RINEX 3.04 writers for GPS L1 C/A observations and GPS LNAV ephemerides (the simulator's output).

Observations are written with the types ``C1C D1C S1C`` (F14.3: pseudorange and Doppler to 1 mm and
1 mHz, C/N0 to 0.001 dB-Hz); a NaN value is a blank field, and a satellite with no value in an epoch is
left out of that epoch. A moving receiver gets ``MARKER TYPE GROUND_CRAFT`` and no APPROX POSITION XYZ.
"""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

import numpy as np

import dr_fg
from dr_fg.errors import ConfigError, DataError
from dr_fg.gnss.time import calendar, week_and_seconds
from dr_fg.io.containers import Ephemerides, GnssObservations

_OBS_TYPES = ("C1C", "D1C", "S1C")
_F14_LIMIT = 1e9  # |value| below this fits F14.3 with its sign
_PROGRAM = f"dr-fg {dr_fg.__version__}"
# RINEX 3.04: transmission time of message "0.9999E9 if not known".
_UNKNOWN_TRANSMISSION_TIME = 0.9999e9


def _header_line(content: str, label: str) -> str:
    return f"{content:<60.60}{label}"


def _program_line(created: datetime | None) -> str:
    # A fixed ``created`` makes the file byte-reproducible (the simulator passes one).
    stamp = (created or datetime.now(UTC)).strftime("%Y%m%d %H%M%S UTC")
    return _header_line(f"{_PROGRAM:<20.20}{'dr-fg':<20}{stamp}", "PGM / RUN BY / DATE")


def _write_text(path: Path, lines: list[str]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n", encoding="ascii")


def write_obs(
    path: str | Path,
    obs: GnssObservations,
    *,
    marker_name: str,
    moving: bool,
    approx_position_ecef_m: np.ndarray | None = None,
    created: datetime | None = None,
) -> None:
    """Write ``obs`` as a RINEX 3.04 GPS observation file.

    Parameters
    ----------
    path
        Output file (parent folders are created).
    obs
        Observations; epoch times in GPS seconds (written as GPST calendar epochs to 0.1 us).
    marker_name
        MARKER NAME (at most 60 characters).
    moving
        True for a receiver on a vehicle: MARKER TYPE GROUND_CRAFT and no APPROX POSITION XYZ.
    approx_position_ecef_m
        (3,) APPROX POSITION XYZ of a static receiver, m; defaults to ``obs.approx_position_ecef_m``.
    created
        The header's file date (UTC); now when None.

    Raises
    ------
    ConfigError
        A static receiver without a position, or a moving one given a position.
    DataError
        ``obs`` fails its checks, or a value does not fit the RINEX field.
    """
    path = Path(path)
    obs.check()
    if moving and approx_position_ecef_m is not None:
        raise ConfigError("a moving receiver has no APPROX POSITION XYZ; pass approx_position_ecef_m=None")
    approx = (
        None
        if moving
        else (approx_position_ecef_m if approx_position_ecef_m is not None else obs.approx_position_ecef_m)
    )
    if not moving and approx is None:
        raise ConfigError("a static receiver needs approx_position_ecef_m (or obs.approx_position_ecef_m)")
    values = np.stack([obs.pseudorange_m, obs.doppler_hz, obs.cn0_dbhz], axis=-1)  # (E, S, 3)
    too_big = np.abs(np.nan_to_num(values)) >= _F14_LIMIT
    if too_big.any():
        e, s, k = np.argwhere(too_big)[0]
        raise DataError(
            f"{_OBS_TYPES[k]} of G{obs.prn[s]:02d} = {float(values[e, s, k])!r} does not fit F14.3",
            path,
            epoch=float(obs.t_gps_s[e]),
        )

    y, mo, d, h, mi, sec = calendar(obs.t_gps_s)
    lines = [
        _header_line(f"{3.04:9.2f}{'':11}{'OBSERVATION DATA':<20}{'G (GPS)':<20}", "RINEX VERSION / TYPE"),
        _program_line(created),
        _header_line(marker_name, "MARKER NAME"),
        _header_line("GROUND_CRAFT" if moving else "NON_GEODETIC", "MARKER TYPE"),
        _header_line(f"{'unknown':<20}{'unknown':<40}", "OBSERVER / AGENCY"),
        _header_line(f"{'unknown':<20}{'unknown':<20}{'unknown':<20}", "REC # / TYPE / VERS"),
        _header_line(f"{'unknown':<20}{'unknown':<20}", "ANT # / TYPE"),
    ]
    if approx is not None:
        x, yy, z = np.asarray(approx, dtype=float)
        lines.append(_header_line(f"{x:14.4f}{yy:14.4f}{z:14.4f}", "APPROX POSITION XYZ"))
    lines += [
        _header_line(f"{0.0:14.4f}{0.0:14.4f}{0.0:14.4f}", "ANTENNA: DELTA H/E/N"),
        _header_line(f"G{len(_OBS_TYPES):5d} " + " ".join(_OBS_TYPES), "SYS / # / OBS TYPES"),
        _header_line("DBHZ", "SIGNAL STRENGTH UNIT"),
        _header_line(
            f"{y[0]:6d}{mo[0]:6d}{d[0]:6d}{h[0]:6d}{mi[0]:6d}{sec[0]:13.7f}     GPS", "TIME OF FIRST OBS"
        ),
        _header_line("", "END OF HEADER"),
    ]
    present = np.isfinite(values)
    # Format on Python floats in one pass (numpy scalars format several times slower).
    cells = [f"{v:14.3f}  " if v == v else " " * 16 for v in values.ravel().tolist()]
    n_sats = obs.prn.size
    sat_ids = [f"G{p:02d}" for p in obs.prn.tolist()]
    epochs = zip(y.tolist(), mo.tolist(), d.tolist(), h.tolist(), mi.tolist(), sec.tolist(), strict=True)
    for e, (ye, moe, de, he, mie, se) in enumerate(epochs):
        cols = np.flatnonzero(present[e].any(axis=1)).tolist()
        lines.append(f"> {ye:4d} {moe:02d} {de:02d} {he:02d} {mie:02d}{se:11.7f}  0{len(cols):3d}")
        for s in cols:
            k = 3 * (e * n_sats + s)
            lines.append((sat_ids[s] + cells[k] + cells[k + 1] + cells[k + 2]).rstrip())
    _write_text(path, lines)


def _d19(v: float) -> str:
    return f"{v:19.12E}"


def write_nav(path: str | Path, eph: Ephemerides, *, created: datetime | None = None) -> None:
    """Write ``eph`` as a RINEX 3.04 GPS navigation file (``created``: the header's file date, UTC;
    now when None).

    Values the container does not hold are written as "not known": SV accuracy 0, transmission time
    0.9999E9, fit interval 0; L2 codes and the L2 P flag are 0 and IODC equals IODE.

    Raises
    ------
    DataError
        ``eph`` fails its checks, or a toc is not a whole second (RINEX epochs of nav records are).
    """
    path = Path(path)
    eph.check()
    y, mo, d, h, mi, sec = calendar(eph.toc_s, decimals=3)
    fractional = np.flatnonzero(sec != np.round(sec))
    if fractional.size:
        i = int(fractional[0])
        raise DataError(
            f"record {i} (G{eph.prn[i]:02d}): toc is not a whole second", path, epoch=float(eph.toc_s[i])
        )
    week, toe_sow = week_and_seconds(eph.toe_s)
    lines = [
        _header_line(f"{3.04:9.2f}{'':11}{'N: GNSS NAV DATA':<20}{'G: GPS':<20}", "RINEX VERSION / TYPE"),
        _program_line(created),
        _header_line("", "END OF HEADER"),
    ]
    for i in range(eph.n_records):
        lines.append(
            f"G{eph.prn[i]:02d} {y[i]:4d} {mo[i]:02d} {d[i]:02d} {h[i]:02d} {mi[i]:02d} "
            f"{int(round(sec[i])):02d}"
            + "".join(_d19(v) for v in (eph.af0_s[i], eph.af1[i], eph.af2_per_s[i]))
        )
        orbit = (
            (eph.iode[i], eph.crs_m[i], eph.delta_n_radps[i], eph.m0_rad[i]),
            (eph.cuc_rad[i], eph.e[i], eph.cus_rad[i], eph.sqrt_a_sqrtm[i]),
            (toe_sow[i], eph.cic_rad[i], eph.omega0_rad[i], eph.cis_rad[i]),
            (eph.i0_rad[i], eph.crc_m[i], eph.omega_rad[i], eph.omega_dot_radps[i]),
            (eph.idot_radps[i], 0.0, week[i], 0.0),
            (0.0, eph.health[i], eph.tgd_s[i], eph.iode[i]),
            (_UNKNOWN_TRANSMISSION_TIME, 0.0),
        )
        lines += ["    " + "".join(_d19(float(v)) for v in row) for row in orbit]
    _write_text(path, lines)
