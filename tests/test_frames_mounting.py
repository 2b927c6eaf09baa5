"""Rotation angle and the mounting change an estimator reports, against scipy's rotation vectors."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dr_fg.frames import mounting_change, rot_zyx, rotation_angle_rad

T_BODY_CAMERA = np.array([[0.0, 0.0, 1.0, 1.8], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 1.3], [0, 0, 0, 1.0]])


def test_rotation_angle_is_the_rotation_vector_norm():
    rng = np.random.default_rng(11)
    rotvec = rng.normal(0.0, 1.0, (20, 3))
    R = Rotation.from_rotvec(rotvec).as_matrix()
    np.testing.assert_allclose(rotation_angle_rad(R), Rotation.from_matrix(R).magnitude(), atol=1e-9)
    assert rotation_angle_rad(np.eye(3)) == pytest.approx(0.0)


def test_mounting_change_of_a_turned_and_shifted_camera():
    found = T_BODY_CAMERA.copy()
    turn = rot_zyx(np.radians(-0.7), np.radians(0.3), 0.0)  # about body z, then body y
    found[:3, :3] = turn @ T_BODY_CAMERA[:3, :3]
    found[:3, 3] += [0.0, 0.03, -0.04]
    out = mounting_change(T_BODY_CAMERA, found)
    assert out["mounting_yaw_change_deg"] == pytest.approx(-0.7, abs=1e-9)
    expected = np.degrees(np.linalg.norm(Rotation.from_matrix(turn).as_rotvec()))
    assert out["mounting_rotation_change_deg"] == pytest.approx(expected, abs=1e-9)
    assert out["mounting_lever_change_m"] == pytest.approx(0.05)
    np.testing.assert_array_equal(np.array(out["T_body_camera"]), found)
    same = mounting_change(T_BODY_CAMERA, T_BODY_CAMERA)
    assert same["mounting_rotation_change_deg"] == pytest.approx(0.0, abs=1e-6)
    assert same["mounting_yaw_change_deg"] == 0.0
