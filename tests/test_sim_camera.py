"""Simulated camera: calibration, and images that a KLT front end can track, consistent with the truth
poses (epipolar geometry)."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from dr_fg.errors import ConfigError
from dr_fg.sim.camera import CameraParams, calibration
from dr_fg.sim.drive import generate
from dr_fg.sim.render import Renderer
from dr_fg.sim.scenarios import scenario
from dr_fg.sim.writer import _dataset_toml


def test_calibration_scales_with_the_image():
    full, half = calibration(CameraParams(), 1.0), calibration(CameraParams(), 0.5)
    assert (full.width, full.height, half.width, half.height) == (1280, 960, 640, 480)
    assert full.fx == pytest.approx(640.0 / np.tan(np.radians(25.0))) and full.fx == full.fy
    assert half.fx == pytest.approx(0.5 * full.fx) and (half.cx, half.cy) == (320.0, 240.0)
    # The optical axis (camera z) looks along body x; camera x points to the body's right (-y).
    R = full.T_body_camera[:3, :3]
    assert np.allclose(R @ [0, 0, 1], [1, 0, 0]) and np.allclose(R @ [1, 0, 0], [0, -1, 0])


@pytest.fixture(scope="module")
def drive_and_renderer():
    sim = generate(scenario("shinjuku", seed=0, camera_scale=0.5))
    c = sim.camera.calibration
    return sim, Renderer(sim.world, c.K, c.width, c.height, seed=0)


def _epipolar_px(K, R_i, p_i, R_j, p_j, u_i, u_j):
    """Distance (px) of points u_j from the epipolar lines of u_i, for camera poses (R_enu_camera, p)."""
    R = R_j.T @ R_i
    t = R_j.T @ (p_i - p_j)
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    F = np.linalg.inv(K).T @ tx @ R @ np.linalg.inv(K)
    hi = np.column_stack([u_i, np.ones(len(u_i))])
    hj = np.column_stack([u_j, np.ones(len(u_j))])
    lines = hi @ F.T
    return np.abs(np.sum(lines * hj, axis=1)) / np.hypot(lines[:, 0], lines[:, 1])


def test_frames_are_trackable_and_match_the_truth_poses(drive_and_renderer):
    sim, renderer = drive_and_renderer
    track = sim.camera
    speed = np.interp(track.t_gps_s - sim.t0_gps_s, sim.motion.t_s, sim.motion.speed_mps)
    moving = np.flatnonzero(speed > 5.0)
    K = track.calibration.K
    for i in moving[[0, len(moving) // 2, -2]]:
        imgs = [
            renderer.render(
                track.R_enu_camera[k], track.p_enu_camera_m[k], int(k), float(track.exposure_gain[k])
            )
            for k in (i, i + 1)
        ]
        corners = cv2.goodFeaturesToTrack(imgs[0], maxCorners=2000, qualityLevel=0.01, minDistance=7)
        assert corners is not None and len(corners) >= 300
        lk = {"winSize": (21, 21), "maxLevel": 3}
        fwd, st1, _ = cv2.calcOpticalFlowPyrLK(imgs[0], imgs[1], corners, None, **lk)
        back, st2, _ = cv2.calcOpticalFlowPyrLK(imgs[1], imgs[0], fwd, None, **lk)
        ok = (st1[:, 0] == 1) & (st2[:, 0] == 1) & (np.linalg.norm(back - corners, axis=2)[:, 0] < 1.0)
        assert ok.mean() >= 0.8
        d = _epipolar_px(
            K,
            track.R_enu_camera[i],
            track.p_enu_camera_m[i],
            track.R_enu_camera[i + 1],
            track.p_enu_camera_m[i + 1],
            corners[ok, 0],
            fwd[ok, 0],
        )
        assert np.median(d) < 0.5


def test_a_focal_length_error_reaches_only_the_written_calibration(drive_and_renderer):
    sim, _ = drive_and_renderer
    rendered = sim.camera.calibration
    miscalibrated = dataclasses.replace(sim.scenario, camera=CameraParams(focal_error=0.005))
    off = dataclasses.replace(sim, scenario=miscalibrated)
    written = _dataset_toml(off)["camera"]
    assert written["fx"] == pytest.approx(1.005 * rendered.fx, rel=1e-12)
    assert written["fy"] == pytest.approx(1.005 * rendered.fy, rel=1e-12)
    assert (written["cx"], written["cy"], written["width"]) == (rendered.cx, rendered.cy, rendered.width)
    assert _dataset_toml(sim)["camera"]["fx"] == rendered.fx  # exact by default
    assert scenario("shinjuku", camera_focal_error=-0.004).camera.focal_error == -0.004
    with pytest.raises(ConfigError, match="camera_focal_error"):
        scenario("shinjuku", camera_focal_error=0.2)
