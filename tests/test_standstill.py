"""A standing car does not turn: the staged methods hold the calibrated yaw rate at zero over stops."""

from __future__ import annotations

import numpy as np
import pytest

from dr_fg.staged.dead_reckoning import calibrated_yaw_rate


def test_calibrated_rate_is_zero_where_the_car_stands_and_unchanged_elsewhere():
    rate = np.array([0.1, 0.2, -0.3, 0.4])
    bias = np.array([0.01, 0.01, 0.02, 0.02])
    still = np.array([False, True, True, False])
    out = calibrated_yaw_rate(rate, bias, 0.01, standstill=still)
    np.testing.assert_array_equal(out[still], 0.0)
    np.testing.assert_allclose(out[~still], 1.01 * (rate - bias)[~still], rtol=0, atol=1e-15)
    np.testing.assert_allclose(calibrated_yaw_rate(rate, bias, 0.01), 1.01 * (rate - bias), atol=1e-15)


@pytest.fixture(scope="module")
def drifting_bias_drive(tmp_path_factory):
    """The demo course without camera, its gyro bias stepping by +0.2 deg/s 15 s in (warming up), before
    its 9.5 s stop at a light: the growing-history fit lags such a step."""
    from dr_fg.sim import simulate

    path = simulate("shinjuku", tmp_path_factory.mktemp("still") / "drive", seed=0, camera=False)
    lines = (path / "can.csv").read_text().splitlines()
    t0 = float(lines[1].split(",")[0])
    out = [lines[0]]
    for line in lines[1:]:
        t, wheel, rate = line.split(",")
        step = np.radians(0.2) if float(t) - t0 >= 15.0 else 0.0
        out.append(f"{t},{wheel},{float(rate) + step:.9f}")
    (path / "can.csv").write_text("\n".join(out) + "\n")
    return path


def _run(path, hold: bool):
    from dr_fg.evaluate import reference_trajectory
    from dr_fg.io import load_drive
    from dr_fg.pipeline import METHODS, RunConfig, RunContext
    from dr_fg.products import gnss_products

    drive = load_drive(path)
    cfg = RunConfig.model_validate({"gyro_bias": {"hold_at_standstill": hold}})
    ctx = RunContext(drive, cfg, gnss_products(drive.gnss, drive.ephemerides, drive.origin))
    return ctx, METHODS["imu+gps-tc"](ctx).trajectory, reference_trajectory(drive.reference)


def test_a_stop_never_turns_the_dead_reckoned_heading(drifting_bias_drive):
    """Measured: without the hold the 9.5 s stop turned imu+gps-tc by 0.52 deg, and the drive scored
    0.142 m per 100 m (heading RMS 0.53 deg); with it 0.117 (0.39)."""
    from dr_fg.evaluate import evaluate_trajectory
    from dr_fg.staged.gyro_bias import standstill_mask

    ctx, held, ref = _run(drifting_bias_drive, hold=True)
    _, free, _ = _run(drifting_bias_drive, hold=False)
    can = ctx.drive.can
    still, held_mask = standstill_mask(can.t_s, can.wheel_speed_mps, 1.0), ctx.calibration().standstill
    # held: the standstill samples less the rare one whose noise takes it past the rate gate
    assert not np.any(held_mask & ~still) and held_mask.sum() >= still.sum() - 3
    # the longest held run in the stop at the light (20-29.5 s)
    stop = held_mask & (can.t_s - can.t_s[0] > 15.0) & (can.t_s - can.t_s[0] < 40.0)
    edges = np.flatnonzero(np.diff(np.r_[0, stop.astype(int), 0]))
    runs = edges.reshape(-1, 2)
    lo, hi = runs[np.argmax(runs[:, 1] - runs[:, 0])]
    ends = np.array([lo, hi - 1])
    assert (hi - lo) * 0.012 > 8.0

    def turned_deg(traj, k):
        yaw = np.unwrap(np.arctan2(traj.R_enu_body[:, 1, 0], traj.R_enu_body[:, 0, 0]))
        return np.degrees(np.interp(can.t_s[k], traj.t_s, yaw) @ [-1.0, 1.0])

    assert abs(turned_deg(ref, ends)) < 0.01  # the truth stands still
    assert turned_deg(held, ends) == pytest.approx(0.0, abs=1e-9)
    assert abs(turned_deg(free, ends)) > 0.3  # what the bias step left turned it by
    assert (
        evaluate_trajectory(held, ref)["error_per_100m_m"]
        < evaluate_trajectory(free, ref)["error_per_100m_m"]
    )
    assert ctx.calibration().diagnostics["standstill_held_s"] == pytest.approx(
        held_mask.sum() * 0.012, rel=0.05
    )
