"""A simulated canyon drive whose GNSS antenna sits 1.3 m ahead of the rear axle: the staged method and
the joint graph model its velocity in the turns."""

from __future__ import annotations

import shutil
import tomllib

import pytest

from dr_fg.errors import ConfigError
from dr_fg.pipeline import Pipeline, RunConfig
from dr_fg.sim import simulate
from dr_fg.sim.scenarios import scenario

LEVER = (1.3, 0.0, 1.5)


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    return simulate(
        "shinjuku",
        tmp_path_factory.mktemp("lever") / "drive",
        seed=2,
        camera=False,
        antenna_lever_arm_m=LEVER,
    )


def test_the_simulator_writes_the_lever_arm_and_checks_it(drive):
    config = tomllib.loads((drive / "dataset.toml").read_text())
    assert config["gnss"]["antenna_lever_arm_m"] == list(LEVER)
    for bad in ((1.0, 2.0), ("a", "b", "c"), (0.0, 0.0, 11.0), (float("nan"), 0.0, 1.5)):
        with pytest.raises(ConfigError, match="antenna lever arm"):
            scenario("shinjuku", antenna_lever_arm_m=bad)


def test_staged_and_joint_methods_model_the_antenna(drive, tmp_path):
    """Seed 2 (measured): imu+gps-tc 0.122 m per 100 m and joint-novo 0.085 (the antenna over the axle:
    0.119 and 0.072; told it sits over the axle, 0.280). Before the antenna was modelled in the staged
    method imu+gps-tc was 0.295 (each wheel-scale estimate then in force from the first reference); with the
    raw yaw rate (its bias 0.59 deg/s) in the graph's lever-arm term joint-novo was 0.205."""
    run = Pipeline(drive, RunConfig.build(methods=("imu+gps-tc", "joint-novo"))).run(tmp_path / "a")
    errors = {m: v["error_per_100m_m"] for m, v in run.metrics["methods"].items()}
    assert errors["imu+gps-tc"] < 0.16
    assert errors["joint-novo"] < 0.11
    # the same drive told that its antenna sits over the axle: the turns' Doppler misleads the heading
    wrong = tmp_path / "wrong"
    shutil.copytree(drive, wrong)
    text = (wrong / "dataset.toml").read_text()
    (wrong / "dataset.toml").write_text(
        text.replace("    1.3,\n    0.0,\n    1.5,", "    0.0,\n    0.0,\n    1.5,")
    )
    assert tomllib.loads((wrong / "dataset.toml").read_text())["gnss"]["antenna_lever_arm_m"] == [
        0.0,
        0.0,
        1.5,
    ]
    off = Pipeline(wrong, RunConfig.build(methods=("imu+gps-tc",))).run(tmp_path / "b")
    assert off.metrics["methods"]["imu+gps-tc"]["error_per_100m_m"] > 0.25
