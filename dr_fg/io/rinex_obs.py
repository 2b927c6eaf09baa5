"""RINEX observation files (3.x and 2.11; plain, gzip or Hatanaka) to :class:`GnssObservations`.

Only GPS L1 C/A is kept: pseudorange, Doppler and C/N0 (RINEX 3 ``C1C D1C S1C``, RINEX 2 ``C1 D1 S1``).
RINEX 3 text goes through a vectorised fixed-column parser; RINEX 2 goes through georinex. Either way
the parsed arrays are cached in :func:`~dr_fg.io.cache.cache_dir` under a hash of the file's bytes, so a
second load of the same content costs a hash and an ``np.load``.
"""

from __future__ import annotations

import io
import warnings
from dataclasses import dataclass
from pathlib import Path

import hatanaka
import numpy as np

from dr_fg.errors import DataError
from dr_fg.gnss.time import gps_seconds
from dr_fg.io.cache import content_key, load_arrays, store_arrays
from dr_fg.io.containers import GnssObservations

# Bump when the parse result for the same bytes changes, so old cache entries are not reused.
_CACHE_TAG = "rinex-obs-gps-l1/2"

SYSTEM_NAMES = {
    "G": "GPS",
    "R": "GLONASS",
    "E": "Galileo",
    "C": "BeiDou",
    "J": "QZSS",
    "I": "NavIC",
    "S": "SBAS",
}
"""RINEX satellite-system letters (RINEX 2: a blank letter is GPS)."""
GPS_WITHOUT_L1 = "GPS without L1 C/A"
"""The key of :attr:`GnssObservations.records_not_read` for GPS records that carry no L1 C/A value."""

# RINEX 3 MARKER TYPE values of a platform that moves (RINEX 3.04 table 5).
MOVING_MARKER_TYPES = frozenset(
    {
        "SPACEBORNE",
        "GROUND_CRAFT",
        "WATER_CRAFT",
        "AIRBORNE",
        "FLOATING_BUOY",
        "FLOATING_ICE",
        "GLACIER",
        "BALLISTIC",
        "ANIMAL",
        "HUMAN",
    }
)

# Observation codes kept, per RINEX major version: (pseudorange, Doppler, C/N0).
_L1_CODES = {3: ("C1C", "D1C", "S1C"), 2: ("C1", "D1", "S1")}

_FIELD_WIDTH = 16  # F14.3 value + loss-of-lock indicator + signal strength indicator
_VALUE_WIDTH = 14


def read_rinex_bytes(path: Path) -> bytes:
    """The plain RINEX text of ``path`` as bytes, undoing gzip / bzip2 / LZW / zip and Hatanaka
    compression (detected from the content, not the name)."""
    return _decompress(_read_raw(path), path)


