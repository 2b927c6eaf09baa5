"""Gaps in the CAN log: found, reported by ``dr-fg info`` and in every run's metrics, never bridged
silently."""

from __future__ import annotations

import numpy as np
import pytest

from dr_fg.io.containers import CanLog


def log(t):
    t = np.asarray(t, dtype=float)
    return CanLog(t, np.full(t.size, 5.0), np.zeros(t.size))


def test_gaps_are_the_spacings_beyond_five_periods_and_at_least_a_tenth_of_a_second():
    t = np.arange(0.0, 10.0, 0.012)
    t = np.concatenate([t[t < 3.0], t[t >= 6.0]])  # 3 s missing
    can = log(t)
    assert can.gap_threshold_s() == 0.1
    gaps = can.gaps()
    assert gaps.shape == (1, 2)
    assert gaps[0] == pytest.approx([t[t < 3.0][-1], t[t >= 6.0][0]])
    # a 10 Hz log: five periods, 0.5 s
    slow = log(np.r_[np.arange(0.0, 5.0, 0.1), np.arange(5.3, 8.0, 0.1)])
    assert slow.gap_threshold_s() == pytest.approx(0.5) and slow.gaps().shape == (0, 2)
    assert log(np.r_[np.arange(0.0, 5.0, 0.1), np.arange(5.5, 8.0, 0.1)]).gaps().shape == (1, 2)
    assert log(np.arange(0.0, 5.0, 0.01)).gaps().shape == (0, 2)


def test_a_run_reports_a_gap_in_a_turn_and_the_graph_holds_loosely_across_it(tmp_path):
    """The demo course without camera, 3 s of CAN cut out of its first turn: the run counts it.
    Measured: imu+gps-tc 0.603 m per 100 m (0.074 with the whole log; with each wheel-scale estimate in
    force from the first reference 0.608, and 1.175 before TC windows that span the gap were refused,
    1.152 before the correction restarted after it, 0.930 before the step across it took the mean
    offset); joint-novo 0.598 (0.042), and
    5.976 when its motion factors held the interpolated integrals as tightly as real ones and its
    Doppler factors took the interpolated wheel speed."""
    from dr_fg.io import load_drive
    from dr_fg.pipeline import Pipeline, RunConfig
    from dr_fg.sim import simulate
    from dr_fg.summary import summarize_drive

    path = simulate("shinjuku", tmp_path / "drive", seed=0, camera=False)
    lines = (path / "can.csv").read_text().splitlines()
    t0 = float(lines[1].split(",")[0])
    kept = [line for line in lines[1:] if not 33.0 <= float(line.split(",")[0]) - t0 < 36.0]
    (path / "can.csv").write_text("\n".join([lines[0], *kept]) + "\n")
    assert summarize_drive(load_drive(path))["can gaps"].startswith("1 longer than 0.10 s, 3.01 s in all")
    metrics = (
        Pipeline(path, RunConfig.build(methods=("imu+gps-tc", "joint-novo"))).run(tmp_path / "out").metrics
    )
    assert metrics["methods"]["joint-novo"]["error_per_100m_m"] < 1.0
    assert metrics["diagnostics"]["joint-novo"]["n_epochs_in_can_gaps"] == 60  # 3 s at 20 Hz
    assert metrics["tc_reasons"]["CAN_GAP"] > 60  # the gap and one TC window after it
    gaps = metrics["can_gaps"]
    assert gaps["count"] == 1 and gaps["longest_s"] == pytest.approx(3.012, abs=1e-3)
    assert gaps["longest_start_t_s"] == pytest.approx(t0 + 32.988, abs=1e-3)


