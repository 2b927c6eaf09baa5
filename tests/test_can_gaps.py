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


def test_a_run_reports_a_gap_in_a_turn(tmp_path):
    """The demo course without camera, 3 s of CAN cut out of its first turn: the run counts it (and
    measured imu+gps-tc 1.175 m per 100 m against 0.071 with the whole log)."""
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
    metrics = Pipeline(path, RunConfig.build(methods=("imu+gps-tc",))).run(tmp_path / "out").metrics
    gaps = metrics["can_gaps"]
    assert gaps["count"] == 1 and gaps["longest_s"] == pytest.approx(3.012, abs=1e-3)
    assert gaps["longest_start_t_s"] == pytest.approx(t0 + 32.988, abs=1e-3)
