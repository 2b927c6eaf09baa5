"""The library's ``imu+gps-tc`` against a minimal implementation written from the paper alone
(:mod:`minimal_imu_gps_tc`), on simulated canyon drives without camera."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from minimal_imu_gps_tc import (
    MIN_ONLINE_REFERENCES,
    NoTcHeading,
    TooFewReferences,
    calibrate,
    calibrate_online,
    corrected_dead_reckoning,
    fits_to,
    minimal_imu_gps_tc,
    references,
)

from dr_fg.evaluate import evaluate_trajectory, reference_trajectory
from dr_fg.io import load_drive
from dr_fg.pipeline import Pipeline, RunConfig
from dr_fg.products import gnss_products
from dr_fg.sim import simulate


@pytest.fixture(scope="module", params=[0, 8])
def drive_and_run(request, tmp_path_factory):
    root = tmp_path_factory.mktemp(f"crosscheck{request.param}")
    path = simulate("shinjuku", root / "drive", seed=request.param, camera=False)
    run = Pipeline(path, RunConfig.build(methods=("imu+gps-tc",))).run(root / "results")
    return path, run


@pytest.fixture(scope="module")
def loaded(drive_and_run):
    """The drive of ``drive_and_run`` and its GNSS products, loaded once per seed."""
    path, _ = drive_and_run
    drive = load_drive(path)
    return drive, gnss_products(drive.gnss, drive.ephemerides, drive.origin)


def test_the_minimal_implementation_is_a_fair_one(drive_and_run, loaded):
    """Its batch calibration recovers the simulated sensor errors, as the library's does."""
    path, _ = drive_and_run
    drive, gnss = loaded
    truth = json.loads((path / "truth" / "sensors.json").read_text())
    scale, bias = calibrate(drive, gnss)
    assert scale == pytest.approx(1.0 / truth["wheel_scale"], rel=5e-3)
    assert np.degrees(bias) == pytest.approx(truth["gyro_bias_degps"]["mean"], abs=0.05)


def test_the_online_calibration_grows_its_history_and_ends_at_the_batch_fit(loaded):
    """Over a growing history: the fit in force at the last CAN time is the one over every reference,
    i.e. the batch fit; up to the tenth reference the fit over the first ten holds; halfway, the fit
    over the references so far; and the scale changes only at reference times."""
    drive, gnss = loaded
    scale, bias = calibrate_online(drive, gnss)
    assert scale.shape == bias.shape == drive.can.t_s.shape
    assert (scale[-1], bias[-1]) == pytest.approx(calibrate(drive, gnss), rel=1e-9)
    refs = references(drive, gnss)
    t_ref, n = refs[0], MIN_ONLINE_REFERENCES
    before = drive.can.t_s < t_ref[n - 1]
    assert before.any()
    assert np.all(scale[before] == fits_to(*(x[:n] for x in refs))[0])
    half = t_ref.size // 2
    at = int(np.searchsorted(drive.can.t_s, t_ref[half], side="right"))  # the first CAN time after it
    assert (scale[at], bias[at]) == pytest.approx(fits_to(*(x[: half + 1] for x in refs)), rel=1e-12)
    assert np.count_nonzero(np.diff(scale)) <= t_ref.size - n


@pytest.mark.parametrize("calibration", ["online", "batch"])
def test_imu_gps_tc_is_no_worse_than_the_minimal_implementation(drive_and_run, loaded, calibration):
    """Measured, error per 100 m (heading RMS): seed 0 library 0.074 m (0.09 deg), minimal calibrated
    online as the method is 0.534 (3.61), over the whole drive in one batch 0.240 (0.30); seed 8 0.264
    (0.30) against 0.294 (0.44) and 0.270 (0.33); with the 2 s TC window the library's seed 8 is 0.303. The
    minimal one accepts TC headings that the library's ambiguity, sigma and reliability tests refuse."""
    _, run = drive_and_run
    drive, gnss = loaded
    minimal, _ = minimal_imu_gps_tc(drive, gnss, gnss.rx.first_fix_enu_m(drive.origin), calibration)
    theirs = evaluate_trajectory(minimal, reference_trajectory(drive.reference))
    ours = run.metrics["methods"]["imu+gps-tc"]
    assert ours["error_per_100m_m"] <= theirs["error_per_100m_m"]
    assert ours["heading_rms_deg"] <= theirs["heading_rms_deg"]


