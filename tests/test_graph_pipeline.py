"""The joint methods through the run pipeline: results folder, metrics, states and NLOS flags."""

from __future__ import annotations

import numpy as np
import pytest
from test_graph_tools import open_sky  # noqa: F401  (session fixture)

from dr_fg.errors import ConfigError
from dr_fg.graph.config import JointConfig
from dr_fg.graph.doppler import doppler_rows
from dr_fg.io.results import read_tum
from dr_fg.pipeline import Pipeline, RunConfig


@pytest.fixture(scope="module")
def output(open_sky, tmp_path_factory):  # noqa: F811
    config = RunConfig.build(methods=("joint", "joint-batch", "joint-novo"))
    return Pipeline(open_sky.path, config).run(tmp_path_factory.mktemp("runs"))


def test_trajectories_and_metrics(output):
    for name in ("joint", "joint-batch", "joint-novo"):
        t, p, R = read_tum(output.out_dir / f"trajectory_{name}.tum")
        res = output.results[name]
        np.testing.assert_allclose(t, res.trajectory.t_s, atol=1e-6)
        np.testing.assert_allclose(p, res.trajectory.p_enu_m, atol=1e-4)
        m = output.metrics["methods"][name]
        assert m["error_per_100m_m"] < 0.1 and m["heading_rms_deg"] < 0.2
    # The online methods also write their causal (filtered) poses, one per GNSS epoch, and score them;
    # smoothing can only help.
    for name in ("joint", "joint-novo"):
        t, p, R = read_tum(output.out_dir / f"trajectory_{name}-filtered.tum")
        filtered = output.results[name].filtered
        np.testing.assert_allclose(t, filtered.t_s, atol=1e-6)
        np.testing.assert_allclose(p, filtered.p_enu_m, atol=1e-4)
        m = output.metrics["methods"][name]
        assert m["filtered"]["heading_rms_deg"] < 1.0  # includes the epochs before the heading is settled
        assert m["heading_rms_deg"] <= m["filtered"]["heading_rms_deg"]
    assert output.results["joint-batch"].filtered is None
    batch = output.metrics["diagnostics"]["joint-batch"]
    assert batch["lm_cost_final"] <= batch["lm_cost_initial"]
    # Without a camera the two online methods are one computation.
    np.testing.assert_array_equal(
        output.results["joint"].trajectory.p_enu_m, output.results["joint-novo"].trajectory.p_enu_m
    )


def test_states_and_rejections_written(output, open_sky):  # noqa: F811
    states = np.load(output.out_dir / "states_joint.npz")
    n = len(output.results["joint"].trajectory)
    for key in ("t_s", "wheel_scale", "gyro_bias_radps", "clock_drift_mps", "clock_drift_slope_mps2"):
        assert states[key].shape == (n,)
    assert abs(np.median(states["wheel_scale"]) / open_sky.true_scale - 1.0) < 3e-3
    assert states["filtered_t_s"].shape == (open_sky.gnss.t_gps_s.size,)
    assert states["filtered_p_enu_m"].shape == (open_sky.gnss.t_gps_s.size, 3)
    assert (output.out_dir / "states_joint-batch.npz").exists()
    gnss = np.load(output.out_dir / "gnss.npz")
    rejected = gnss["joint_rejected"]
    assert rejected.shape == open_sky.gnss.prr_mps.shape and rejected.dtype == bool
    assert rejected.sum() == output.metrics["diagnostics"]["joint"]["n_doppler_rejected"]
    # Open sky: the simulator's gross Doppler outliers are among the few rejected measurements.
    outlier = np.load(open_sky.path / "truth" / "gnss_truth.npz")["doppler_outlier"]
    used = doppler_rows(open_sky.gnss, JointConfig().doppler).usable
    assert rejected[outlier & used].mean() > 0.9
    assert rejected.mean() < 0.02


def test_graph_config_is_validated():
    with pytest.raises(ConfigError, match="graph"):
        RunConfig.build(methods=("joint",), graph={"smoother": {"lag_s": -1.0}})
    cfg = RunConfig.build(methods=("joint",), graph={"doppler": {"kernel_k": 1.0}})
    assert cfg.graph.doppler.kernel_k == 1.0
