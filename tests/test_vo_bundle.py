"""Sliding-window bundle adjustment on exact projections of synthetic points plus 0.5 px noise."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from test_vo_scenes import T_BODY_CAMERA, body_poses, curved_path

from dr_fg.frames import rot_zyx
from dr_fg.vo import geometry
from dr_fg.vo.bundle import SlidingWindowBundle, propagate
from dr_fg.vo.config import BundleConfig
from dr_fg.vo.motion_prior import displacement_error_m, rotation_deg

K = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
W, H = 640, 480


def street_points(rng: np.random.Generator, length_m: float, n: int) -> np.ndarray:
    """Points (n, 3) on both sides of the curved test street, 6-15 m from its centre, 0-12 m high."""
    along = rng.uniform(-5.0, length_m + 40.0, n)
    p, yaw = curved_path(along, 10.0, 25.0, 30.0)
    side = rng.choice([-1.0, 1.0], n) * rng.uniform(6.0, 15.0, n)
    return np.column_stack(
        [p[:, 0] - np.sin(yaw) * side, p[:, 1] + np.cos(yaw) * side, rng.uniform(0, 12, n)]
    )


def observe(T_enu_body: np.ndarray, points: np.ndarray, rng: np.random.Generator, noise_px: float):
    """Ids and noisy pixels of the points visible from one body pose."""
    T_cw = geometry.invert(T_enu_body @ T_BODY_CAMERA)
    pc = geometry.to_camera(np.broadcast_to(T_cw, (len(points), 4, 4)), points)
    uv = geometry.project(K, pc)
    vis = (pc[:, 2] > 1.0) & (pc[:, 2] < 80.0)
    vis &= (uv[:, 0] > 0) & (uv[:, 0] < W) & (uv[:, 1] > 0) & (uv[:, 1] < H)
    ids = np.flatnonzero(vis)
    return ids, uv[vis] + rng.normal(0.0, noise_px, (ids.size, 2))


def relative_errors(T_true: np.ndarray, T_est: np.ndarray, a: int, b: int) -> tuple[float, float]:
    """Rotation error (deg) and translation error (fraction of the true distance) of pose b seen from a."""
    rel_t = geometry.invert(T_true[a]) @ T_true[b]
    rel_e = geometry.invert(T_est[a]) @ T_est[b]
    dR = rel_t[:3, :3].T @ rel_e[:3, :3]
    rot = np.degrees(np.arccos(np.clip((np.trace(dR) - 1.0) / 2.0, -1.0, 1.0)))
    return rot, np.linalg.norm(rel_e[:3, 3] - rel_t[:3, 3]) / np.linalg.norm(rel_t[:3, 3])


@pytest.fixture(scope="module")
def solved():
    rng = np.random.default_rng(7)
    n = 45
    s = np.arange(n) * 0.7
    p, yaw = curved_path(s, 10.0, 25.0, 30.0)
    T = body_poses(p, yaw, 0.01 * np.sin(0.3 * s), 0.005 * np.cos(0.2 * s))
    pts = street_points(rng, s[-1], 700)
    ba = SlidingWindowBundle(K, T_BODY_CAMERA, T[0], BundleConfig(window_keyframes=30))
    inits = []
    for k in range(n):
        ids, px = observe(T[k], pts, rng, 0.5)
        inits.append(ba.add_keyframe(k, ids, px, s[k] - s[k - 1] if k else 0.0))
    return T, ba, inits


def test_relative_poses_match_truth_over_30_keyframes(solved):
    T, ba, inits = solved
    frame_index, T_est = ba.keyframe_poses()
    assert frame_index.tolist() == list(range(len(T)))
    assert inits[:2] == ["first", "two_view"] and set(inits[3:]) == {"pnp"}
    for a in range(0, len(T) - 29, 5):
        rot_deg, trans = relative_errors(T, T_est, a, a + 29)
        assert rot_deg < 0.1, (a, rot_deg)
        assert trans < 0.01, (a, trans)


def test_first_pose_is_the_given_initial_pose_and_statistics_are_sane(solved):
    T, ba, _ = solved
    _, T_est = ba.keyframe_poses()
    np.testing.assert_allclose(T_est[0], T[0], atol=1e-9)
    rms = np.asarray(ba.stats.reprojection_rms_px[2:])
    # 0.5 px per axis is 0.71 px in 2-D; a good fit sits just below it.
    assert np.all((rms > 0.4) & (rms < 0.8))
    assert min(ba.stats.n_landmarks[2:]) > 100
    assert ba.stats.n_failed_optimisations == 0
    assert ba.stats.n_reinitialisations == 0


def straight_bundle(n_poses: int, n_keyframes: int, n_points: int):
    """A bundle after ``n_keyframes`` keyframes 0.7 m apart along a straight street, with the true poses
    (``n_poses``), the street points and the generator that observed them."""
    rng = np.random.default_rng(3)
    s = np.arange(n_poses) * 0.7
    p, yaw = curved_path(s, 100.0, 10.0, 0.0)
    T = body_poses(p, yaw)
    pts = street_points(rng, s[-1], n_points)
    ba = SlidingWindowBundle(K, T_BODY_CAMERA, T[0])
    for k in range(n_keyframes):
        ids, px = observe(T[k], pts, rng, 0.5)
        ba.add_keyframe(k, ids, px, s[k] - s[k - 1] if k else 0.0)
    return ba, T, pts, rng


def test_unconnected_keyframe_restarts_the_window_at_the_wheel_propagated_pose():
    ba, T, pts, rng = straight_bundle(6, 5, 400)
    ids, px = observe(T[5], pts, rng, 0.5)
    assert ba.add_keyframe(5, ids + 10_000, px, 0.7) == "reinit"
    _, T_est = ba.keyframe_poses()
    np.testing.assert_allclose(T_est[5][:3, 3], T_est[4][:3, 3] + 0.7 * T_est[4][:3, 0], atol=1e-9)
    assert ba.stats.n_reinitialisations == 1


def test_triangulation_and_projection_agree_with_gtsam():
    rng = np.random.default_rng(11)
    cal = gtsam.Cal3_S2(K[0, 0], K[1, 1], 0.0, K[0, 2], K[1, 2])
    poses = [gtsam.Pose3(gtsam.Rot3.Ypr(*rng.normal(0, 0.1, 3)), rng.normal(0, 1.0, 3)) for _ in range(2)]
    point = np.array([0.5, -0.3, 12.0])
    uv = [gtsam.PinholeCameraCal3_S2(P, cal).project(point) for P in poses]
    T_cw = [geometry.invert(P.matrix())[None] for P in poses]
    np.testing.assert_allclose(
        geometry.project(K, geometry.to_camera(T_cw[0], point[None]))[0], uv[0], atol=1e-9
    )
    noisy = [u + rng.normal(0, 0.5, 2) for u in uv]
    ours = geometry.triangulate_two_view(K, T_cw[0], noisy[0][None], T_cw[1], noisy[1][None])[0]
    ref = gtsam.triangulatePoint3(poses, cal, noisy, rank_tol=1e-9, optimize=False)
    np.testing.assert_allclose(ours, ref, rtol=1e-6)


@pytest.fixture()
def straight_window():
    """Six keyframes of eight true poses, 500 street points."""
    return straight_bundle(8, 6, 500)


def test_located_frame_that_contradicts_the_wheel_is_rejected_and_counted(straight_window):
    ba, T, pts, rng = straight_window
    n0 = ba.stats.n_rejected_pnp
    ids, px = observe(T[6], pts, rng, 0.5)
    T_loc = ba.locate(ids, px, 0.7)
    assert np.linalg.norm(T_loc[:3, 3] - T[6][:3, 3]) < 0.05
    assert ba.stats.n_rejected_pnp == n0
    # Seen from 1 m to the side of where 0.7 m of wheel travel puts the car: PnP finds that pose
    # (it is what the pixels say), the wheel prior rejects it, and so it does the rotation solved again
    # from the wheel path (half of the landmarks no longer reproject).
    T_side = T[6].copy()
    T_side[:3, 3] += T[6][:3, 1]
    ids, px = observe(T_side, pts, rng, 0.5)
    assert ba.locate(ids, px, 0.7) is None
    assert ba.stats.n_rejected_pnp == n0 + 1


def test_a_located_frame_pushed_along_by_a_focal_length_error_goes_on_the_wheel_path(straight_window):
    """The frame's pixels scaled by 1.01 about the principal point (what a 1 % longer focal length
    shows): PnP explains the zoom by moving the camera forward by about 1 % of the landmark depth,
    which misses the 0.7 m of wheel travel by more than the prior's 0.1 m. Its rotation is right, so
    the pose is kept on the wheel path with the rotation solved from there, and counted; before, it was
    rejected and the frame interpolated (in a corner, keyframes then started without any turn)."""
    ba, T, pts, rng = straight_window
    n_rejected, n_placed = ba.stats.n_rejected_pnp, ba.stats.n_wheel_placed
    ids, px = observe(T[6], pts, rng, 0.5)
    px = K[:2, 2] + 1.01 * (px - K[:2, 2])
    inside = (px[:, 0] > 0) & (px[:, 0] < W) & (px[:, 1] > 0) & (px[:, 1] < H)
    ids, px = ids[inside], px[inside]
    T_pnp, _, _ = ba._pnp(ids, px)
    assert np.linalg.norm(T_pnp[:3, 3] - T[6][:3, 3]) > 0.15  # the zoom moved PnP's camera
    T_loc = ba.locate(ids, px, 0.7)
    assert T_loc is not None
    assert (ba.stats.n_rejected_pnp, ba.stats.n_wheel_placed) == (n_rejected, n_placed + 1)
    _, T_est = ba.keyframe_poses()
    assert displacement_error_m(T_est[5], T_loc, 0.7) < 1e-9
    assert rotation_deg(T[6], T_loc) < 0.2
    assert np.linalg.norm(T_loc[:3, 3] - T[6][:3, 3]) < 0.05


def test_impossible_keyframe_motion_is_rejected_at_every_stage_and_counted(straight_window):
    ba, T, pts, rng = straight_window
    st = ba.stats
    n0 = (st.n_rejected_pnp, st.n_rejected_two_view, st.n_rejected_optimisations)
    # Images from a camera swung 30 deg within 0.7 m of travel, which no car can do (the prior allows
    # 3 + 12 * 0.7 deg): PnP and the essential matrix both report the swing and are rejected, the
    # keyframe starts at the wheel-propagated pose, and the adjustment that would swing it is rejected.
    T_swung = T[6].copy()
    T_swung[:3, :3] = rot_zyx(np.radians(30.0), 0.0, 0.0) @ T[6][:3, :3]
    ids, px = observe(T_swung, pts, rng, 0.5)
    assert ba.add_keyframe(6, ids, px, 0.7) == "prior"
    assert (st.n_rejected_pnp, st.n_rejected_two_view, st.n_rejected_optimisations) == (
        n0[0] + 1,
        n0[1] + 1,
        n0[2] + 1,
    )
    _, T_est = ba.keyframe_poses()
    np.testing.assert_allclose(T_est[6], propagate(T_est[5], 0.7), atol=1e-12)
