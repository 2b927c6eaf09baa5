"""Landmark initialisation and culling on exact synthetic keyframes (no images)."""

from __future__ import annotations

import gtsam
import gtsam_unstable
import numpy as np
import pytest
from gtsam.symbol_shorthand import L, X

from dr_fg.graph.builder import NodeState
from dr_fg.graph.config import CameraConfig
from dr_fg.graph.landmarks import EXTRINSIC, INTRINSICS, Landmarks
from dr_fg.io.containers import CameraCalibration
from dr_fg.vo import geometry
from dr_fg.vo.frontend import FrameTracks

CAL = CameraCalibration(
    width=640,
    height=480,
    fx=686.0,
    fy=686.0,
    cx=320.0,
    cy=240.0,
    distortion=np.zeros(5),
    T_body_camera=np.array(
        [[0.0, 0.0, 1.0, 1.8], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 1.3], [0, 0, 0, 1.0]]
    ),
)
OUTLIER = 999  # a track that slides over the image: no 3-D point explains it
PROJECTIONS = (
    gtsam.GenericProjectionFactorCal3_S2,
    gtsam_unstable.ProjectionFactorPPPCal3_S2,
    gtsam_unstable.ProjectionFactorPPPCCal3_S2,
)


class Host:
    """The part of the online smoother the landmarks use, recording what they add."""

    def __init__(self, poses: dict[int, np.ndarray]) -> None:
        self.poses = poses
        self.values = gtsam.Values()
        self.points: dict[int, np.ndarray] = {}
        self.factors: list = []
        self.tags: list = []  # (tag with the record index, slot) as the smoother would place them

    def stamp(self, t_s: float) -> float:
        return t_s

    def pose_of(self, k: int) -> np.ndarray:
        return self.poses[k]

    def body_T_camera(self) -> np.ndarray:
        return CAL.T_body_camera

    def camera_K(self) -> np.ndarray:
        return CAL.K

    def point_of(self, key: int) -> np.ndarray:
        return self.points[key]

    def add_value(self, key: int, value, t_s: float) -> None:
        self.points[key] = np.asarray(value, dtype=float)

    def add_factor(self, factor, stamps=None, tag=None) -> None:
        self.factors.append(factor)
        if tag is not None:
            record = len(self.factors) - 1
            self.tags.append(((*tag, record), 1000 + record))