def _read_raw(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise DataError(f"cannot read the file ({exc.strerror})", path) from exc


def _decompress(raw: bytes, path: Path) -> bytes:
    try:
        return hatanaka.decompress(raw)
    except (ValueError, OSError, EOFError) as exc:
        raise DataError(f"cannot decompress the file ({exc})", path) from exc


@dataclass(frozen=True)
class ObsHeader:
    """What the readers need from a RINEX observation header."""

    version: float
    obs_types: dict[str, tuple[str, ...]]  # system letter -> observation codes in record order
    approx_position_ecef_m: np.ndarray | None
    marker_type: str
    time_system: str
    n_lines: int  # header lines including END OF HEADER
    body_offset: int  # byte offset of the first body line


def parse_obs_header(data: bytes, path: Path) -> ObsHeader:
    """Parse the header of RINEX observation text ``data`` (bytes of the whole file)."""
    end = data.find(b"END OF HEADER")
    if end < 0:
        raise DataError("no 'END OF HEADER' line: not a RINEX file", path)
    eol = data.find(b"\n", end)
    body_offset = len(data) if eol < 0 else eol + 1
    lines = data[:body_offset].decode("ascii", errors="replace").splitlines()
    first = lines[0] if lines else ""
    if "RINEX VERSION / TYPE" not in first:
        raise DataError("first line is not 'RINEX VERSION / TYPE'", path, row=1)
    try:
        version = float(first[:9])
    except ValueError as exc:
        raise DataError(f"unreadable RINEX version {first[:9]!r}", path, row=1) from exc
    if first[20:21] != "O":
        raise DataError(f"not an observation file (type {first[20:21]!r})", path, row=1)

    obs_types: dict[str, list[str]] = {}
    approx = None
    marker_type = ""
    time_system = ""
    current_sys = None
    for row, line in enumerate(lines, start=1):
        label = line[60:].strip()
        if label == "SYS / # / OBS TYPES":
            if line[0] != " ":
                current_sys = line[0]
                obs_types[current_sys] = []
            if current_sys is None:
                raise DataError("continuation of 'SYS / # / OBS TYPES' without a system", path, row=row)
            obs_types[current_sys].extend(line[7:60].split())
        elif label == "# / TYPES OF OBSERV":
            # RINEX 2: one list for every system.
            obs_types.setdefault("*", []).extend(line[6:60].split())
        elif label == "APPROX POSITION XYZ":
            try:
                approx = np.array([float(line[0:14]), float(line[14:28]), float(line[28:42])])
            except ValueError as exc:
                raise DataError("unreadable APPROX POSITION XYZ", path, row=row) from exc
        elif label == "MARKER TYPE":
            marker_type = line[:20].strip().upper()
        elif label == "TIME OF FIRST OBS":
            time_system = line[48:51].strip()
    if approx is not None and (not np.all(np.isfinite(approx)) or not np.any(approx)):
        approx = None
    if marker_type in MOVING_MARKER_TYPES:
        approx = None
    return ObsHeader(
        version=version,
        obs_types={k: tuple(v) for k, v in obs_types.items()},
        approx_position_ecef_m=approx,
        marker_type=marker_type,
        time_system=time_system,
        n_lines=len(lines),
        body_offset=body_offset,
    )


def read_obs(path: str | Path, *, use_cache: bool = True) -> GnssObservations:
    """Read the GPS L1 C/A observations of a RINEX observation file.

    Parameters
    ----------
    path
        RINEX 3.x or 2.11 observation file; gzip and Hatanaka (``.crx``) compression are undone.
    use_cache
        Look the parsed arrays up in (and store them into) :func:`~dr_fg.io.cache.cache_dir`, keyed by
        the SHA-256 of the file's bytes.

    Returns
    -------
    GnssObservations
        Epoch times in GPS seconds since 1980-01-06 (RINEX epochs are GPST); one column per GPS PRN
        that carries any L1 C/A value; NaN where the file has none. ``approx_position_ecef_m`` is the
        header's APPROX POSITION XYZ, or None when it is absent, zero, or MARKER TYPE names a moving
        platform.

    Raises
    ------
    DataError
        The file is unreadable, is not RINEX observation data, has no GPS L1 pseudorange or Doppler,
        uses a time system other than GPS, or has a malformed record (the row and epoch are named).
    """
    path = Path(path)
    raw = _read_raw(path)
    key = content_key(raw, _CACHE_TAG)
    cached = load_arrays(key) if use_cache else None
    if cached is not None:
        arrays = cached
    else:
        arrays = _parse(_decompress(raw, path), path)
        if use_cache:
            store_arrays(key, arrays)
    approx = arrays["approx_position_ecef_m"]
    obs = GnssObservations(
        t_gps_s=arrays["t_gps_s"],
        prn=arrays["prn"],
        pseudorange_m=arrays["pseudorange_m"],
        doppler_hz=arrays["doppler_hz"],
        cn0_dbhz=arrays["cn0_dbhz"],
        approx_position_ecef_m=approx if approx.size else None,
        records_not_read={
            str(k): int(n) for k, n in zip(arrays["not_read_what"], arrays["not_read_count"], strict=True)
        },
        source=path,
    )
    obs.check()
    return obs


def _parse(data: bytes, path: Path) -> dict[str, np.ndarray]:
    header = parse_obs_header(data, path)
    major = int(header.version)
    if major not in _L1_CODES:
        raise DataError(f"RINEX version {header.version} is not supported (2.x or 3.x)", path, row=1)
    if header.time_system not in ("", "GPS"):
        raise DataError(f"epochs are in {header.time_system} time; only GPS time is supported", path)
    types = header.obs_types.get("G" if major == 3 else "*", ())
    codes = _L1_CODES[major]
    missing = [c for c in codes[:2] if c not in types]
    if missing:
        what = "Doppler" if codes[1] in missing else "pseudorange"
        raise DataError(f"no GPS L1 {what} ({', '.join(missing)}) among the observation types", path)
    if major == 3:
        t, prn, values, letters = _parse_body_v3(
            data, header, [types.index(c) if c in types else -1 for c in codes], path
        )
    else:
        t, prn, values = _parse_with_georinex(data, codes, path)
        letters = _v2_record_systems(data, header, path)
    not_read = _records_not_read(letters, values)
    approx = header.approx_position_ecef_m
    return {
        "not_read_what": np.array(list(not_read), dtype=str),
        "not_read_count": np.array(list(not_read.values()), dtype=np.int64),
        "t_gps_s": t,
        "prn": prn,
        "pseudorange_m": values[0],
        "doppler_hz": values[1],
        "cn0_dbhz": values[2],
        "approx_position_ecef_m": np.zeros(0) if approx is None else approx,
    }


class _Lines:
    """The body of a text file as a byte array plus line boundaries, for column gathers."""

    def __init__(self, data: bytes, offset: int, first_row: int) -> None:
        self.buf = np.frombuffer(data, dtype=np.uint8)
        nl = np.flatnonzero(self.buf[offset:] == 10) + offset
        starts = np.concatenate(([offset], nl + 1))
        ends = np.concatenate((nl, [self.buf.size]))
        if starts[-1] >= self.buf.size:  # file ends with a newline
            starts, ends = starts[:-1], ends[:-1]
        ends = ends - ((ends > starts) & (self.buf[np.maximum(ends - 1, 0)] == 13))  # CRLF
        # Trailing blank lines are layout, not records.
        nonblank = np.flatnonzero(ends > starts)
        keep = nonblank[-1] + 1 if nonblank.size else 0
        self.starts, self.ends = starts[:keep], ends[:keep]
        self.first_row = first_row

    def __len__(self) -> int:
        return int(self.starts.size)

    def row(self, line: int) -> int:
        """1-based file row of body line ``line``."""
        return self.first_row + int(line)

    def text(self, line: int) -> str:
        return bytes(self.buf[self.starts[line] : self.ends[line]]).decode("ascii", errors="replace")

    def chars(self, lines: np.ndarray, col: int, width: int) -> np.ndarray:
        """(N, width) uint8 characters at columns ``col .. col+width-1`` of ``lines``, blank-padded."""
        idx = self.starts[lines, None] + col + np.arange(width)
        inside = idx < self.ends[lines, None]
        return np.where(inside, self.buf[np.minimum(idx, self.buf.size - 1)], 32).astype(np.uint8)

    def numbers(self, lines: np.ndarray, col: int, width: int, dtype, path: Path, what: str) -> np.ndarray:
        """Parse a fixed-width numeric column; blank fields are NaN (floats only)."""
        chars = self.chars(lines, col, width)
        blank = np.all(chars == 32, axis=1)
        out = np.full(lines.size, np.nan) if dtype is float else np.zeros(lines.size, dtype=np.int64)
        if blank.any() and dtype is not float:
            bad = int(lines[np.flatnonzero(blank)[0]])
            raise DataError(f"{what} is blank: {self.text(bad)!r}", path, row=self.row(bad))
        fields = np.ascontiguousarray(chars[~blank]).view(f"S{width}").ravel()
        try:
            out[~blank] = fields.astype(dtype)
        except ValueError:
            for i, f in zip(np.flatnonzero(~blank), fields, strict=True):
                try:
                    dtype(f)
                except ValueError:
                    line = int(lines[i])
                    raise DataError(
                        f"unreadable {what} {f.decode(errors='replace')!r}", path, row=self.row(line)
                    ) from None
            raise
        return out


def _parse_body_v3(data: bytes, header: ObsHeader, cols: list[int], path: Path):
    """Vectorised parse of RINEX 3 observation records: returns (t_gps_s, prn, [pr, dop, cn0])."""
    body = _Lines(data, header.body_offset, header.n_lines + 1)
    n = len(body)
    if n == 0:
        raise DataError("no observation records after the header", path)
    first_char = np.where(body.ends > body.starts, body.buf[np.minimum(body.starts, body.buf.size - 1)], 32)
    ep = np.flatnonzero(first_char == ord(">"))
    if ep.size == 0 or ep[0] != 0:
        raise DataError(
            f"expected an epoch record starting with '>', got {body.text(0)!r}", path, row=body.row(0)
        )
    flag = body.numbers(ep, 31, 1, int, path, "epoch flag")
    count = body.numbers(ep, 32, 3, int, path, "number of satellites / records")
    bad = np.flatnonzero((flag < 0) | (flag > 6))
    if bad.size:
        line = int(ep[bad[0]])
        raise DataError(f"epoch flag {flag[bad[0]]} is not 0..6", path, row=body.row(line))
    follows = np.diff(np.append(ep, n)) - 1
    bad = np.flatnonzero(follows != count)
    if bad.size:
        i = int(bad[0])
        raise DataError(
            f"epoch record {body.text(int(ep[i])).strip()!r} announces {count[i]} records but {follows[i]} "
            "lines follow",
            path,
            row=body.row(int(ep[i])),
            epoch=i,
        )
    _reject_obs_type_changes(body, ep, flag, count, path)

    data_ep = np.flatnonzero(flag <= 1)  # 0 = OK, 1 = power failure before this epoch (data valid)
    ep_lines = ep[data_ep]
    fields = [
        body.numbers(ep_lines, c, w, int, path, name)
        for c, w, name in (
            (2, 4, "year"),
            (7, 2, "month"),
            (10, 2, "day"),
            (13, 2, "hour"),
            (16, 2, "minute"),
        )
    ]
    sec = body.numbers(ep_lines, 18, 11, float, path, "epoch seconds")
    if np.isnan(sec).any():
        line = int(ep_lines[np.flatnonzero(np.isnan(sec))[0]])
        raise DataError("epoch seconds are blank", path, row=body.row(line))
    t = gps_seconds(*fields, sec)

    n_rec = count[data_ep]
    # Body line of every satellite record: epoch line + 1 + position within its epoch.
    within = np.arange(n_rec.sum()) - np.repeat(np.cumsum(n_rec) - n_rec, n_rec)
    rec_lines = np.repeat(ep_lines + 1, n_rec) + within
    rec_epoch = np.repeat(np.arange(data_ep.size), n_rec)
    letters = body.buf[body.starts[rec_lines]]
    is_gps = letters == ord("G")
    g_lines, g_epoch = rec_lines[is_gps], rec_epoch[is_gps]
    prn_all = body.numbers(g_lines, 1, 2, int, path, "GPS satellite number")
    values = [
        np.full(g_lines.size, np.nan)
        if c < 0
        else body.numbers(g_lines, 3 + _FIELD_WIDTH * c, _VALUE_WIDTH, float, path, code)
        for c, code in zip(cols, ("C1C", "D1C", "S1C"), strict=True)
    ]
    keep = np.any([np.isfinite(v) for v in values], axis=0)  # records without any L1 value carry nothing
    g_lines, g_epoch, prn_all = g_lines[keep], g_epoch[keep], prn_all[keep]
    prn = np.unique(prn_all)
    col = np.searchsorted(prn, prn_all)
    cell = g_epoch * prn.size + col
    order = np.argsort(cell, kind="stable")
    repeated = order[1:][cell[order][1:] == cell[order][:-1]]
    if repeated.size:
        i = int(repeated[0])
        raise DataError(
            f"satellite G{prn_all[i]:02d} appears twice in one epoch", path, row=body.row(int(g_lines[i]))
        )
    dense = []
    for v in values:
        grid = np.full((data_ep.size, prn.size), np.nan)
        grid[g_epoch, col] = v[keep]
        dense.append(grid)
    return t, prn.astype(np.int64), dense, letters


def _records_not_read(letters: np.ndarray, values: list[np.ndarray]) -> dict[str, int]:
    """Satellite records the reader leaves out, by system, from the system letter (uint8) of every
    record of the data epochs and the dense GPS L1 values kept: other systems, and GPS records with no
    L1 C/A value (the difference between the GPS records and the cells that hold a value)."""
    systems, counts = np.unique(letters, return_counts=True)
    out = {
        SYSTEM_NAMES.get(chr(c), f"system {chr(c)!r}"): int(n)
        for c, n in zip(systems, counts, strict=True)
        if chr(c) != "G"
    }
    n_gps = int(counts[systems == ord("G")].sum())
    without_l1 = n_gps - int(np.any([np.isfinite(v) for v in values], axis=0).sum())
    if without_l1:
        out[GPS_WITHOUT_L1] = without_l1
    return out


def _v2_record_systems(data: bytes, header: ObsHeader, path: Path) -> np.ndarray:
    """The system letter (uint8; ``G`` for a blank one) of every satellite record in the data epochs
    (flags 0 and 1) of a RINEX 2 body, from the epoch lines' satellite lists. Other epochs (events,
    header records, cycle slips) are stepped over by their counts."""
    lines = data[header.body_offset :].decode("ascii", errors="replace").splitlines()
    per_record = -(-len(header.obs_types.get("*", ())) // 5)  # five observations per line
    letters: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        if not line.strip():
            i += 1
            continue
        try:  # a blank flag or count is 0
            flag, n = (int(line[a:b].strip() or 0) for a, b in ((28, 29), (29, 32)))
        except ValueError:
            raise DataError(f"unreadable epoch line {line!r}", path, row=header.n_lines + 1 + i) from None
        if 2 <= flag <= 5:  # n header or event lines follow
            i += 1 + n
            continue
        n_list_lines = -(-n // 12)
        sats = "".join(lines[i + k][32:68] for k in range(n_list_lines) if i + k < len(lines))
        if flag <= 1:
            letters.extend(sats[3 * k].replace(" ", "G") for k in range(min(n, len(sats) // 3)))
        i += n_list_lines + n * per_record
    return np.frombuffer("".join(letters).encode("ascii"), dtype=np.uint8)


def _reject_obs_type_changes(body: _Lines, ep: np.ndarray, flag: np.ndarray, count: np.ndarray, path: Path):
    """Header records inside the body (event flags 2..5) must not redefine the observation types, which
    would change the column layout the vectorised parser relies on."""
    for i in np.flatnonzero((flag >= 2) & (flag <= 5)):
        for line in range(int(ep[i]) + 1, int(ep[i]) + 1 + int(count[i])):
            if "SYS / # / OBS TYPES" in body.text(line):
                raise DataError(
                    "observation types change inside the file (not supported)", path, row=body.row(line)
                )


def _parse_with_georinex(data: bytes, codes: tuple[str, ...], path: Path):
    """RINEX 2.11 through georinex: returns (t_gps_s, prn, [pr, dop, cn0])."""
    import georinex

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # georinex / xarray deprecation chatter
        try:
            ds = georinex.load(io.StringIO(data.decode("ascii", errors="replace")), use="G", meas=list(codes))
        except Exception as exc:  # georinex raises bare ValueError/IndexError on bad records
            raise DataError(f"georinex cannot read the file: {exc}", path) from exc
    if "time" not in ds.dims or ds.sizes.get("sv", 0) == 0:
        raise DataError("no GPS observations in the file", path)
    t = (ds["time"].values - np.datetime64("1980-01-06T00:00:00")) / np.timedelta64(1, "ns") * 1e-9
    prn = np.array([int(s[1:]) for s in ds["sv"].values], dtype=np.int64)
    order = np.argsort(prn)
    values = [
        ds[c].values[:, order].astype(np.float64) if c in ds else np.full((t.size, prn.size), np.nan)
        for c in codes
    ]
    return t.astype(np.float64), prn[order], values
