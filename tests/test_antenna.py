"""The antenna's horizontal motion on a car (dr_fg.antenna): an independent geometric reference, the
inverse, a reduction, a mirror invariance and degenerate input."""

from __future__ import annotations

import numpy as np
import pytest

from dr_fg.antenna import antenna_motion, body_motion
from dr_fg.errors import DataError
from dr_fg.frames import wrap_angle

LEVER = np.array([1.3, -0.4, 1.5])


def test_antenna_velocity_matches_the_derivative_of_its_position_on_a_turning_car():
    """The antenna at p + R l, differentiated numerically along a car that turns and speeds up."""
    dt = 1e-4
    t = np.arange(0.0, 20.0, dt)
    yaw_rate = 0.35 * np.sin(2 * np.pi * t / 15.0)
    speed = 6.0 + 2.0 * np.sin(2 * np.pi * t / 11.0)
    yaw = np.cumsum(yaw_rate) * dt
    p = np.cumsum(np.stack([speed * np.cos(yaw), speed * np.sin(yaw)], axis=1), axis=0) * dt
    c, s = np.cos(yaw), np.sin(yaw)
    ant = p + np.stack([c * LEVER[0] - s * LEVER[1], s * LEVER[0] + c * LEVER[1]], axis=1)
    v = np.gradient(ant, dt, axis=0)[100:-100:997]
    i = np.arange(t.size)[100:-100:997]
    ant_speed, offset = antenna_motion(speed[i], yaw_rate[i], LEVER)
    assert ant_speed == pytest.approx(np.hypot(v[:, 0], v[:, 1]), abs=2e-3)
    course = np.arctan2(v[:, 1], v[:, 0])
    assert np.abs(wrap_angle(yaw[i] + offset - course)).max() < 5e-4
    assert np.degrees(np.abs(offset)).max() > 3.0  # the turns matter


def test_body_motion_inverts_antenna_motion():
    rng = np.random.default_rng(4)
    speed = rng.uniform(1.0, 20.0, 500)
    rate = rng.uniform(-0.5, 0.5, 500)
    heading = rng.uniform(-np.pi, np.pi, 500)
    ant_speed, offset = antenna_motion(speed, rate, LEVER)
    back_speed, back_heading = body_motion(ant_speed, heading + offset, rate, LEVER)
    assert back_speed == pytest.approx(speed, abs=1e-9)
    assert np.abs(wrap_angle(back_heading - heading)).max() < 1e-12


def test_an_antenna_over_the_rear_axle_or_a_straight_drive_changes_nothing():
    speed, rate = np.array([0.0, 3.0, 12.5]), np.array([0.4, -0.2, 0.3])
    ant_speed, offset = antenna_motion(speed, rate, [0.0, 0.0, 1.5])
    assert np.array_equal(ant_speed, speed) and np.array_equal(offset, np.zeros(3))
    ant_speed, offset = antenna_motion(speed, np.zeros(3), LEVER)
    assert np.array_equal(ant_speed, speed) and np.array_equal(offset, np.zeros(3))
    course = np.array([0.3, -2.0, 3.1])
    back_speed, back_heading = body_motion(speed, course, rate, [0.0, 0.0, 1.5])
    assert np.array_equal(back_speed, speed) and np.array_equal(back_heading, course)


def test_a_mirrored_car_has_the_mirrored_offset():
    """Reflected about the body x axis (lever y and the turn negated) the antenna's speed is the same and
    its course offset changes sign."""
    speed, rate = np.linspace(2.0, 15.0, 20), np.linspace(-0.4, 0.4, 20)
    a_speed, a_off = antenna_motion(speed, rate, LEVER)
    b_speed, b_off = antenna_motion(speed, -rate, LEVER * [1.0, -1.0, 1.0])
    assert b_speed == pytest.approx(a_speed, rel=1e-14)
    assert b_off == pytest.approx(-a_off, abs=1e-15)


def test_degenerate_input():
    with pytest.raises(DataError, match="lever arm"):
        antenna_motion([5.0], [0.1], [1.0, 0.0])
    with pytest.raises(DataError, match="lever arm"):
        body_motion([5.0], [0.0], [0.1], [np.nan, 0.0, 1.5])
    # slower than the antenna's turn about the rear axle alone: no forward travel explains it
    speed, heading = body_motion([0.2, 5.0], [1.0, 1.0], [0.5, 0.5], LEVER)
    assert np.isnan(speed[0]) and np.isnan(heading[0]) and np.isfinite(speed[1])
