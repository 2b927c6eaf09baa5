"""Whole visual odometry on a rendered 640x480 drive along a street with a turn, against the known
trajectory."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_vo_scenes import T_BODY_CAMERA, MemoryFrames, rendered_drive

from dr_fg.frames import rot_zyx, wrap_angle, yaw_pitch_roll
from dr_fg.vo.pipeline import run_vo

SPEED_MPS = 8.0


def yaw_error_deg(R_est: np.ndarray, R_true: np.ndarray) -> np.ndarray:
    return np.degrees(wrap_angle(yaw_pitch_roll(R_est)[0] - yaw_pitch_roll(R_true)[0]))


def constant_wheel(frames: MemoryFrames) -> tuple[np.ndarray, np.ndarray]:
    """CAN samples at 80 Hz over the frames' span, at the true (constant) speed."""
    t = np.arange(frames.t_s[0] - 0.5, frames.t_s[-1] + 0.5, 0.0125)
    return t, np.full(t.size, SPEED_MPS)


@pytest.fixture(scope="module")
def drive():
    # 100 frames at 15 fps and 8 m/s: 52.8 m with a 60 deg turn between 15 m and 35 m.
    return rendered_drive(100, 640, 480, 700.0, speed_mps=SPEED_MPS)


@pytest.fixture(scope="module")
def result(drive):
    frames, T, _ = drive
    seen = []
    res = run_vo(
        frames,
        *constant_wheel(frames),
        initial_R_enu_body=T[0, :3, :3],
        initial_p_enu_m=T[0, :3, 3],
        progress=lambda i, n: seen.append((i, n)),
    )
    return res, seen


def test_heading_drift_and_position_error_are_small(drive, result):
    frames, T, s = drive
    res, _ = result
    dyaw = yaw_error_deg(res.R_enu_body, T[:, :3, :3])
    assert abs(dyaw[-1]) < 1.0
    assert np.abs(dyaw).max() < 1.0
    err = np.linalg.norm(res.p_enu_m - T[:, :3, 3], axis=1)
    assert err[-1] < 0.02 * s[-1]
    assert err.max() < 0.02 * s[-1]
    # the first camera pose is the given body pose through the calibrated mounting; the body origin
    # then follows through the mounting found, within the lever arm turned by the crab angle
    np.testing.assert_allclose(res.p_enu_camera_m[0], (T[0] @ T_BODY_CAMERA)[:3, 3], atol=1e-9)
    lever_turn_m = np.linalg.norm(T_BODY_CAMERA[:3, 3]) * abs(np.radians(res.stats["crab_deg"]))
    assert np.linalg.norm(res.p_enu_m[0] - T[0, :3, 3]) <= lever_turn_m + 1e-9


def test_camera_pose_is_the_body_pose_through_the_extrinsic(drive, result):
    frames, T, _ = drive
    res, _ = result
    E = res.T_body_camera
    np.testing.assert_allclose(res.R_enu_camera, res.R_enu_body @ E[:3, :3], atol=1e-12)
    np.testing.assert_allclose(res.p_enu_camera_m, res.p_enu_m + res.R_enu_body @ E[:3, 3], atol=1e-12)
    # mounted as calibrated: the extrinsic is the calibration's, turned by the small crab estimate
    turn = np.degrees(np.arccos(np.clip((np.trace(E[:3, :3] @ T_BODY_CAMERA[:3, :3].T) - 1) / 2, -1, 1)))
    assert turn < 0.1
    T_cam_true = T @ T_BODY_CAMERA
    assert np.linalg.norm(res.p_enu_camera_m - T_cam_true[:, :3, 3], axis=1).max() < 0.02 * 52.8


