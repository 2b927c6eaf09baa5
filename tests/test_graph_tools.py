"""Small simulated drives shared by the joint-graph tests (camera off, generated once per session)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from dr_fg.io import load_drive
from dr_fg.io.containers import Drive
from dr_fg.products import GnssProducts, gnss_products
from dr_fg.sim import simulate


@dataclass(frozen=True)
class SimDrive:
    """A simulated drive with its GNSS products and the simulator's sensor truth."""

    path: Path
    drive: Drive
    gnss: GnssProducts
    truth: dict

    @property
    def true_scale(self) -> float:
        """The graph's wheel scale S (true speed / reported speed) implied by the simulator's truth."""
        return 1.0 / self.truth["wheel_scale"]

    @property
    def true_bias_radps(self) -> float:
        """Mean gyro bias of the drive, rad/s."""
        return float(np.radians(self.truth["gyro_bias_degps"]["mean"]))


def make_drive(folder: Path, scenario: str, *, seed: int, length_m: float) -> SimDrive:
    """Simulate (camera off), load and compute the GNSS products of one drive."""
    path = simulate(scenario, folder, seed=seed, length_m=length_m, camera=False)
    drive = load_drive(path)
    gnss = gnss_products(drive.gnss, drive.ephemerides, drive.origin)
    truth = json.loads((Path(path) / "truth" / "sensors.json").read_text())
    return SimDrive(Path(path), drive, gnss, truth)


@pytest.fixture(scope="session")
def open_sky(tmp_path_factory) -> SimDrive:
    """Open sky, 400 m, seed 2: moving 2.5-35 s, stopped until 43 s, moving to 65 s."""
    return make_drive(tmp_path_factory.mktemp("graph") / "open-sky", "open-sky", seed=2, length_m=400.0)


@pytest.fixture(scope="session")
def canyon(tmp_path_factory) -> SimDrive:
    """Shinjuku street canyon, 300 m, seed 5 (most epochs with fewer than 4 LOS satellites)."""
    return make_drive(tmp_path_factory.mktemp("graph") / "canyon", "shinjuku", seed=5, length_m=300.0)


def test_truth_scale_convention(open_sky):
    """sensors.json's wheel_scale is reported / true speed, so the graph's S = 1 / wheel_scale."""
    sensors = np.load(open_sky.path / "truth" / "sensors.npz")
    can = open_sky.drive.can
    true_speed = np.interp(can.t_s, sensors["t_gps_s"], sensors["speed_mps"])
    moving = true_speed > 2.0
    ratio = np.median(can.wheel_speed_mps[moving] / true_speed[moving])
    assert abs(ratio - open_sky.truth["wheel_scale"]) < 2e-3