def test_after_a_long_gap_through_a_turn_the_graph_takes_its_heading_again_from_the_doppler(tmp_path):
    """5 s of CAN cut out of the demo course's first turn (camera-less): the gyro only interpolates
    across the gap, so the propagated heading misses most of the turn (84 deg), and the robust Doppler
    factors then rejected the measurements that would correct it: joint-novo 73.7 m per 100 m, never
    recovering. Re-initialised from the window after the gap (``[graph.heading_init] after_gaps``,
    the start's search), measured 1.202 (imu+gps-tc 1.749)."""
    from dr_fg.pipeline import Pipeline, RunConfig
    from dr_fg.sim import simulate

    path = simulate("shinjuku", tmp_path / "drive", seed=0, camera=False)
    lines = (path / "can.csv").read_text().splitlines()
    t0 = float(lines[1].split(",")[0])
    kept = [line for line in lines[1:] if not 33.0 <= float(line.split(",")[0]) - t0 < 38.0]
    (path / "can.csv").write_text("\n".join([lines[0], *kept]) + "\n")
    runs = {}
    for name, after in (("again", True), ("propagated", False)):
        cfg = RunConfig.model_validate(
            {"methods": ["joint-novo"], "graph": {"heading_init": {"after_gaps": after}}}
        )
        runs[name] = Pipeline(path, cfg).run(tmp_path / name).metrics
    again, propagated = (runs[n]["methods"]["joint-novo"] for n in ("again", "propagated"))
    assert again["error_per_100m_m"] < 2.0 and again["heading_rms_deg"] < 2.0  # measured 1.202, 1.68
    assert propagated["error_per_100m_m"] > 20.0  # measured 73.7
    assert runs["again"]["diagnostics"]["joint-novo"]["n_headings_after_can_gaps"] == 1
    assert runs["propagated"]["diagnostics"]["joint-novo"]["n_headings_after_can_gaps"] == 0


def test_the_graph_knows_how_much_of_each_interval_lies_in_a_gap():
    """CanIntegrals against a direct sum over the gaps; inside a gap only interpolation is left."""
    from types import SimpleNamespace

    from dr_fg.graph.inputs import CanIntegrals

    ct = np.r_[np.arange(0.0, 3.0, 0.01), np.arange(4.5, 6.0, 0.01), np.arange(6.4, 9.0, 0.01)]
    inputs = SimpleNamespace(
        can_t_s=ct, wheel_speed_mps=np.full(ct.size, 5.0), yaw_rate_radps=np.zeros(ct.size)
    )
    t = np.array([0.5, 3.5, 5.0, 6.2, 8.0])
    can = CanIntegrals.at(inputs, t)
    g = [(ct[ct < 3.0][-1], 4.5), (ct[ct < 6.0][-1], 6.4)]
    direct = [sum(min(max(x - a, 0.0), b - a) for a, b in g) for x in t]
    assert can.unobserved_s == pytest.approx(direct, abs=1e-12)
    assert can.in_gap.tolist() == [False, True, False, True, False]


def test_motion_factors_over_a_gap_are_loose_and_never_a_standstill():
    import math

    import gtsam

    from dr_fg.graph.builder import FactorBuilder
    from dr_fg.graph.config import JointConfig

    cfg = JointConfig()
    mc = cfg.motion
    b = FactorBuilder(None, None, cfg)
    seen = b.motion(0, 1, 0, 0.05, 0.3, 0.3, 0.01)
    blind = b.motion(0, 1, 0, 0.05, 0.3, 0.3, 0.01, unobserved_s=0.05)
    turn = mc.gap_yaw_rate_sigma_radps * 0.05
    yaw0, yaw1 = seen[1].noiseModel().sigmas()[0], blind[1].noiseModel().sigmas()[0]
    assert yaw1 == pytest.approx(math.hypot(yaw0, turn), rel=1e-12)
    fwd0, lat0, _ = seen[2].noiseModel().sigmas()
    fwd1, lat1, _ = blind[2].noiseModel().sigmas()
    assert fwd1 == pytest.approx(math.hypot(fwd0, mc.gap_speed_sigma_mps * 0.05), rel=1e-12)
    assert lat1 == pytest.approx(math.hypot(lat0, 0.5 * turn * 0.3), rel=1e-12)
    # the interpolated wheel speed of a gap between two stops says nothing about a standstill
    assert isinstance(b.motion(0, 1, 0, 0.05, 0.0, 0.0, 0.0)[2], gtsam.BetweenFactorPose3)
    assert not isinstance(
        b.motion(0, 1, 0, 0.05, 0.0, 0.0, 0.0, unobserved_s=0.05)[2], gtsam.BetweenFactorPose3
    )