def test_the_minimal_implementation_refuses_a_drive_without_tc_headings(loaded):
    """With no accepted TC heading it has nothing to correct with, and says so (simulated seed 47 has
    none; it raised an IndexError before), rather than dead-reckoning from an unknown heading."""
    drive, gnss = loaded
    none = np.full(gnss.t_gps_s.size, np.nan)
    with pytest.raises(NoTcHeading, match="no TC heading"):
        corrected_dead_reckoning(drive, gnss, 1.0, 0.0, none, np.zeros(3))


def test_the_tc_refined_wheel_scale_betters_the_paper_s(drive_and_run, tmp_path):
    """``[wheel_scale] refine_with_tc``: the accepted TC windows' scale errors refine the wheel scale.
    Measured: seed 0 0.074 -> 0.072 m per 100 m (scale +0.021 % -> +0.041 % off the simulated one),
    seed 8 0.264 -> 0.213 (+0.083 % -> +0.051 %), so seed 8 leaves the minimal implementation's 0.270
    further behind."""
    path, run = drive_and_run
    cfg = RunConfig.build(methods=("imu+gps-tc",), wheel_scale={"refine_with_tc": True})
    refined = Pipeline(path, cfg).run(tmp_path)
    cal = refined.metrics["calibration"]
    truth = json.loads((path / "truth" / "sensors.json").read_text())
    assert cal["wheel_scale_tc"] == pytest.approx(1.0 / truth["wheel_scale"], rel=1e-3)
    assert cal["wheel_scale_tc_windows"] > 1000
    assert cal["wheel_scale"] == run.metrics["calibration"]["wheel_scale"]  # the paper's fit, as before
    ours, before = (r.metrics["methods"]["imu+gps-tc"]["error_per_100m_m"] for r in (refined, run))
    assert ours < before


def test_more_tc_passes_find_the_scale_that_the_paper_s_fit_could_not(drive_and_run, tmp_path):
    """With no conventional reference (the paper's fit switched off by an impossible minimum speed) the
    CAN speed is 3.7 % (seed 0) and 3.8 % (seed 8) off. Each TC pass holds eps to a prior about the
    scale it is given, so one pass keeps part of that; ``tc_passes = 3`` refines the refined scale.
    Measured: seed 0 -1.003 % -> -0.096 % (1.759 -> 1.039 m per 100 m), seed 8 -0.874 % -> -0.034 %
    (1.211 -> 0.621)."""
    path, _ = drive_and_run
    truth = 1.0 / json.loads((path / "truth" / "sensors.json").read_text())["wheel_scale"]
    runs = {}
    for passes in (1, 3):
        settings = {"refine_with_tc": True, "min_speed_mps": 1000.0, "tc_passes": passes}
        cfg = RunConfig.build(methods=("imu+gps-tc",), wheel_scale=settings)
        runs[passes] = Pipeline(path, cfg).run(tmp_path / str(passes)).metrics
    assert isinstance(runs[1]["calibration"]["wheel_scale"], str)  # the paper's fit found nothing
    off = {n: abs(r["calibration"]["wheel_scale_tc"] / truth - 1.0) for n, r in runs.items()}
    assert runs[3]["calibration"]["wheel_scale_tc_passes"] == 3
    assert off[3] < 1.5e-3 and off[3] < off[1] / 5
    errors = {n: r["methods"]["imu+gps-tc"]["error_per_100m_m"] for n, r in runs.items()}
    assert errors[3] < errors[1]


def test_the_minimal_implementation_refuses_a_drive_without_references(loaded):
    """With too few conventional fixes to calibrate with, either calibration says so rather than fit
    what it cannot: over one reference the gyro bias's line fit is underdetermined, and numpy's least
    squares quietly gave a bias of 0."""
    drive, gnss = loaded
    v = gnss.velocity
    few = v.valid & (np.cumsum(v.valid) <= 1)  # one valid fix: enough for neither fit
    starved = replace(gnss, velocity=replace(v, valid=few))
    with pytest.raises(TooFewReferences, match="fewer than the 2"):
        calibrate(drive, starved)
    with pytest.raises(TooFewReferences, match="fewer than the 10"):
        calibrate_online(drive, starved)
