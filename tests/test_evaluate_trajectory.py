"""The Trajectory container that estimators return and metrics read."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dr_fg.errors import DataError
from dr_fg.frames import rot_zyx
from dr_fg.trajectory import Trajectory


def test_yaw_interpolation_crosses_the_wrap_the_short_way():
    t = np.array([0.0, 1.0, 2.0])
    yaw = np.radians([170.0, 179.0, -172.0])  # +9 deg per second through +-180
    traj = Trajectory.from_yaw(t, np.zeros((3, 2)), yaw)
    assert np.degrees(traj.yaw_at([1.5]))[0] == pytest.approx(-176.5)
    assert np.degrees(traj.yaw_unwrapped_rad[-1]) == pytest.approx(188.0)
    mid = traj.interpolate([0.5, 1.5])
    assert np.degrees(mid.yaw_rad) == pytest.approx([174.5, -176.5])
    assert mid.p_enu_m.shape == (2, 3) and np.all(mid.p_enu_m == 0.0)


def test_interpolate_is_slerp_and_positions_are_linear():
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0.0, 10.0, 12))
    R = Rotation.from_rotvec(rng.normal(0.0, 0.3, (12, 3))).as_matrix()
    p = rng.normal(0.0, 5.0, (12, 3))
    traj = Trajectory(t, p, R)
    traj.check()
    tq = np.linspace(t[0], t[-1], 40)
    out = traj.interpolate(tq)
    out.check()
    for k in range(3):
        assert np.allclose(out.p_enu_m[:, k], np.interp(tq, t, p[:, k]))
    # halfway between two poses the rotation is the geodesic midpoint
    half = traj.interpolate([0.5 * (t[3] + t[4])]).R_enu_body[0]
    rel = Rotation.from_matrix(R[3].T @ R[4]).as_rotvec()
    assert np.allclose(half, R[3] @ Rotation.from_rotvec(rel / 2).as_matrix(), atol=1e-12)
    assert traj.crop(t[2], t[5]).t_s.tolist() == t[2:6].tolist()


def test_level_trajectory_round_trips_yaw_and_path_length():
    t = np.arange(5.0)
    p = np.column_stack([np.arange(5.0) * 3.0, np.arange(5.0) * 4.0])
    traj = Trajectory.from_yaw(t, p, np.full(5, 0.4), pitch_rad=0.1, roll_rad=-0.05)
    assert np.allclose(traj.yaw_rad, 0.4)
    assert np.allclose(traj.R_enu_body, rot_zyx(0.4, 0.1, -0.05))
    assert traj.path_length_m == pytest.approx(20.0)
    assert len(traj) == 5


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda t, p, R: (t[::-1].copy(), p, R), "does not increase"),
        (lambda t, p, R: (t, p[:-1], R), "shapes disagree"),
        (lambda t, p, R: (t, np.where(np.arange(4)[:, None] == 2, np.nan, p), R), "not finite"),
        (lambda t, p, R: (t, p, R * np.array([1.0, 1.0, -1.0])), "not a rotation"),
        (lambda t, p, R: (t, p, R * 1.01), "not a rotation"),
    ],
)
def test_check_rejects_bad_trajectories(change, message):
    t, p, R = np.arange(4.0), np.zeros((4, 3)), np.tile(np.eye(3), (4, 1, 1))
    with pytest.raises(DataError, match=message):
        Trajectory(*change(t, p, R)).check()


def test_queries_outside_the_span_raise():
    traj = Trajectory.from_yaw(np.arange(3.0), np.zeros((3, 2)), np.zeros(3))
    with pytest.raises(DataError, match="outside"):
        traj.position_at([2.5])
    with pytest.raises(DataError, match="outside"):
        traj.interpolate([-0.1, 1.0])
