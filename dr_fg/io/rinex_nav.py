"""RINEX navigation files (3.x mixed or GPS, 2.x GPS; plain or compressed) to :class:`Ephemerides`.

Only GPS LNAV records are kept. Times become GPS seconds since 1980-01-06: ``toc`` from the record's
epoch line (GPST calendar), ``toe`` from its seconds of week and the record's own GPS week.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dr_fg.constants import SECONDS_PER_WEEK
from dr_fg.errors import DataError
from dr_fg.gnss.time import gps_seconds
from dr_fg.io.containers import Ephemerides
from dr_fg.io.rinex_obs import read_rinex_bytes

# Broadcast orbit values in record order (4 per line after the epoch line's 3 clock terms),
# IS-GPS-200 / RINEX naming. None marks a value that is not kept.
_ORBIT_VALUES = (
    "af0_s",
    "af1",
    "af2_per_s",
    "iode",
    "crs_m",
    "delta_n_radps",
    "m0_rad",
    "cuc_rad",
    "e",
    "cus_rad",
    "sqrt_a_sqrtm",
    "toe_sow",
    "cic_rad",
    "omega0_rad",
    "cis_rad",
    "i0_rad",
    "crc_m",
    "omega_rad",
    "omega_dot_radps",
    "idot_radps",
    None,
    "week",
    None,
    None,
    "health",
    "tgd_s",
    None,
)
_N_ORBIT_LINES = 7  # after the epoch line
_N_KEPT_LINES = 6  # the seventh (transmission time, fit interval) is not kept


def read_nav(path: str | Path) -> Ephemerides:
    """Read the GPS broadcast ephemerides of a RINEX navigation file.

    Parameters
    ----------
    path
        RINEX 3.x navigation file (mixed or GPS; other systems are skipped) or RINEX 2.x GPS navigation
        file (type ``N``); gzip and other conventional compression are undone.

    Returns
    -------
    Ephemerides
        One entry per GPS record, in file order. ``toc_s``/``toe_s`` are GPS seconds since 1980-01-06.

    Raises
    ------
    DataError
        Unreadable file, not GPS navigation data, no GPS record, or a malformed record (row named).
    """
    path = Path(path)
    lines = read_rinex_bytes(path).decode("ascii", errors="replace").splitlines()
    version, body = _parse_header(lines, path)
    records = _gps_records(lines, body, version, path)
    if not records:
        raise DataError("no GPS ephemeris records in the navigation file", path)
    cols = {name: np.array([r[name] for r in records]) for name in records[0]}
    toe_s = cols.pop("week") * SECONDS_PER_WEEK + cols.pop("toe_sow")
    eph = Ephemerides(
        prn=cols.pop("prn").astype(np.int64),
        toe_s=toe_s,
        health=cols.pop("health").astype(np.int64),
        iode=cols.pop("iode").astype(np.int64),
        source=path,
        **cols,
    )
    eph.check()
    return eph


def _parse_header(lines: list[str], path: Path) -> tuple[float, int]:
    """(version, index of the first body line)."""
    if not lines or "RINEX VERSION / TYPE" not in lines[0]:
        raise DataError("first line is not 'RINEX VERSION / TYPE'", path, row=1)
    first = lines[0]
    try:
        version = float(first[:9])
    except ValueError as exc:
        raise DataError(f"unreadable RINEX version {first[:9]!r}", path, row=1) from exc
    file_type, system = first[20:21], first[40:41]
    if int(version) == 3:
        if file_type != "N" or system not in ("G", "M"):
            raise DataError(
                f"not a GPS or mixed navigation file (type {file_type!r}, system {system!r})", path, row=1
            )
    elif int(version) == 2:
        if file_type != "N":
            raise DataError(f"not a RINEX 2 GPS navigation file (type {file_type!r})", path, row=1)
    else:
        raise DataError(f"RINEX version {version} is not supported (2.x or 3.x)", path, row=1)
    for i, line in enumerate(lines):
        if line[60:].strip() == "END OF HEADER":
            return version, i + 1
    raise DataError("no 'END OF HEADER' line", path)


def _number(text: str, path: Path, row: int) -> float:
    text = text.strip()
    if not text:
        return np.nan
    try:
        return float(text.replace("D", "E").replace("d", "e"))
    except ValueError as exc:
        raise DataError(f"unreadable number {text!r}", path, row=row) from exc


def _gps_records(lines: list[str], body: int, version: float, path: Path) -> list[dict[str, float]]:
    """Parse every GPS record; records of other systems are skipped by their continuation lines."""
    v3 = int(version) == 3
    # RINEX 3 starts a record with the system letter in column 1; RINEX 2 with the PRN in columns 1-2.
    # Continuation lines start with blanks (4 in RINEX 3, 3 in RINEX 2).
    lead, width = (4, 19) if v3 else (3, 19)
    starts = [i for i in range(body, len(lines)) if lines[i][:2].strip()]
    stray = [i for i in range(body, starts[0] if starts else len(lines)) if lines[i].strip()]
    if stray:
        raise DataError(f"expected a record start, got {lines[stray[0]]!r}", path, row=stray[0] + 1)
    records = []
    for i in starts:
        head = lines[i]
        if v3 and head[0] != "G":
            continue
        row = i + 1
        block = lines[i + 1 : i + 1 + _N_ORBIT_LINES]
        if len(block) < _N_ORBIT_LINES or any(line[:lead].strip() for line in block):
            raise DataError("GPS record has fewer than 8 lines", path, row=row)
        try:
            if v3:
                prn = int(head[1:3])
                cal = [int(head[4:8]), int(head[9:11]), int(head[12:14]), int(head[15:17]), int(head[18:20])]
                sec = float(head[21:23])
                clock = head[23:80]
            else:
                prn = int(head[0:2])
                yy = int(head[3:5])
                cal = [
                    yy + (2000 if yy < 80 else 1900),
                    int(head[6:8]),
                    int(head[9:11]),
                    int(head[12:14]),
                    int(head[15:17]),
                ]
                sec = float(head[17:22])
                clock = head[22:79]
        except ValueError as exc:
            raise DataError(f"unreadable record epoch {head[:23]!r}", path, row=row) from exc
        texts = [clock[k * width : (k + 1) * width] for k in range(3)]
        for line in block[:_N_KEPT_LINES]:
            texts.extend(line[lead + k * width : lead + (k + 1) * width] for k in range(4))
        rec = {"prn": float(prn), "toc_s": float(gps_seconds(*cal, sec))}
        for k, (name, text) in enumerate(zip(_ORBIT_VALUES, texts, strict=True)):
            if name is None:
                continue
            value_row = row + (k + 1) // 4
            value = _number(text, path, value_row)
            if np.isnan(value):
                raise DataError(f"G{prn:02d} record lacks {name}", path, row=value_row)
            rec[name] = value
        records.append(rec)
    return records
