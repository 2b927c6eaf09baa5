"""Shared fixtures: the real recordings in ../shared/data, skipped with a reason where absent."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def shared_path(*parts: str) -> Path:
    """Path below ``../shared/data``; skips the calling test when that file is not there."""
    p = SHARED_DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"real recording {p} is not present (it ships beside the repository, not in it)")
    return p


def rav4_speeds() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The comma2k19 RAV4 segment's CAN speed (times s, m/s) and its post-processed reference speed
    (times s, |velocity| m/s), on the segment's own time base."""
    folder = shared_path("drives", "comma2k19_rav4_segment")
    t_can = np.load(folder / "processed_log" / "CAN" / "speed" / "t")
    can = np.load(folder / "processed_log" / "CAN" / "speed" / "value")[:, 0]
    t_ref = np.load(folder / "global_pose" / "frame_times")
    speed = np.linalg.norm(np.load(folder / "global_pose" / "frame_velocities"), axis=1)
    return t_can, can, t_ref, speed


@pytest.fixture(scope="session")
def esbc_obs() -> Path:
    return shared_path("gnss", "esbc00dnk_2020177", "ESBC00DNK_R_20201770000_01D_30S_MO_first1h.rnx")


@pytest.fixture(scope="session")
def esbc_nav() -> Path:
    return shared_path("gnss", "esbc00dnk_2020177", "ESBC00DNK_R_20201770000_01D_MN.rnx.gz")


@pytest.fixture(scope="session")
def adis_drive():
    """The rtklibexplorer car drive: ADIS16465 yaw rate at 100 Hz (its z axis points up: mounted turned
    180 deg about x and z from forward-right-down) on the IMU's own clock mapped linearly onto the GPST
    span of its time tag, and the RTK velocity's course at 4 Hz (fixed solutions above 3 m/s)."""
    folder = shared_path("drives", "rtklibexplorer_drive_0708")
    imu = np.loadtxt(folder / "imu_1934.csv", delimiter=",")
    tick = imu[:, 6]
    start_s = 19 * 3600 + 34 * 60 + 21.854  # GPST second of the day at the first tick
    t_imu = start_s + (tick - tick[0]) / (tick[-1] - tick[0]) * 548.731
    rows = [line.split() for line in (folder / "gnss_1934_sf.pos").read_text().splitlines()]
    rows = [r for r in rows if r and not r[0].startswith("%")]
    hms = np.array([[float(x) for x in r[1].split(":")] for r in rows])
    t_rtk = hms @ [3600.0, 60.0, 1.0]
    quality = np.array([float(r[5]) for r in rows])
    vn, ve = (np.array([float(r[k]) for r in rows]) for k in (15, 16))
    ok = (quality == 1) & (np.hypot(vn, ve) > 3.0)
    return t_imu, np.radians(imu[:, 5]), t_rtk[ok], np.arctan2(vn, ve)[ok], np.hypot(vn, ve)[ok]


@pytest.fixture(autouse=True, scope="session")
def _private_cache(tmp_path_factory):
    """Keep the parsed-observation cache and generated drives out of the user's cache folder."""
    import os

    old = os.environ.get("DR_FG_CACHE_DIR")
    os.environ["DR_FG_CACHE_DIR"] = str(tmp_path_factory.mktemp("dr-fg-cache"))
    yield
    if old is None:
        os.environ.pop("DR_FG_CACHE_DIR", None)
    else:
        os.environ["DR_FG_CACHE_DIR"] = old
