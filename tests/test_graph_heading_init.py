"""Initial heading from the first window with motion: close to the truth, robust to NLOS, or refused."""

from __future__ import annotations

import numpy as np
import pytest
from test_graph_tools import canyon, open_sky  # noqa: F401  (session fixtures)

from dr_fg.errors import EstimationError
from dr_fg.evaluate import reference_trajectory
from dr_fg.frames import wrap_angle
from dr_fg.graph.config import HeadingInitConfig, JointConfig
from dr_fg.graph.doppler import doppler_rows
from dr_fg.graph.heading_init import initial_heading
from dr_fg.graph.inputs import CanIntegrals, JointInputs

CONFIG = JointConfig()


def init_for(sim, wheel_scale: float = 1.0, config: HeadingInitConfig = CONFIG.heading_init):
    inputs = JointInputs.from_drive(sim.drive, sim.gnss, p0_enu_m=np.zeros(3), camera=False)
    t = sim.gnss.t_gps_s
    t = t[(t >= inputs.can_t_s[0]) & (t <= inputs.can_t_s[-1])]
    can = CanIntegrals.at(inputs, t)
    rows = doppler_rows(sim.gnss, CONFIG.doppler)
    n = t.size
    return initial_heading(
        t,
        type(rows)(rows.usable[:n], rows.sigma_mps[:n], rows.y_mps[:n], rows.n_excluded),
        sim.gnss.los_enu[:n],
        wheel_scale * can.wheel_speed_mps,
        can.yaw_rad,
        float(t[0]),
        float(can.yaw_rad[0]),
        kernel_k=CONFIG.doppler.kernel_k,
        config=config,
    ), t[0]


@pytest.mark.parametrize(("name", "bound_deg"), [("open_sky", 1.0), ("canyon", 5.0)])
def test_heading_at_window_end_and_start(name, bound_deg, request):
    """A starting guess, well inside the basin the smoother converges from (NLOS costs degrees)."""
    sim = request.getfixturevalue(name)
    init, t0 = init_for(sim)
    ref = reference_trajectory(sim.drive.reference)
    err_end = np.degrees(wrap_angle(init.heading_end_rad - ref.yaw_at(init.t_end_s)[0]))
    assert abs(err_end) < bound_deg
    # Carried back by the uncalibrated gyro, whose bias over the window adds to the error.
    err_start = np.degrees(wrap_angle(init.heading0_rad - ref.yaw_at(t0)[0]))
    assert abs(err_start) < bound_deg + np.degrees(abs(sim.true_bias_radps)) * (init.t_end_s - t0)
    assert init.cost_ratio < 0.9  # the grid minimum stands out from every heading 30 deg away
    assert init.n_measurements > 100


def test_clock_drift_at_start(open_sky):  # noqa: F811
    init, _ = init_for(open_sky)
    assert init.drift0_mps == pytest.approx(open_sky.truth["clock_drift_mps"]["start"], abs=0.05)


def test_no_motion_raises(open_sky):  # noqa: F811
    with pytest.raises(EstimationError, match="never moves"):
        init_for(open_sky, wheel_scale=0.0)
