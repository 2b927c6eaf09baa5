"""Online joint smoother on small simulated drives: calibration recovered, faults survived, batch better."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_graph_tools import canyon, open_sky  # noqa: F401  (session fixtures)

from dr_fg.errors import EstimationError
from dr_fg.evaluate import evaluate_trajectory, reference_trajectory
from dr_fg.frames import wrap_angle
from dr_fg.graph.batch import levenberg_marquardt
from dr_fg.graph.config import JointConfig
from dr_fg.graph.inputs import JointInputs
from dr_fg.graph.online import OnlineSmoother
from dr_fg.graph.result import NodeSeries, rejected_measurements

CONFIG = JointConfig()


def run(sim, gnss=None, config=CONFIG):
    inputs = JointInputs.from_drive(sim.drive, gnss or sim.gnss, p0_enu_m=np.zeros(3), camera=False)
    return OnlineSmoother(inputs, config).run()


def heading_error_deg(sim, traj, t_s):
    ref = reference_trajectory(sim.drive.reference)
    return np.degrees(wrap_angle(traj.yaw_at(t_s) - ref.yaw_at(t_s)))


@pytest.fixture(scope="module")
def open_sky_run(open_sky):  # noqa: F811
    return run(open_sky)


def test_recovers_wheel_scale_and_gyro_bias(open_sky, open_sky_run):  # noqa: F811
    series = NodeSeries.from_states(open_sky_run.node_t_s, open_sky_run.smoothed)
    late = open_sky_run.node_t_s > open_sky_run.node_t_s[0] + 30.0
    assert np.abs(series.wheel_scale[late] / open_sky.true_scale - 1.0).max() < 2e-3
    assert np.abs(series.gyro_bias_radps[late] - open_sky.true_bias_radps).max() < np.radians(0.01)
    assert np.abs(series.gyro_scale_correction[late]).max() < 2e-3  # the simulated gyro has no scale error
    metrics = evaluate_trajectory(series.trajectory, reference_trajectory(open_sky.drive.reference))
    assert metrics["error_per_100m_m"] < 0.1
    assert metrics["heading_rms_deg"] < 0.2


def test_filtered_pose_at_every_epoch(open_sky, open_sky_run):  # noqa: F811
    res = open_sky_run
    np.testing.assert_array_equal(res.filtered_t_s, open_sky.gnss.t_gps_s)
    assert res.update_s.shape == res.filtered_t_s.shape
    # The filtered heading, once initialised and moving, is within a degree of the truth.
    t = res.filtered_t_s[res.filtered_t_s > res.heading_init.t_end_s]
    yaw = np.arctan2(res.filtered_R_enu_body[:, 1, 0], res.filtered_R_enu_body[:, 0, 0])
    ref = reference_trajectory(open_sky.drive.reference)
    err = np.degrees(wrap_angle(np.interp(t, res.filtered_t_s, yaw) - ref.yaw_at(t)))
    assert np.abs(err).max() < 1.0


def test_outage_then_nlos_burst(open_sky):  # noqa: F811
    """20 s without any Doppler while driving, then 3 s with four satellites biased by +-3 m/s."""
    g = open_sky.gnss
    t = g.t_gps_s - g.t_gps_s[0]
    prr = g.prr_mps.copy()
    outage = (t >= 9.0) & (t < 29.0)
    prr[outage] = np.nan
    burst = (t >= 29.0) & (t < 32.0)
    tracked = np.isfinite(prr[burst]).sum(0)
    cols = np.argsort(-tracked)[:4]
    biased = np.zeros(prr.shape, dtype=bool)
    biased[np.ix_(burst, cols)] = np.isfinite(prr[np.ix_(burst, cols)])
    prr[np.ix_(burst, cols)] += np.array([3.0, -3.0, 3.0, -3.0])
    faulty = dataclasses.replace(g, prr_mps=prr)

    res = run(open_sky, faulty)
    assert res.counts["n_epochs_without_satellites"] == int(outage.sum())
    series = NodeSeries.from_states(res.node_t_s, res.smoothed)
    t_nodes = res.node_t_s - g.t_gps_s[0]
    after = res.node_t_s[(t_nodes > 34.0) & (t_nodes < 64.0)]
    assert np.abs(heading_error_deg(open_sky, series.trajectory, after)).max() < 0.5
    rejected = rejected_measurements(res.doppler, series, prr.shape, res.rejection_weight)
    assert rejected[biased].mean() > 0.9
    # The filtered heading too is back within half a degree 3 s after the burst.
    ft = res.filtered_t_s[(res.filtered_t_s - g.t_gps_s[0] > 35.0) & (res.filtered_t_s - g.t_gps_s[0] < 64.0)]
    yaw = np.arctan2(res.filtered_R_enu_body[:, 1, 0], res.filtered_R_enu_body[:, 0, 0])
    ref = reference_trajectory(open_sky.drive.reference)
    err = np.degrees(wrap_angle(np.interp(ft, res.filtered_t_s, np.unwrap(yaw)) - ref.yaw_at(ft)))
    assert np.abs(err).max() < 0.5


def test_batch_is_not_worse_than_online(canyon):  # noqa: F811
    res = run(canyon)
    ref = reference_trajectory(canyon.drive.reference)
    online = evaluate_trajectory(NodeSeries.from_states(res.node_t_s, res.smoothed).trajectory, ref)
    lm = levenberg_marquardt(res.batch_graph(), res.values, CONFIG.batch)
    batch = evaluate_trajectory(
        NodeSeries.from_values(res.node_t_s, res.node_segment, lm.values).trajectory, ref
    )
    assert batch["error_per_100m_m"] <= online["error_per_100m_m"]
    assert batch["heading_rms_deg"] <= online["heading_rms_deg"]
    assert online["heading_rms_deg"] < 0.5


def test_never_moving_drive_raises(open_sky):  # noqa: F811
    inputs = JointInputs.from_drive(open_sky.drive, open_sky.gnss, p0_enu_m=np.zeros(3), camera=False)
    parked = dataclasses.replace(inputs, wheel_speed_mps=np.zeros_like(inputs.wheel_speed_mps))
    with pytest.raises(EstimationError, match="never moves"):
        OnlineSmoother(parked, CONFIG).run()


def test_recovers_a_gyro_scale_error(open_sky):  # noqa: F811
    """The same drive with the yaw rate read 1 % high (bias included): the graph's gyro scale correction
    converges to 1/1.01 - 1 once the turns have been driven, and the trajectory stays as good."""
    inputs = JointInputs.from_drive(open_sky.drive, open_sky.gnss, p0_enu_m=np.zeros(3), camera=False)
    scaled = dataclasses.replace(inputs, yaw_rate_radps=1.01 * inputs.yaw_rate_radps)
    res = OnlineSmoother(scaled, CONFIG).run()
    series = NodeSeries.from_states(res.node_t_s, res.smoothed)
    assert abs(series.gyro_scale_correction[-1] - (1 / 1.01 - 1)) < 2e-3
    metrics = evaluate_trajectory(series.trajectory, reference_trajectory(open_sky.drive.reference))
    assert metrics["error_per_100m_m"] < 0.1
    assert metrics["heading_rms_deg"] < 0.2
