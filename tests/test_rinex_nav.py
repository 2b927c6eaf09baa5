"""RINEX navigation reader: every GPS record of the real mixed file against georinex; RINEX 2; errors."""

from __future__ import annotations

import gzip
import warnings

import georinex
import numpy as np
import pytest

from dr_fg.errors import DataError
from dr_fg.gnss.time import calendar
from dr_fg.io.containers import EPHEMERIS_FIELDS
from dr_fg.io.rinex_nav import read_nav

GEORINEX_NAMES = {
    "af0_s": "SVclockBias",
    "af1": "SVclockDrift",
    "af2_per_s": "SVclockDriftRate",
    "iode": "IODE",
    "crs_m": "Crs",
    "delta_n_radps": "DeltaN",
    "m0_rad": "M0",
    "cuc_rad": "Cuc",
    "e": "Eccentricity",
    "cus_rad": "Cus",
    "sqrt_a_sqrtm": "sqrtA",
    "cic_rad": "Cic",
    "omega0_rad": "Omega0",
    "cis_rad": "Cis",
    "i0_rad": "Io",
    "crc_m": "Crc",
    "omega_rad": "omega",
    "omega_dot_radps": "OmegaDot",
    "idot_radps": "IDOT",
    "health": "health",
    "tgd_s": "TGD",
}


@pytest.fixture(scope="module")
def esbc_eph(esbc_nav):
    return read_nav(esbc_nav)


def test_every_gps_record_matches_georinex(esbc_nav, esbc_eph):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = georinex.load(esbc_nav, use="G")
    t = (ds["time"].values - np.datetime64("1980-01-06")) / np.timedelta64(1, "s")
    it = np.searchsorted(t, esbc_eph.toc_s)
    assert np.array_equal(t[it], esbc_eph.toc_s)
    sv = [f"G{p:02d}" for p in esbc_eph.prn]
    js = np.array([list(ds["sv"].values).index(s) for s in sv])
    assert esbc_eph.n_records == int(np.isfinite(ds["SVclockBias"].values).sum()) == 257
    for ours, theirs in GEORINEX_NAMES.items():
        np.testing.assert_array_equal(getattr(esbc_eph, ours), ds[theirs].values[it, js], err_msg=ours)
    toe = ds["GPSWeek"].values[it, js] * 604800.0 + ds["Toe"].values[it, js]
    np.testing.assert_array_equal(esbc_eph.toe_s, toe)
    # The first hour of 2020-06-25 (GPS week 2111) is covered by records with toe at 00:00.
    assert np.any(esbc_eph.toe_s == 2111 * 604800 + 4 * 86400)
    assert esbc_eph.source == esbc_nav


def _d19(v: float) -> str:
    return f"{v:19.12E}".replace("E", "D")


def _rinex2_nav_text(eph, rows: np.ndarray) -> str:
    """A RINEX 2.11 GPS navigation rendering of some records (D exponents, 2-digit years)."""
    lines = [f"{'     2.11           N: GPS NAV DATA':<60}RINEX VERSION / TYPE", f"{'':<60}END OF HEADER"]
    y, mo, d, h, mi, s = calendar(eph.toc_s[rows])
    week = np.floor(eph.toe_s[rows] / 604800.0)
    for k, i in enumerate(rows):
        lines.append(
            f"{eph.prn[i]:2d} {y[k] % 100:02d} {mo[k]:2d} {d[k]:2d} {h[k]:2d} {mi[k]:2d}{s[k]:5.1f}"
            + "".join(_d19(v) for v in (eph.af0_s[i], eph.af1[i], eph.af2_per_s[i]))
        )
        orbit = (
            (eph.iode[i], eph.crs_m[i], eph.delta_n_radps[i], eph.m0_rad[i]),
            (eph.cuc_rad[i], eph.e[i], eph.cus_rad[i], eph.sqrt_a_sqrtm[i]),
            (eph.toe_s[i] - week[k] * 604800.0, eph.cic_rad[i], eph.omega0_rad[i], eph.cis_rad[i]),
            (eph.i0_rad[i], eph.crc_m[i], eph.omega_rad[i], eph.omega_dot_radps[i]),
            (eph.idot_radps[i], 1.0, week[k], 0.0),
            (2.0, eph.health[i], eph.tgd_s[i], eph.iode[i]),
            (eph.toe_s[i] - week[k] * 604800.0 - 30.0, 4.0),
        )
        lines += ["   " + "".join(_d19(float(v)) for v in row) for row in orbit]
    return "\n".join(lines) + "\n"


def test_rinex2_gz_nav(esbc_eph, tmp_path):
    rows = np.array([0, 5, 17, 100, 256])
    path = tmp_path / "brdc1770.20n.gz"
    path.write_bytes(gzip.compress(_rinex2_nav_text(esbc_eph, rows).encode()))
    eph = read_nav(path)
    np.testing.assert_array_equal(eph.prn, esbc_eph.prn[rows])
    for name in EPHEMERIS_FIELDS:
        np.testing.assert_array_equal(getattr(eph, name), getattr(esbc_eph, name)[rows], err_msg=name)


def test_glonass_nav_is_rejected(tmp_path):
    path = tmp_path / "glo.rnx"
    path.write_text(
        f"{'     3.04           N: GNSS NAV DATA    R: GLONASS':<60}RINEX VERSION / TYPE\n"
        f"{'':<60}END OF HEADER\n"
    )
    with pytest.raises(DataError, match="GPS or mixed") as err:
        read_nav(path)
    assert err.value.path == path and err.value.row == 1


def test_truncated_record_names_its_row(esbc_nav, tmp_path):
    lines = gzip.decompress(esbc_nav.read_bytes()).decode().splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith("G13"))
    path = tmp_path / "cut.rnx"
    path.write_text("\n".join(lines[: i + 4] + lines[i + 8 :]) + "\n")
    with pytest.raises(DataError, match="fewer than 8 lines") as err:
        read_nav(path)
    assert err.value.row == i + 1


def test_blank_required_value_names_its_row(esbc_nav, tmp_path):
    lines = gzip.decompress(esbc_nav.read_bytes()).decode().splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith("G13"))
    lines[i + 3] = lines[i + 3][:4] + " " * 19 + lines[i + 3][23:]  # toe
    path = tmp_path / "blank.rnx"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match="toe_sow") as err:
        read_nav(path)
    assert err.value.row == i + 4


def test_no_gps_records(tmp_path):
    path = tmp_path / "empty.rnx"
    path.write_text(
        f"{'     3.04           N: GNSS NAV DATA    M: MIXED':<60}RINEX VERSION / TYPE\n"
        f"{'':<60}END OF HEADER\n"
    )
    with pytest.raises(DataError, match="no GPS ephemeris"):
        read_nav(path)
