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


def test_an_antenna_ahead_of_the_rear_axle_is_modelled_in_a_turn():
    """Synthetic Doppler of an antenna 1.5 m ahead of the axle through a 0.3 rad/s swing: with its speed
    and course offset (dr_fg.antenna) the start heading is 0.02 deg off; taking the antenna's course for
    the body's, 3.1 deg."""
    from test_staged_synthetic import T0_GPS_S, Truth, simulate_gnss

    from dr_fg.antenna import antenna_motion
    from dr_fg.graph.doppler import DopplerRows

    truth = Truth(
        yaw_rate_amp_radps=0.3, yaw_rate_freq_radps=2 * np.pi / 10.0, speed_mps=5.0, speed_amp_mps=0.0
    )
    lever = np.array([1.5, 0.0, 1.2])
    g = simulate_gnss(truth, 12.0, seed=4, lever_arm_m=lever, noise_mps=0.02)
    t = g.t_gps_s
    rate = truth.yaw_rate(t - T0_GPS_S)
    rows = DopplerRows(
        np.isfinite(g.prr_mps),
        np.full(g.prr_mps.shape, 0.05),
        g.prr_mps - g.los_dot_sat_vel_mps + g.sat_clock_drift_mps,
        0,
    )
    gyro = np.unwrap(g.true_yaw_rad) + 0.4
    config = HeadingInitConfig(moving_time_s=8.0, grid_step_deg=0.5)

    def error_deg(speed, offset):
        init = initial_heading(
            t,
            rows,
            g.los_enu,
            speed,
            gyro,
            float(t[0]),
            float(gyro[0]),
            kernel_k=CONFIG.doppler.kernel_k,
            config=config,
            course_offset_rad=offset,
        )
        end = int(np.searchsorted(t, init.t_end_s))
        return abs(np.degrees(wrap_angle(init.heading_end_rad - g.true_yaw_rad[end])))

    antenna_speed, offset = antenna_motion(g.true_speed_mps, rate, lever)
    assert np.degrees(np.abs(offset)).max() > 4.0
    assert error_deg(antenna_speed, offset) < 0.3
    assert error_deg(g.true_speed_mps, None) > 1.0
