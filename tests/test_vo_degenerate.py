"""Visual odometry on degenerate input: no motion, black frames, bad arguments."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from test_vo_scenes import MemoryFrames, calibration

from dr_fg.errors import DataError
from dr_fg.frames import rot_zyx
from dr_fg.io.containers import CameraFrames
from dr_fg.vo.pipeline import run_vo, wheel_distance_at

W, H = 320, 240


def textured(seed: int) -> np.ndarray:
    """A smooth random texture with plenty of corners."""
    rng = np.random.default_rng(seed)
    coarse = rng.uniform(0, 255, (H // 6, W // 6)).astype(np.float32)
    return np.clip(cv2.resize(coarse, (W, H), interpolation=cv2.INTER_CUBIC), 0, 255).astype(np.uint8)


def frames_of(images: list[np.ndarray]) -> MemoryFrames:
    return MemoryFrames(np.arange(len(images)) / 15.0, images, calibration(W, H, 300.0))


def test_identical_images_are_stationary_and_keep_the_initial_pose():
    frames = frames_of([textured(1)] * 20)
    R0 = rot_zyx(0.3, 0.0, 0.0)
    p0 = np.array([5.0, -2.0, 0.0])
    res = run_vo(frames, np.array([-1.0, 5.0]), np.zeros(2), initial_R_enu_body=R0, initial_p_enu_m=p0)
    assert res.status[0] == "started"
    assert set(res.status[1:]) == {"stationary"}
    assert res.n_failed_frames == 0 and res.stats["n_stationary_frames"] == 19
    assert res.is_keyframe.tolist() == [True] + [False] * 19
    np.testing.assert_allclose(res.p_enu_m, np.tile(p0, (20, 1)), atol=1e-12)
    np.testing.assert_allclose(res.R_enu_body, np.tile(R0, (20, 1, 1)), atol=1e-12)
    assert res.stats["tracks_per_frame"] > 100 and res.stats["inlier_ratio"] == 1.0


def test_black_frames_fail_are_counted_and_follow_the_wheel():
    frames = frames_of([np.zeros((H, W), np.uint8)] * 10)
    R0 = rot_zyx(np.pi / 2, 0.0, 0.0)  # facing north
    res = run_vo(frames, np.array([0.0, 2.0]), np.full(2, 3.0), initial_R_enu_body=R0)
    assert res.n_failed_frames == 10 and set(res.status) == {"failed"}
    assert res.stats["n_keyframes"] == 0
    # Without vision the pose is dead-reckoned along the initial heading by the wheel distance.
    np.testing.assert_allclose(res.p_enu_m[:, 1], 3.0 * frames.t_s, atol=1e-9)
    np.testing.assert_allclose(res.p_enu_m[:, [0, 2]], 0.0, atol=1e-9)
    assert all(t.ids.size == 0 for t in res.tracks)


def test_wheel_distance_is_the_trapezoidal_integral():
    t = np.array([0.0, 1.0, 2.0, 4.0])
    v = np.array([0.0, 2.0, 2.0, 0.0])
    # Cumulative distance at the samples: 0, 1, 3, 5 m; linear in between.
    np.testing.assert_allclose(
        wheel_distance_at(np.array([0.0, 0.5, 1.0, 3.0, 4.0]), t, v), [0, 0.5, 1, 4, 5]
    )


def test_frames_outside_the_wheel_log_and_wrong_image_size_raise_data_error():
    frames = frames_of([textured(2)] * 3)
    with pytest.raises(DataError, match=r"outside the wheel-speed time span .* start \+0\.050 s before it"):
        run_vo(frames, np.array([0.05, 1.0]), np.ones(2))
    # stamped in UTC: the frames start 18 s before a CAN log in GPS time, and the error says what that is
    with pytest.raises(DataError, match=r"start \+18\.000 s before it .* 18 s early are stamped in UTC"):
        run_vo(frames, np.array([18.0, 20.0]), np.ones(2))
    wrong = frames_of([np.zeros((H + 1, W), np.uint8)])
    with pytest.raises(DataError, match="calibration"):
        run_vo(wrong, np.array([0.0, 1.0]), np.ones(2))


def test_frames_read_from_disk_through_camera_frames(tmp_path):
    files = []
    for k in range(4):
        files.append(tmp_path / f"{k:06d}.png")
        cv2.imwrite(str(files[-1]), cv2.cvtColor(textured(3), cv2.COLOR_GRAY2BGR))  # colour file
    frames = CameraFrames(
        np.arange(4) / 15.0, tuple(files), calibration(W, H, 300.0), tmp_path / "frames.csv"
    )
    res = run_vo(frames, np.array([0.0, 1.0]), np.zeros(2))
    assert res.status.tolist() == ["started", "stationary", "stationary", "stationary"]
    np.testing.assert_allclose(res.p_enu_m, 0.0, atol=1e-12)
