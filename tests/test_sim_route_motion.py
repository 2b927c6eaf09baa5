"""Route geometry and truth motion of the simulator: consistency of position, heading, curvature, speed."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid

from dr_fg.errors import ConfigError
from dr_fg.frames import wrap_angle
from dr_fg.sim.motion import TRUTH_PERIOD_S, SpeedParams, drive_route, follow_trajectory
from dr_fg.sim.route import RouteParams, random_route, segment_distance


def _longest_run(mask: np.ndarray) -> int:
    edges = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    return int(np.max(np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1), initial=0))


@pytest.fixture(scope="module", params=[0, 3])
def route_and_motion(request):
    rng = np.random.default_rng(request.param)
    route = random_route(RouteParams(), rng)
    return route, drive_route(route, SpeedParams(), rng)


def test_route_heading_curvature_and_position_agree(route_and_motion):
    route, _ = route_and_motion
    s = np.linspace(0.0, route.length_m, 20001)
    p = route.position(s)
    ds = s[1] - s[0]
    chord_heading = np.arctan2(*np.diff(p, axis=0).T[::-1])
    assert np.max(np.abs(wrap_angle(chord_heading - route.heading(s[:-1] + 0.5 * ds)))) < 1e-4
    kappa_num = np.gradient(route.heading(s), ds)
    assert np.max(np.abs(kappa_num - route.curvature(s))[1:-1]) < 2e-3
    # Corners are rounded no tighter than the corner radius; the course has at least two turns.
    assert 1.0 / np.max(np.abs(route.curvature(s))) >= RouteParams().corner_radius_m * 0.999
    assert route.turn_rad.size >= 2
    assert route.length_m == pytest.approx(500.0, rel=0.15)
    w = route.street_width(s)
    assert w.min() >= 12.0 and w.max() <= 30.0


def test_long_route_avoids_itself():
    params = RouteParams(length_m=6000.0)
    route = random_route(params, np.random.default_rng(7))
    assert route.length_m == pytest.approx(6000.0, rel=0.05)
    assert route.turn_rad.size >= 25
    # Straight parts (between turns) of non-neighbouring streets keep the clearance, less the corner cut.
    ends = np.concatenate([[0.0], route.turn_s_m, [route.length_m]])
    pts = route.position(ends)
    for i in range(len(pts) - 1):
        others = [j for j in range(len(pts) - 1) if abs(i - j) > 1]
        d = segment_distance(pts[i], pts[i + 1], pts[others], pts[np.array(others) + 1])
        assert d.min() > params.clearance_m - 15.0


def test_bad_route_parameters_raise():
    with pytest.raises(ConfigError, match="length"):
        random_route(RouteParams(length_m=-5.0), np.random.default_rng(0))


def test_motion_is_consistent_and_realistic(route_and_motion):
    route, m = route_and_motion
    dt = TRUTH_PERIOD_S
    assert np.allclose(np.diff(m.t_s), dt)
    v_num = np.gradient(m.p_enu_m, dt, axis=0)
    assert np.max(np.abs(v_num - m.v_enu_mps)[1:-1]) < 2e-3
    assert np.max(np.abs(np.gradient(m.yaw_rad, dt) - m.yaw_rate_radps)[1:-1]) < 3e-3
    speed = np.linalg.norm(m.v_enu_mps, axis=1)
    assert speed.max() <= 50.0 / 3.6 + 1e-9
    assert np.max(np.abs(np.gradient(speed, dt))) <= 2.5
    assert np.max(np.abs(speed * m.yaw_rate_radps)) <= 2.2  # lateral acceleration in the corners
    assert np.all(m.p_enu_m[:, 2] == 0.0)
    assert np.degrees(np.max(np.abs(m.pitch_rad))) < 1.0 and np.degrees(np.max(np.abs(m.roll_rad))) < 1.5
    # Starts and ends at rest, and stops at a light somewhere in between for several seconds.
    assert speed[0] == 0.0 and speed[-1] < 1e-6
    moving = np.flatnonzero(speed > 1.0)
    between = speed[moving[0] : moving[-1]] < 1e-3
    assert _longest_run(between) * dt > 5.0
    # The gyro (body z rate) and d yaw/dt differ only through the small roll and pitch.
    assert np.max(np.abs(m.gyro_z_radps - m.yaw_rate_radps)) < 2e-3
    # Travelled distance equals the route length.
    travelled = np.sum(np.linalg.norm(np.diff(m.p_enu_m, axis=0), axis=1))
    assert travelled == pytest.approx(route.length_m, abs=0.5)


def test_follow_trajectory_of_a_circle():
    radius, omega = 40.0, 0.2  # 8 m/s, counter-clockwise
    t = np.arange(0.0, 30.0, 0.2)
    p = np.column_stack([radius * np.cos(omega * t), radius * np.sin(omega * t), 0.5 * np.sin(0.1 * t)])
    yaw = omega * t + np.pi / 2
    m, point = follow_trajectory(
        t, p, wrap_angle(yaw), np.zeros_like(t), np.zeros_like(t), smoothing_samples=0.0
    )
    assert abs(point.lever_x_m) < 1e-3 and abs(point.crab_rad) < 1e-5
    tt = m.t_s
    v_true = np.column_stack(
        [-radius * omega * np.sin(omega * tt), radius * omega * np.cos(omega * tt), 0.05 * np.cos(0.1 * tt)]
    )
    inner = (tt > 1.0) & (tt < tt[-1] - 1.0)
    assert np.max(np.abs(m.v_enu_mps - v_true)[inner]) < 2e-3
    assert np.max(np.abs(m.yaw_rate_radps - omega)[inner]) < 1e-4
    assert np.max(np.abs(m.speed_mps - radius * omega)[inner]) < 2e-3


def test_follow_trajectory_moves_a_recorded_point_to_the_rear_axle():
    # The rear axle weaves at 8 m/s on the flat; the recorded point sits 1.2 m ahead of it, and the
    # recorded yaw is turned 0.5 deg clockwise of the car's and its pitch 2 deg nose down (a reference
    # unit's mounting).
    speed, lever, crab = 8.0, 1.2, np.radians(0.5)
    fine = np.arange(0.0, 30.0 + 1e-9, 1e-3)
    yaw_fine = 0.4 * np.sin(0.3 * fine) + 0.2 * np.sin(0.11 * fine)
    axle_fine = cumulative_trapezoid(
        speed * np.column_stack([np.cos(yaw_fine), np.sin(yaw_fine)]), fine, axis=0, initial=0.0
    )
    t, yaw = fine[::200], yaw_fine[::200]
    axle = np.column_stack([axle_fine[::200], np.zeros_like(t)])
    recorded = axle + lever * np.column_stack([np.cos(yaw), np.sin(yaw), np.zeros_like(t)])
    m, point = follow_trajectory(
        t, recorded, yaw - crab, np.full_like(t, np.radians(2.0)), np.zeros_like(t), smoothing_samples=0.0
    )
    # one linear step: sin(2 deg) for 2 deg, 0.0004 deg short
    assert point.pitch_offset_rad == pytest.approx(np.radians(-2.0), abs=5e-5)
    assert np.max(np.abs(m.pitch_rad)) < 5e-5
    assert point.lever_x_m == pytest.approx(lever, abs=2e-3)
    assert point.crab_rad == pytest.approx(crab, abs=2e-5)
    inner = (m.t_s > 1.0) & (m.t_s < m.t_s[-1] - 1.0)
    truth = np.column_stack([np.interp(m.t_s, fine, axle_fine[:, k]) for k in range(2)])
    assert np.max(np.linalg.norm(m.p_enu_m[inner, :2] - truth[inner], axis=1)) < 2e-3
    assert np.max(np.abs(m.yaw_rad - np.interp(m.t_s, fine, yaw_fine))[inner]) < 1e-4
    sideways = np.einsum("ni,ni->n", m.v_enu_mps, m.R_enu_body[:, :, 1])
    assert np.max(np.abs(sideways[inner])) < 5e-3
    assert point.residual_rms_mps < 0.05 * point.lateral_rms_mps


def test_follow_trajectory_leaves_a_circle_as_recorded():
    # On a circle the speed and the yaw rate are constant: a lever arm and a crab angle look alike, so
    # nothing is moved and the sideways velocity is reported as it was.
    radius, omega, lever = 40.0, 0.2, 1.2
    t = np.arange(0.0, 30.0, 0.2)
    yaw = omega * t + np.pi / 2
    p = np.column_stack([radius * np.cos(omega * t), radius * np.sin(omega * t), np.zeros_like(t)])
    p = p + lever * np.column_stack([np.cos(yaw), np.sin(yaw), np.zeros_like(t)])
    m, point = follow_trajectory(
        t, p, wrap_angle(yaw), np.zeros_like(t), np.zeros_like(t), smoothing_samples=0.0
    )
    assert point.lever_x_m == 0.0 and point.crab_rad == 0.0
    assert point.lateral_rms_mps == pytest.approx(omega * lever, rel=0.01)
    assert point.residual_rms_mps == point.lateral_rms_mps
    inner = (m.t_s > 1.0) & (m.t_s < m.t_s[-1] - 1.0)
    assert np.max(np.abs(np.linalg.norm(m.p_enu_m[inner, :2], axis=1) - np.hypot(radius, lever))) < 1e-3
