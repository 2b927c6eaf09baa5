"""The joint graph with the camera, on a rendered canyon drive whose calibration gives the camera
mounting 1 deg off in yaw, or the focal length 1 % long: estimated as a state, the mounting (or the focal
length) comes back and the trajectory stays on the reference; held fixed, the trajectory is pulled off
it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dr_fg.evaluate import reference_trajectory
from dr_fg.frames import rot_zyx
from dr_fg.graph.batch import levenberg_marquardt
from dr_fg.graph.config import CameraConfig, JointConfig
from dr_fg.graph.inputs import JointInputs
from dr_fg.graph.landmarks import EXTRINSIC, INTRINSICS
from dr_fg.graph.online import OnlineSmoother
from dr_fg.graph.result import NodeSeries
from dr_fg.io import load_drive
from dr_fg.products import gnss_products
from dr_fg.sim import simulate


def turn_deg(T_a: np.ndarray, T_b: np.ndarray) -> float:
    """Angle of the rotation between two mountings, deg."""
    D = T_a[:3, :3] @ T_b[:3, :3].T
    return float(np.degrees(np.arccos(np.clip((np.trace(D) - 1.0) / 2.0, -1.0, 1.0))))


@pytest.fixture(scope="module")
def canyon(tmp_path_factory):
    """150 m of the Shinjuku canyon, seed 1, rendered at 320 x 240."""
    path = simulate(
        "shinjuku", tmp_path_factory.mktemp("sim") / "mount", seed=1, length_m=150.0, camera_scale=0.25
    )
    drive = load_drive(path)
    return (
        drive,
        gnss_products(drive.gnss, drive.ephemerides, drive.origin),
        reference_trajectory(drive.reference),
    )


def inputs_with(canyon, **calibration) -> JointInputs:
    """The drive's joint-graph inputs with its camera calibration changed as given."""
    drive, gnss, ref = canyon
    cal = replace(drive.camera.calibration, **calibration)
    off = replace(drive, camera=replace(drive.camera, calibration=cal))
    return JointInputs.from_drive(off, gnss, p0_enu_m=ref.p_enu_m[0], camera=True)


@pytest.fixture(scope="module")
def canyon_camera(canyon):
    """The drive with the mounting 1 deg off in yaw."""
    drive, _, ref = canyon
    true = np.asarray(drive.camera.calibration.T_body_camera, dtype=float)
    wrong = true.copy()
    wrong[:3, :3] = rot_zyx(np.radians(1.0), 0.0, 0.0) @ true[:3, :3]
    return inputs_with(canyon, T_body_camera=wrong), ref, true


def run(inputs: JointInputs, estimate: bool = True, estimate_focal_length: bool = False):
    camera = CameraConfig(estimate_extrinsic=estimate, estimate_focal_length=estimate_focal_length)
    res = OnlineSmoother(inputs, JointConfig(camera=camera)).run()
    return res, NodeSeries.from_states(res.node_t_s, res.smoothed).trajectory


def horizontal_error_m(traj, ref) -> np.ndarray:
    return np.linalg.norm((traj.p_enu_m - ref.position_at(traj.t_s))[:, :2], axis=1)


def test_a_mounting_1_deg_off_is_estimated(canyon_camera):
    inputs, ref, true = canyon_camera
    fixed_res, fixed = run(inputs, estimate=False)
    res, est = run(inputs, estimate=True)
    assert fixed_res.T_body_camera is None
    # the mounting comes back to the true one, from a prior 1 deg away
    assert turn_deg(res.T_body_camera, true) < 0.4  # its roll only the prior holds
    D = res.T_body_camera[:3, :3] @ true[:3, :3].T
    assert abs(np.degrees(np.arctan2(D[1, 0], D[0, 0]))) < 0.1  # its yaw
    assert np.linalg.norm(res.T_body_camera[:3, 3] - true[:3, 3]) < 0.02
    err, err_fixed = horizontal_error_m(est, ref), horizontal_error_m(fixed, ref)
    assert err.max() < 0.15
    # held fixed, the wrong mounting drags the trajectory (0.8 m off at the end of 150 m when measured)
    assert err_fixed[-1] > 5.0 * max(err[-1], 0.05)

    # the batch over the same factors starts from the smoother's mounting and keeps it
    lm = levenberg_marquardt(res.batch_graph(), res.values)
    T_batch = lm.values.atPose3(EXTRINSIC).matrix()
    assert turn_deg(T_batch, true) < 0.4
    batch = NodeSeries.from_values(res.node_t_s, res.node_segment, lm.values).trajectory
    assert horizontal_error_m(batch, ref).max() < 0.15


def test_a_focal_length_1_pct_long_is_estimated(canyon):
    """dataset.toml's fx and fy 1 % longer than the rendered ones: held, every turn the landmarks see is
    1 % short of the gyro's (0.137 m off at most when measured); estimated, the focal length comes back
    (to -0.15 % when measured) and the trajectory stays on the reference (0.056 m)."""
    drive, _, ref = canyon
    cal = drive.camera.calibration
    inputs = inputs_with(canyon, fx=1.01 * cal.fx, fy=1.01 * cal.fy)
    held_res, held = run(inputs)
    res, est = run(inputs, estimate_focal_length=True)
    assert held_res.K is None
    assert res.K[0, 0] / cal.fx - 1.0 == pytest.approx(0.0, abs=0.004)
    assert res.K[1, 1] / res.K[0, 0] == pytest.approx(cal.fy / cal.fx, abs=1e-4)  # the aspect ratio held
    np.testing.assert_allclose(res.K[:2, 2], [cal.cx, cal.cy], atol=0.05)
    err, err_held = horizontal_error_m(est, ref), horizontal_error_m(held, ref)
    assert err.max() < 0.08
    assert err_held.max() > 1.8 * err.max()

    # the batch keeps the smoother's focal length
    lm = levenberg_marquardt(res.batch_graph(), res.values)
    assert lm.values.atCal3_S2(INTRINSICS).fx() / cal.fx - 1.0 == pytest.approx(0.0, abs=0.004)
