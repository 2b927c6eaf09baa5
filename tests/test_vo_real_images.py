"""Visual odometry on real camera images with ground truth: the Middlebury 2014 "Motorcycle" stereo pair.

scikit-image ships the pair in its wheel (``skimage.data.stereo_motorcycle``): two rectified photographs
taken 193.001 mm apart along the camera's x axis, down-sampled by 4 to 741 x 500 px, with a ground-truth
disparity map of the left image (Scharstein et al., GCPR 2014). Rectified means the right camera has the
left one's attitude, so the true relative pose is known exactly, and the disparity gives every left pixel's
true match: ``x_right = x_left - d``, same row.

The two cameras' principal points differ by 31.086 px in x. The front end and the bundle take one
calibration, so the right image is moved 31 whole columns left (no resampling): its principal point is
then the left one's to 0.086 px (0.005 deg), and the true match is ``x_left - d - 31``.

As a vehicle camera this is one looking out of the car's left side (image right = forward) while the car
moves 0.193 m forward: the wheel distance the bundle's scale comes from.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from skimage import data as skdata

from dr_fg.frames import rot_zyx, rotation_angle_rad
from dr_fg.io.containers import CameraCalibration
from dr_fg.vo.bundle import SlidingWindowBundle
from dr_fg.vo.config import BundleConfig, FrontEndConfig
from dr_fg.vo.frontend import FrontEnd

F_PX, CX_PX, CY_PX = 994.978, 311.193, 254.877  # scikit-image's calibration of the down-sampled pair
RIGHT_CX_OFFSET_PX = 31.086
BASELINE_M = 0.193001
SHIFT_PX = 31  # whole columns the right image is moved left by
# Camera looking out of the car's left side: camera x = body forward, camera y = body down, z = body left.
T_BODY_CAMERA = np.eye(4)
T_BODY_CAMERA[:3, :3] = np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
# The pair's flow is 38-91 px (at the 640 px tracking width 33-79 px): beyond what three pyramid levels
# reach (tracked: 26-28 % of the corners with 70-90 px of flow, 75-89 % with four levels). Consecutive
# frames of a drive move less (the demo drive's tracked points: 99 % under 32 px); a wide-baseline pair
# needs the fourth level.
FRONT_END = FrontEndConfig(klt_levels=4)
# A lone pair has no sliding window to repeat the bundle's one iteration per window: run it to convergence.
CONVERGED = BundleConfig(lm_max_iterations=50)


@pytest.fixture(scope="module")
def pair():
    left, right, disparity_px = skdata.stereo_motorcycle()
    left = cv2.cvtColor(left, cv2.COLOR_RGB2GRAY)
    right = cv2.cvtColor(right, cv2.COLOR_RGB2GRAY)
    shifted = np.zeros_like(right)
    shifted[:, :-SHIFT_PX] = right[:, SHIFT_PX:]
    h, w = left.shape
    calibration = CameraCalibration(
        width=w,
        height=h,
        fx=F_PX,
        fy=F_PX,
        cx=CX_PX,
        cy=CY_PX,
        distortion=np.zeros(5),
        T_body_camera=T_BODY_CAMERA,
    )
    return left, shifted, disparity_px.astype(np.float32), calibration


def true_disparity_px(disparity_px: np.ndarray, px: np.ndarray) -> np.ndarray:
    """Ground-truth disparity (N,) at left-image pixels (N, 2), bilinear; NaN where it has none."""
    xy = px.astype(np.float32)
    d = cv2.remap(disparity_px, xy[:, 0:1], xy[:, 1:2], cv2.INTER_LINEAR, borderValue=np.nan).ravel()
    # The map marks pixels without ground truth by inf (occluded in the right view, or unmeasured).
    return np.where(np.isfinite(d), d, np.nan)


def tracked(pair):
    """Left frame, right frame tracks, and for each right track seen in the left one: its left pixel,
    right pixel and inlier flag."""
    left, right, _, calibration = pair
    fe = FrontEnd(calibration, FRONT_END)
    a = fe.process(0.0, left)
    b = fe.process(1.0, right)
    row = {i: k for k, i in enumerate(a.ids.tolist())}
    both = np.array([i in row for i in b.ids.tolist()])
    pa = a.px[[row[i] for i in b.ids[both].tolist()]]
    return a, b, pa, b.px[both], b.inlier[both]


@pytest.fixture(scope="module")
def plain_tracks(pair):
    """:func:`tracked` on the pair as it is (shared: the front end is deterministic)."""
    return tracked(pair)


def test_front_end_tracks_real_corners_to_their_true_match(pair, plain_tracks):
    """Shi-Tomasi + KLT (forward-backward checked) + essential-matrix RANSAC on two real photographs: the
    accepted tracks land on the ground-truth match. Measured: median 0.28 px, 90 % within 0.98 px."""
    a, b, pa, pb, inlier = plain_tracks
    assert a.status == "started" and a.ids.size >= 300  # corners found on real texture
    assert b.status == "ok"
    assert inlier.sum() >= 0.6 * a.ids.size  # 233 of 357
    d = true_disparity_px(pair[2], pa)
    expected = np.column_stack([pa[:, 0] - d - SHIFT_PX, pa[:, 1]])
    err = np.linalg.norm(pb - expected, axis=1)
    has_truth = np.isfinite(err)
    assert (has_truth & inlier).sum() >= 120  # 152
    e = err[has_truth & inlier]
    assert np.median(e) < 0.4
    assert np.percentile(e, 90) < 1.5


def test_front_end_epipolar_check_on_real_images(plain_tracks):
    """On a rectified pair the epipolar lines are the image rows, so the RANSAC check can only see a
    track's vertical error: the accepted tracks keep to their row, and the tracks it drops are those KLT
    placed off it. Measured: kept 233, off their row by 0.14 px (median), 1.27 px (99 %); dropped 13, by
    1.57 px (median, 0.93-12.1)."""
    _, _, pa, pb, inlier = plain_tracks
    dy = np.abs(pb[:, 1] - pa[:, 1])
    assert np.percentile(dy[inlier], 99) < 1.5
    assert (~inlier).sum() >= 5
    assert np.median(dy[~inlier]) > 5.0 * np.median(dy[inlier])


def test_bundle_on_real_pair_recovers_pose_and_depth(pair, plain_tracks):
    """Two keyframes 0.193 m apart: the essential matrix, scaled by the 'wheel distance', starts the second
    pose and the bundle adjustment, run to convergence (a lone pair, see the turn test below), refines it
    with the landmarks. Against the truth (identity rotation, 0.193 m along body x) and the ground-truth
    depth ``Z = f B / (d + 31.086)``.

    Measured: rotation 0.056 deg, position 0.1930 m along x and 0.2 mm across, reprojection RMS 0.17 px,
    landmark depth 1.2 % off (median of the absolute error), with OpenCV 5.1 and 4.10 alike. After the
    one iteration a drive's window takes: 0.33 deg, 0.1955 m, depth 10 % long (a yaw e adds e / B to every
    inverse depth: 0.33 deg is 0.030 / m against 0.1-0.3 / m)."""
    a, b, *_ = plain_tracks
    disparity_px, calibration = pair[2], pair[3]
    bundle = SlidingWindowBundle(calibration.K, T_BODY_CAMERA, np.eye(4), CONVERGED)
    assert bundle.add_keyframe(0, a.ids, a.px_undistorted, 0.0) == "first"
    assert bundle.add_keyframe(1, b.ids[b.inlier], b.px_undistorted[b.inlier], BASELINE_M) == "two_view"
    _, T = bundle.keyframe_poses()
    step = T[1, :3, 3] - T[0, :3, 3]
    assert np.degrees(rotation_angle_rad(T[0, :3, :3].T @ T[1, :3, :3])) < 0.15
    assert step[0] == pytest.approx(BASELINE_M, rel=0.005)
    assert np.hypot(step[1], step[2]) < 0.002
    assert bundle.stats.reprojection_rms_px[-1] < 0.3

    ids, p_world_m = bundle.landmarks()
    assert ids.size >= 150  # 233
    row = {i: k for k, i in enumerate(a.ids.tolist())}
    d = true_disparity_px(disparity_px, a.px[[row[i] for i in ids.tolist()]])
    z_true_m = F_PX * BASELINE_M / (d + RIGHT_CX_OFFSET_PX)
    z_m = (p_world_m - T_BODY_CAMERA[:3, 3]) @ T_BODY_CAMERA[:3, 2]  # along the first camera's optical axis
    rel = z_m / z_true_m - 1.0
    rel = rel[np.isfinite(rel)]
    assert rel.size >= 100  # 152
    assert np.median(np.abs(rel)) < 0.04


@pytest.mark.parametrize("yaw_deg", [3.0, -3.0])
def test_bundle_recovers_a_real_turn(pair, yaw_deg):
    """The right photograph turned by a known yaw (the image of a camera rotated about its centre is a
    homography of the original, whatever the depth): the bundle's second pose turns by it.

    The bundle is run to convergence. By default it takes one Levenberg-Marquardt iteration per window,
    which a drive's sliding window repeats for every keyframe; a lone pair gets only the one, and on this
    weakly conditioned pair that leaves the answer where the essential-matrix RANSAC started it, which
    differs between OpenCV builds (one iteration: 3.000 / -2.920 deg with 5.1, 2.769 / -2.304 with 4.10;
    the start 3.149 / -3.043 and 2.661 / -2.089). Converged: 2.998 / -3.017 deg with 5.1, 3.027 / -2.998
    with 4.10, the whole rotation within 0.035 deg of the truth."""
    left, right, _, calibration = pair
    R_body = rot_zyx(np.radians(yaw_deg), 0.0, 0.0)
    R_bc = T_BODY_CAMERA[:3, :3]
    R_cam = R_bc.T @ R_body @ R_bc  # the turned camera's axes in the first right camera's frame
    K = calibration.K
    H = K @ R_cam.T @ np.linalg.inv(K)  # pixel of the first right camera -> pixel of the turned one
    turned = cv2.warpPerspective(right, H, (right.shape[1], right.shape[0]), flags=cv2.INTER_LINEAR)
    a, b, *_ = tracked((left, turned, None, calibration))
    assert b.status == "ok"
    bundle = SlidingWindowBundle(K, T_BODY_CAMERA, np.eye(4), CONVERGED)
    bundle.add_keyframe(0, a.ids, a.px_undistorted, 0.0)
    assert bundle.add_keyframe(1, b.ids[b.inlier], b.px_undistorted[b.inlier], BASELINE_M) == "two_view"
    _, T = bundle.keyframe_poses()
    R = T[0, :3, :3].T @ T[1, :3, :3]
    assert np.degrees(np.arctan2(R[1, 0], R[0, 0])) == pytest.approx(yaw_deg, abs=0.1)
    assert np.degrees(rotation_angle_rad(R_body.T @ R)) < 0.1
