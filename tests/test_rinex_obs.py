"""RINEX observation reader: the vectorised RINEX 3 parser against georinex on a real file, the other
input forms (gzip, Hatanaka, RINEX 2.11), the cache, and the errors for bad files."""

from __future__ import annotations

import gzip
import warnings
from pathlib import Path

import georinex
import hatanaka
import numpy as np
import pytest

from dr_fg.errors import DataError
from dr_fg.gnss.time import calendar
from dr_fg.io import rinex_obs
from dr_fg.io.rinex_obs import read_obs

ESBC_APPROX = np.array([3582105.2910, 532589.7313, 5232754.8054])


@pytest.fixture(autouse=True)
def _tmp_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("DR_FG_CACHE_DIR", str(tmp_path / "cache"))


@pytest.fixture(scope="module")
def esbc_text(esbc_obs) -> str:
    return esbc_obs.read_text()


def _georinex_gps_l1(path: Path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = georinex.load(path, use="G", meas=["C1C", "D1C", "S1C"])
    t = (ds["time"].values - np.datetime64("1980-01-06")) / np.timedelta64(1, "us") * 1e-6
    prn = np.array([int(s[1:]) for s in ds["sv"].values])
    return t, prn, ds


def _same_values(a: np.ndarray, b: np.ndarray) -> bool:
    return np.array_equal(np.isnan(a), np.isnan(b)) and np.array_equal(a[~np.isnan(a)], b[~np.isnan(b)])


def _assert_same_obs(a, b) -> None:
    assert np.array_equal(a.prn, b.prn)
    np.testing.assert_allclose(a.t_gps_s, b.t_gps_s, rtol=0, atol=1e-6)
    for name in ("pseudorange_m", "doppler_hz", "cn0_dbhz"):
        assert _same_values(getattr(a, name), getattr(b, name)), name


def test_fast_reader_equals_georinex_on_esbc(esbc_obs):
    obs = read_obs(esbc_obs, use_cache=False)
    t, prn, ds = _georinex_gps_l1(esbc_obs)
    assert obs.t_gps_s.shape == (120,) and obs.prn.size == 13
    assert np.array_equal(obs.prn, prn)
    np.testing.assert_allclose(obs.t_gps_s, t, rtol=0, atol=1e-6)
    # 2020-06-25 00:00:00 GPST is GPS week 2111, day 4.
    assert obs.t_gps_s[0] == 2111 * 604800 + 4 * 86400
    np.testing.assert_array_equal(np.diff(obs.t_gps_s), 30.0)
    for ours, code in ((obs.pseudorange_m, "C1C"), (obs.doppler_hz, "D1C"), (obs.cn0_dbhz, "S1C")):
        assert _same_values(ours, ds[code].values), code
    assert np.isnan(obs.doppler_hz).any()  # the NaN pattern compared above is not trivial
    np.testing.assert_array_equal(obs.approx_position_ecef_m, ESBC_APPROX)
    assert obs.source == esbc_obs


def test_gzip_and_hatanaka_give_the_same_observations(esbc_obs, esbc_text, tmp_path):
    plain = read_obs(esbc_obs, use_cache=False)
    gz = tmp_path / "esbc.rnx.gz"
    gz.write_bytes(gzip.compress(esbc_text.encode()))
    crx = tmp_path / "esbc.crx"
    crx.write_text(hatanaka.rnx2crx(esbc_text))
    assert "CRINEX VERS" in crx.read_text().splitlines()[0]
    for path in (gz, crx):
        _assert_same_obs(read_obs(path, use_cache=False), plain)


def _rinex2_text(obs, n_epochs: int, glonass: int = 0) -> str:
    """A RINEX 2.11 rendering of the first epochs of ``obs`` (C1 D1 S1), for the georinex path; with
    ``glonass`` made-up GLONASS records in each epoch and, before the second epoch, an event epoch
    (flag 4) of two comment lines."""

    def h(content: str, label: str) -> str:
        return f"{content:<60}{label}"

    x, y, z = obs.approx_position_ecef_m
    system = "M (MIXED)" if glonass else "G (GPS)"
    lines = [
        h(f"     2.11           OBSERVATION DATA    {system}", "RINEX VERSION / TYPE"),
        h(f"{x:14.4f}{y:14.4f}{z:14.4f}", "APPROX POSITION XYZ"),
        h("     3    C1    D1    S1", "# / TYPES OF OBSERV"),
        h("  2020     6    25     0     0    0.0000000     GPS", "TIME OF FIRST OBS"),
        h("", "END OF HEADER"),
    ]
    yr, mo, d, hr, mi, s = calendar(obs.t_gps_s[:n_epochs])
    values = np.stack([obs.pseudorange_m, obs.doppler_hz, obs.cn0_dbhz], axis=-1)
    for e in range(n_epochs):
        cols = np.flatnonzero(np.isfinite(values[e]).any(axis=1))
        sats = "".join(f"G{obs.prn[c]:2d}" for c in cols) + "".join(f"R{k + 1:2d}" for k in range(glonass))
        when = f" {yr[e] % 100:02d} {mo[e]:2d} {d[e]:2d} {hr[e]:2d} {mi[e]:2d}{s[e]:11.7f}"
        if e == 1 and glonass:
            lines += [f"{when}  4  2", h("an event epoch", "COMMENT"), h("of two lines", "COMMENT")]
        lines.append(f"{when}  0{cols.size + glonass:3d}{sats[:36]}")
        lines += [" " * 32 + sats[k : k + 36] for k in range(36, len(sats), 36)]
        lines += [
            "".join(f"{v:14.3f}  " if np.isfinite(v) else " " * 16 for v in values[e, c]).rstrip()
            for c in cols
        ]
        lines += [f"{2.1e7 + k:14.3f}  {-1000.0:14.3f}  {45.0:14.3f}" for k in range(glonass)]
    return "\n".join(lines) + "\n"


def test_rinex2_goes_through_georinex(esbc_obs, tmp_path):
    v3 = read_obs(esbc_obs, use_cache=False)
    path = tmp_path / "esbc.20o"
    path.write_text(_rinex2_text(v3, 6))
    v2 = read_obs(path, use_cache=False)
    cols = np.searchsorted(v3.prn, v2.prn)
    assert np.array_equal(v3.prn[cols], v2.prn) and v2.prn.size >= 10
    np.testing.assert_array_equal(v2.t_gps_s, v3.t_gps_s[:6])
    for name in ("pseudorange_m", "doppler_hz", "cn0_dbhz"):
        assert _same_values(getattr(v2, name), getattr(v3, name)[:6][:, cols]), name
    np.testing.assert_array_equal(v2.approx_position_ecef_m, ESBC_APPROX)
    assert v2.records_not_read == {}


def test_rinex2_counts_the_other_systems_records(esbc_obs, tmp_path):
    """Five GLONASS records in each of 6 epochs, beside more than twelve GPS satellites (so the list
    continues on a second line), and an event epoch between the first two: 30 records not read, as
    georinex counts them too, and the GPS values as without them."""
    v3 = read_obs(esbc_obs, use_cache=False)
    path = tmp_path / "esbc.20o"
    path.write_text(_rinex2_text(v3, 6, glonass=5))
    v2 = read_obs(path, use_cache=False)
    assert v2.records_not_read == {"GLONASS": 30}
    # every system; georinex takes a median of no samples for GLONASS, which numpy may be set to raise on
    with warnings.catch_warnings(), np.errstate(invalid="ignore", divide="ignore"):
        warnings.simplefilter("ignore")
        ds = georinex.load(path)
    glonass = np.array([sv.startswith("R") for sv in ds["sv"].values])
    assert int(np.any([np.isfinite(ds[v].values[:, glonass]) for v in ds.data_vars], axis=0).sum()) == 30
    (tmp_path / "gps.20o").write_text(_rinex2_text(v3, 6))
    _assert_same_obs(v2, read_obs(tmp_path / "gps.20o", use_cache=False))


def test_the_records_not_read_are_counted_by_system(esbc_obs, esbc_text):
    """Against an independent count: the system letters that begin the body's record lines, and the
    GPS records in which georinex finds some observation but no L1 C/A value."""
    body = esbc_text.split("END OF HEADER", 1)[1].splitlines()[1:]
    letters = [line[0] for line in body if line and line[0] != ">"]
    names = {"R": "GLONASS", "E": "Galileo", "C": "BeiDou", "S": "SBAS"}
    expected = {names[c]: letters.count(c) for c in sorted(set(letters) - {"G"})}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = georinex.load(esbc_obs, use="G")
    any_value = np.any([np.isfinite(ds[v].values) for v in ds.data_vars], axis=0)
    l1 = np.any([np.isfinite(ds[v].values) for v in ("C1C", "D1C", "S1C")], axis=0)
    assert any_value.sum() == letters.count("G")  # georinex sees every GPS record
    expected["GPS without L1 C/A"] = int((any_value & ~l1).sum())
    obs = read_obs(esbc_obs, use_cache=False)
    assert obs.records_not_read == expected
    assert sum(expected.values()) > 3000 and expected["GPS without L1 C/A"] >= 1
    assert read_obs(esbc_obs).records_not_read == expected  # and the cache keeps them
    assert read_obs(esbc_obs).records_not_read == expected


def test_second_load_comes_from_the_cache(esbc_obs, tmp_path, monkeypatch):
    first = read_obs(esbc_obs)
    entries = list((tmp_path / "cache").glob("*.npz"))
    assert len(entries) == 1

    def no_parse(*_args, **_kwargs):
        raise AssertionError("parsed again although the content is cached")

    monkeypatch.setattr(rinex_obs, "_parse", no_parse)
    copy = tmp_path / "renamed.rnx"
    copy.write_bytes(esbc_obs.read_bytes())
    second = read_obs(copy)  # same content under another name: still a hit
    _assert_same_obs(second, first)
    np.testing.assert_array_equal(second.approx_position_ecef_m, first.approx_position_ecef_m)
    assert second.source == copy


def test_edited_file_is_parsed_again(esbc_text, tmp_path):
    path = tmp_path / "obs.rnx"
    path.write_text(esbc_text)
    before = read_obs(path)
    old = "G05  20947300.931"
    assert esbc_text.count(old) == 1
    path.write_text(esbc_text.replace(old, "G05  20947301.931"))
    after = read_obs(path)
    col = int(np.flatnonzero(before.prn == 5)[0])
    assert after.pseudorange_m[0, col] - before.pseudorange_m[0, col] == pytest.approx(1.0)
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 2


def _header_with(text: str, old: str, new: str) -> str:
    assert text.count(old) == 1, old
    return text.replace(old, new)


def test_moving_marker_or_zero_position_means_no_approx_position(esbc_text, tmp_path):
    moving = tmp_path / "moving.rnx"
    moving.write_text(_header_with(esbc_text, "GEODETIC            ", "GROUND_CRAFT        "))
    assert read_obs(moving, use_cache=False).approx_position_ecef_m is None
    zero = tmp_path / "zero.rnx"
    zero.write_text(
        _header_with(
            esbc_text,
            "  3582105.2910   532589.7313  5232754.8054",
            "        0.0000        0.0000        0.0000",
        )
    )
    assert read_obs(zero, use_cache=False).approx_position_ecef_m is None


def test_no_gps_doppler_is_an_error_naming_the_file(esbc_text, tmp_path):
    path = tmp_path / "nodoppler.rnx"
    gps_types = "G   18 C1C C1W C2L C2W C5Q D1C"
    path.write_text(_header_with(esbc_text, gps_types, gps_types.replace("D1C", "D1X")))
    with pytest.raises(DataError, match="Doppler") as err:
        read_obs(path, use_cache=False)
    assert err.value.path == path


def test_record_count_mismatch_names_row_and_epoch(esbc_text, tmp_path):
    lines = esbc_text.splitlines()
    i = lines.index("> 2020 06 25 00 01 00.0000000  0 43")
    lines[i] = "> 2020 06 25 00 01 00.0000000  0 42"
    path = tmp_path / "short.rnx"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match="announces 42 records") as err:
        read_obs(path, use_cache=False)
    assert err.value.row == i + 1 and err.value.epoch == 2 and err.value.path == path