def test_a_camera_mounted_1_deg_off_gives_the_car_heading_and_the_mounting(drive):
    # the calibration says the camera looks 1 deg further left than it does
    frames, T, s = drive
    wrong = T_BODY_CAMERA.copy()
    wrong[:3, :3] = rot_zyx(np.radians(1.0), 0.0, 0.0) @ T_BODY_CAMERA[:3, :3]
    off = MemoryFrames(frames.t_s, frames.images, replace(frames.calibration, T_body_camera=wrong))
    res = run_vo(off, *constant_wheel(off), initial_R_enu_body=T[0, :3, :3], initial_p_enu_m=T[0, :3, 3])
    np.testing.assert_allclose(res.stats["crab_deg"], 1.0, atol=0.2)
    # the mounting comes back within the crab error
    back = np.degrees(np.arctan2(*(res.T_body_camera[:3, :3] @ T_BODY_CAMERA[:3, :3].T)[[1, 0], 0]))
    assert abs(back) < 0.2
    # the body x axis is the direction of travel: on the last straight (from 40 m) the chord runs along
    # the mean body yaw; the whole VO is turned by the start, whose given attitude went through the
    # wrong mounting
    last = s >= 40.0
    chord = res.p_enu_m[last][-1] - res.p_enu_m[last][0]
    body_yaw = np.unwrap(yaw_pitch_roll(res.R_enu_body[last])[0]).mean()
    assert abs(np.degrees(wrap_angle(np.arctan2(chord[1], chord[0]) - body_yaw))) < 0.2
    dyaw = yaw_error_deg(res.R_enu_body, T[:, :3, :3])
    assert np.abs(dyaw - 1.0).max() < 0.5


def test_statistics_tracks_and_progress(drive, result):
    frames, _, _ = drive
    res, seen = result
    st = res.stats
    assert res.n_failed_frames == 0 and st["n_reinitialisations"] == 0
    assert 10 <= st["n_keyframes"] < len(frames)
    assert st["n_located_frames"] >= len(frames) - 2
    assert st["tracks_per_frame"] >= 150 and st["inlier_ratio"] >= 0.8
    assert 0.1 < st["reprojection_rms_px"] < 1.0
    assert st["landmarks_per_window"] > 100
    assert abs(st["crab_deg"]) < 0.1  # the camera is mounted as its calibration says
    # and over the windows
    assert st["crab_deg_p10"] < st["crab_deg_median"] < st["crab_deg_p90"]
    assert abs(st["crab_deg_median"]) < 0.1 and st["crab_deg_p90"] - st["crab_deg_p10"] < 0.3
    assert st["ba_ms_per_frame"] > 0 and st["frontend_ms_per_frame"] > 0
    assert len(res.tracks) == len(frames) and res.tracks[0].status == "started"
    assert seen == [(i, len(frames)) for i in range(len(frames))]
    assert res.t_s.shape == (100,) and res.R_enu_body.shape == (100, 3, 3) and res.p_enu_m.shape == (100, 3)


def test_black_frames_mid_drive_are_counted_and_tracking_recovers(drive):
    frames, T, s = drive
    n = 50
    images = list(frames.images[:n])
    for k in (20, 21, 22):
        images[k] = np.zeros_like(images[k])
    cut = MemoryFrames(frames.t_s[:n], images, frames.calibration)
    res = run_vo(cut, *constant_wheel(cut), initial_R_enu_body=T[0, :3, :3], initial_p_enu_m=T[0, :3, 3])
    assert res.n_failed_frames == 3 and res.status[20:23].tolist() == ["failed"] * 3
    assert res.status[23] == "started" and res.stats["n_reinitialisations"] == 1
    assert res.stats["n_keyframes"] > 10
    # Across the gap (still on the straight, before the turn) the pose follows the wheel at the held
    # heading; the restarted window then carries on with its own landmarks.
    err = np.linalg.norm(res.p_enu_m - T[:n, :3, 3], axis=1)
    assert err.max() < 0.01 * s[n - 1]
    assert np.abs(yaw_error_deg(res.R_enu_body, T[:n, :3, :3])).max() < 0.5