def pose(x: float, yaw: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = gtsam.Rot3.Yaw(yaw).matrix()
    T[:3, 3] = [x * np.cos(yaw), x * np.sin(yaw), 0.0]
    return T


def scene(seed: int = 3, n: int = 60) -> np.ndarray:
    """Points on two facades 8 m either side of a street heading along yaw = 0.3 rad."""
    rng = np.random.default_rng(seed)
    along, up = rng.uniform(15.0, 45.0, n), rng.uniform(0.5, 12.0, n)
    side = np.where(np.arange(n) % 2 == 0, 8.0, -8.0)
    c, s = np.cos(0.3), np.sin(0.3)
    return np.column_stack([along * c - side * s, along * s + side * c, up])


def tracks(t: float, T_world_body: np.ndarray, points: np.ndarray, outlier_px) -> FrameTracks:
    T_cw = geometry.invert((T_world_body @ CAL.T_body_camera)[None])
    px = geometry.project(CAL.K, geometry.to_camera(np.repeat(T_cw, len(points), 0), points))
    ids = np.arange(len(points))
    inside = (px[:, 0] > 0) & (px[:, 0] < CAL.width) & (px[:, 1] > 0) & (px[:, 1] < CAL.height)
    ids, px = np.append(ids[inside], OUTLIER), np.vstack([px[inside], outlier_px])
    return FrameTracks(t, ids, px, px.copy(), np.ones(len(ids), bool), True, "ok", 20.0)


def run(config: CameraConfig, n_keyframes: int = 5, step_m: float = 2.0):
    points = scene()
    poses = {k: pose(step_m * k, 0.3) for k in range(n_keyframes)}
    host = Host(poses)
    marks = Landmarks(CAL, config)
    for k in range(n_keyframes):
        state = NodeState(poses[k][:3, :3], poses[k][:3, 3], 0.0, 1.0, 0.0, 0.0)
        marks.on_keyframe(
            k, float(k), tracks(float(k), poses[k], points, [100.0 + 40.0 * k, 200.0]), state, host
        )
    return points, host, marks


@pytest.mark.parametrize("estimate_extrinsic", [True, False])
def test_landmarks_triangulated_at_the_true_points(estimate_extrinsic):
    points, host, marks = run(CameraConfig(estimate_extrinsic=estimate_extrinsic))
    assert marks.stats.n_landmarks >= 30  # of 60 points, some leave the view or lack parallax
    for key, p in host.points.items():
        np.testing.assert_allclose(p, points[gtsam.Symbol(key).index()], atol=1e-6)
    # Every landmark has one projection factor per keyframe that saw it and a range prior; with the
    # mounting estimated they all share its state.
    kind = PROJECTIONS[0 if not estimate_extrinsic else 1]
    projections = [f for f in host.factors if isinstance(f, kind)]
    ranges = [f for f in host.factors if isinstance(f, gtsam.BearingRangeFactor3D)]
    assert len(ranges) == marks.stats.n_landmarks
    assert len(projections) == marks.stats.n_projection_factors
    assert all((EXTRINSIC in f.keys()) is estimate_extrinsic for f in projections)
    values = gtsam.Values()
    for k, T in host.poses.items():
        values.insert(X(k), gtsam.Pose3(T))
    for key, p in host.points.items():
        values.insert(key, point3=p)
    if estimate_extrinsic:
        values.insert(EXTRINSIC, gtsam.Pose3(CAL.T_body_camera))
    errors = [np.linalg.norm(f.unwhitenedError(values)) for f in projections]
    assert max(errors) < 1e-6


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_mounting_prior_sigma_about_each_body_axis(axis):
    """The prior's whitened error for the mounting turned by 0.3 deg about a body axis (x, y or z) is
    0.3 / extrinsic_rotation_sigma_deg, and 1 for the lever arm moved by its sigma."""
    config = CameraConfig(extrinsic_rotation_sigma_deg=1.5, extrinsic_translation_sigma_m=0.04)
    _, prior = Landmarks(CAL, config).extrinsic_prior()
    turn = np.zeros(3)
    turn[axis] = np.radians(0.3)
    T = CAL.T_body_camera.copy()
    T[:3, :3] = gtsam.Rot3.Expmap(turn).matrix() @ T[:3, :3]
    values = gtsam.Values()
    values.insert(EXTRINSIC, gtsam.Pose3(T))
    assert np.linalg.norm(prior.whitenedError(values)) == pytest.approx(0.3 / 1.5, rel=1e-6)
    T = CAL.T_body_camera.copy()
    T[axis, 3] += 0.04
    values.update(EXTRINSIC, gtsam.Pose3(T))
    assert np.linalg.norm(prior.whitenedError(values)) == pytest.approx(1.0, rel=1e-6)


def paired_observations(first: Landmarks, second: Landmarks, rng, n: int = 5):
    """``n`` observations of landmark 1 from keyframe 0 at random pixels, each made by two landmark
    set-ups: yields both factors, Values at a perturbed pose and point with the calibrated mounting, and
    the pixel."""
    T = pose(3.0, 0.3)
    P = T[:3, :3] @ (CAL.T_body_camera[:3, :3] @ [0.5, -0.3, 12.0] + CAL.T_body_camera[:3, 3]) + T[:3, 3]
    for _ in range(n):
        hosts = Host({}), Host({})
        px = rng.uniform([50.0, 50.0], [590.0, 430.0])
        for marks, host in zip((first, second), hosts, strict=True):
            marks._live[1] = 0.0
            marks._observe(host, 0, 1, px, 0.0)
        values = gtsam.Values()
        values.insert(X(0), gtsam.Pose3(T).retract(rng.normal(0.0, 0.02, 6)))
        values.insert(L(1), P + rng.normal(0.0, 0.3, 3))
        values.insert(EXTRINSIC, gtsam.Pose3(CAL.T_body_camera))
        yield hosts[0].factors[0], hosts[1].factors[0], values, px


def test_estimated_mounting_reduces_to_the_fixed_one():
    """At the calibrated mounting, the observation with the mounting as a state has the error and the
    pose and point Jacobians of gtsam's projection factor with the mounting fixed (body_P_sensor)."""
    rng = np.random.default_rng(7)
    marks = Landmarks(CAL, CameraConfig(estimate_extrinsic=True))
    fixed = Landmarks(CAL, CameraConfig(estimate_extrinsic=False))
    value, prior = marks.extrinsic_prior()
    np.testing.assert_allclose(value.matrix(), CAL.T_body_camera)
    assert prior.keys() == [EXTRINSIC]
    for a, b, values, _ in paired_observations(marks, fixed, rng):
        assert isinstance(a, gtsam_unstable.ProjectionFactorPPPCal3_S2)
        assert isinstance(b, gtsam.GenericProjectionFactorCal3_S2)
        np.testing.assert_allclose(a.unwhitenedError(values), b.unwhitenedError(values), atol=1e-9)
        ja, jb = a.linearize(values).jacobian()[0], b.linearize(values).jacobian()[0]
        # columns: a = [X | E | L] (keys in that order), b = [X | L]
        np.testing.assert_allclose(ja[:, :6], jb[:, :6], atol=1e-9)
        np.testing.assert_allclose(ja[:, 12:], jb[:, 6:], atol=1e-9)
        assert np.linalg.norm(ja[:, 6:12]) > 0.0  # the mounting is observed


def test_sliding_track_is_culled_and_never_a_landmark():
    _, host, marks = run(CameraConfig())
    assert L(OUTLIER) not in host.points
    assert marks.stats.n_culled_landmarks >= 1


def test_too_little_parallax_waits():
    """Keyframes 5 cm apart see every point under less than the minimum ray angle: no landmark yet."""
    _, host, marks = run(CameraConfig(), step_m=0.05)
    assert marks.stats.n_landmarks == 0
    assert not host.points


def test_cap_per_keyframe():
    _, _, marks = run(CameraConfig(max_landmarks_per_keyframe=5))
    assert marks.stats.n_landmarks <= 5 * 3  # keyframes 2, 3 and 4 can create landmarks
    assert marks.stats.capped > 0


def test_marginalisation_drops_old_observations_of_live_landmarks():
    """Keyframes 0 and 1 leave: live landmarks lose their observations there (returned as slots to
    remove, remembered as records the batch leaves out); nothing else is touched."""
    _, host, marks = run(CameraConfig())
    marks.placed(host.tags)
    remove = marks.before_update(2.0, host)
    old = [(tag, slot) for tag, slot in host.tags if tag[1] < 2.0]
    assert sorted(remove) == sorted(slot for _, slot in old)
    assert sorted(marks.dropped_records) == sorted(tag[2] for tag, _ in old)
    assert all(isinstance(host.factors[tag[2]], PROJECTIONS) for tag, _ in old)
    assert not host.values.size()  # every landmark is still observed by keyframes 2 to 4
    # At the end of the drive every landmark leaves, its estimate recorded.
    assert marks.before_update(np.inf, host) == []
    assert host.values.size() == marks.stats.n_landmarks


def test_focal_prior_frees_one_scale_and_holds_the_rest():
    """The intrinsics prior's whitened error: 1 for fx and fy scaled together by its sigma, about 1 for
    the principal point moved by the held sigma (0.05 px), and large for the aspect ratio changed by
    1 px in fx alone (its part across the free direction, 1 / sqrt(2) px, against 0.05 px)."""
    value, prior = Landmarks(CAL, CameraConfig(focal_length_sigma_ratio=0.01)).intrinsics_prior()
    np.testing.assert_allclose(value.K(), CAL.K)
    assert prior.keys() == [INTRINSICS]

    def whitened(fx, fy, cx, cy):
        values = gtsam.Values()
        values.insert(INTRINSICS, gtsam.Cal3_S2(fx, fy, 0.0, cx, cy))
        return float(np.linalg.norm(prior.whitenedError(values)))

    f = CAL.fx
    assert whitened(1.01 * f, 1.01 * f, CAL.cx, CAL.cy) == pytest.approx(1.0, rel=1e-4)
    assert whitened(0.99 * f, 0.99 * f, CAL.cx, CAL.cy) == pytest.approx(1.0, rel=1e-4)
    assert whitened(f, f, CAL.cx + 0.05, CAL.cy) == pytest.approx(1.0, rel=1e-4)
    assert whitened(f + 1.0, f, CAL.cx, CAL.cy) == pytest.approx(np.sqrt(0.5) / 0.05, rel=1e-3)


def test_estimated_focal_length_reduces_to_the_fixed_one():
    """At the calibrated intrinsics, the observation with the intrinsics as a state has the error and
    the pose, mounting and point Jacobians of the one that holds them; a focal-length step moves the
    prediction by the pixel's offset from the principal point over the focal length (an independent
    formula: ``u = fx x / z + cx``)."""
    rng = np.random.default_rng(11)
    with_k = Landmarks(CAL, CameraConfig(estimate_focal_length=True))
    held = Landmarks(CAL, CameraConfig())
    value, _ = with_k.intrinsics_prior()
    for a, b, values, px in paired_observations(with_k, held, rng):
        assert isinstance(a, gtsam_unstable.ProjectionFactorPPPCCal3_S2)
        assert isinstance(b, gtsam_unstable.ProjectionFactorPPPCal3_S2)
        values.insert(INTRINSICS, value)
        np.testing.assert_allclose(a.unwhitenedError(values), b.unwhitenedError(values), atol=1e-9)
        ja, jb = a.linearize(values).jacobian()[0], b.linearize(values).jacobian()[0]
        # columns: a = [X | E | L | K], b = [X | E | L] (keys in that order)
        np.testing.assert_allclose(ja[:, :15], jb, atol=1e-9)
        assert np.linalg.norm(ja[:, 15:17]) > 0.0  # the focal lengths are observed
        # The error is linear in fx and fy: a step of 1 px moves the prediction by its offset from the
        # principal point over the focal length.
        uv = a.unwhitenedError(values) + px  # the predicted pixel
        for i, (fx, fy) in enumerate(((CAL.fx + 1.0, CAL.fy), (CAL.fx, CAL.fy + 1.0))):
            values.update(INTRINSICS, gtsam.Cal3_S2(fx, fy, 0.0, CAL.cx, CAL.cy))
            step = a.unwhitenedError(values) + px - uv
            expected = np.zeros(2)
            expected[i] = (uv[i] - (CAL.cx, CAL.cy)[i]) / (CAL.fx, CAL.fy)[i]
            np.testing.assert_allclose(step, expected, atol=1e-9)
        values.update(INTRINSICS, value)


def test_focal_length_needs_the_mounting_state():
    with pytest.raises(ValueError, match="estimate_focal_length needs estimate_extrinsic"):
        CameraConfig(estimate_focal_length=True, estimate_extrinsic=False)


@pytest.mark.parametrize("estimate_focal_length", [False, True])
def test_reslot_finds_every_live_observation_again(estimate_focal_length):
    """After a rebuild the landmarks re-read their observations' slots from the new graph: the same
    (time, record) pairs, now at the graph's own slots, whichever key comes last in the factor."""
    _, host, marks = run(CameraConfig(estimate_focal_length=estimate_focal_length))
    marks.placed(host.tags)
    before = {tid: sorted((t, record) for t, _, record in slots) for tid, slots in marks._slots.items()}
    assert before
    graph = gtsam.NonlinearFactorGraph()
    for f in host.factors:  # slot i holds record i
        graph.push_back(f)
    marks.reslot(graph, [float(k) for k in range(5)])
    assert {tid: sorted((t, r) for t, _, r in slots) for tid, slots in marks._slots.items()} == before
    assert all(slot == record for slots in marks._slots.values() for _, slot, record in slots)