def test_unreadable_value_names_its_row(esbc_text, tmp_path):
    lines = esbc_text.splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith("G07"))
    lines[i] = lines[i][:3] + "  21777x82.297" + lines[i][17:]
    path = tmp_path / "bad.rnx"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match="C1C") as err:
        read_obs(path, use_cache=False)
    assert err.value.row == i + 1


def test_event_records_are_skipped(esbc_obs, esbc_text, tmp_path):
    lines = esbc_text.splitlines()
    i = lines.index("> 2020 06 25 00 01 00.0000000  0 43")
    event = [">" + " " * 30 + "4  2", f"{'inserted comment':<60}COMMENT", f"{'another comment':<60}COMMENT"]
    path = tmp_path / "event.rnx"
    path.write_text("\n".join(lines[:i] + event + lines[i:]) + "\n")
    _assert_same_obs(read_obs(path, use_cache=False), read_obs(esbc_obs, use_cache=False))


def test_other_time_system_is_rejected(esbc_text, tmp_path):
    path = tmp_path / "glo.rnx"
    path.write_text(
        _header_with(
            esbc_text,
            "0.0000000     GPS         TIME OF FIRST OBS",
            "0.0000000     GLO         TIME OF FIRST OBS",
        )
    )
    with pytest.raises(DataError, match="GLO"):
        read_obs(path, use_cache=False)


def test_missing_file_and_non_rinex(tmp_path):
    with pytest.raises(DataError, match="cannot read") as err:
        read_obs(tmp_path / "absent.rnx", use_cache=False)
    assert err.value.path == tmp_path / "absent.rnx"
    junk = tmp_path / "junk.rnx"
    junk.write_text("not a RINEX file\n" * 20)
    with pytest.raises(DataError, match="END OF HEADER"):
        read_obs(junk, use_cache=False)


def test_satellite_twice_in_an_epoch_names_the_second_row(esbc_text, tmp_path):
    lines = esbc_text.splitlines()
    i = lines.index("> 2020 06 25 00 00 30.0000000  0 43")
    lines[i] = "> 2020 06 25 00 00 30.0000000  0 44"
    g = next(k for k in range(i + 1, len(lines)) if lines[k].startswith("G05"))
    lines.insert(g + 1, lines[g])
    path = tmp_path / "twice.rnx"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataError, match="G05 appears twice") as err:
        read_obs(path, use_cache=False)
    assert err.value.row == g + 2
