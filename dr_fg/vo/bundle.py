"""Sliding-window bundle adjustment of body poses and landmarks, scaled by wheel odometry.

The optimised variables are BODY poses ``X(k)`` (``T_world_body`` of keyframe k) and landmarks ``L(id)``
(world points, keyed by their persistent track id). Factors:

- ``GenericProjectionFactorCal3_S2`` with ``body_P_sensor = T_body_camera`` on every observation of a
  landmark seen by at least two window keyframes, with Huber-robust pixel noise;
- ``RangeFactorPose3`` between consecutive keyframes: the body displacement norm equals the integrated
  wheel distance. This fixes the monocular scale;
- with ``BundleConfig.nonholonomic``, :func:`factors.nonholonomic_factor` over the window's
  keyframes (a row per consecutive pair): the car does not move sideways. A forward camera sees a
  small sideways step much like a small turn (distant points move the same), so without it the
  keyframes wander laterally (on the demo drive a 6.5 cm step within 0.27 s; on synthetic streets
  0.9 cm RMS, 0.37 cm with it). The
  travel direction it holds is the crab angle ``C`` against the body x axis, one more unknown of every
  window (prior: its last estimate, ``crab_walk_deg``): a ``T_body_camera`` whose yaw is e too far
  left gives body poses that travel at +e against their x axis, and a constraint along body x would
  fight the images;
- a tight ``PriorFactorPose3`` on the oldest window pose at its current estimate (the gauge: poses that
  have left the window are final, and the oldest one anchors the rest).

A new keyframe is initialised by PnP against the window's landmarks (:meth:`SlidingWindowBundle.locate`
does the same for frames between keyframes), or, where too few landmarks are seen (start-up), by the
essential matrix to the previous keyframe scaled by the wheel distance. Every such pose must agree with
the wheel-distance motion prior (:mod:`dr_fg.vo.motion_prior`); one that does not is rejected and
counted, except a PnP pose that turns plausibly and only misses the wheel displacement: it is put on the
wheel path with its rotation solved again from there, if most of its landmarks still reproject (counted;
a slightly wrong focal length biases PnP positions, not rotations). When neither gives an accepted pose
but the keyframe still shares tracks with the previous one, it starts at the wheel-propagated pose and
the adjustment places it ("prior"); when it shares none (the front end restarted its tracks) the window
restarts there (a re-initialisation, counted). An optimisation that leaves a window pose contradicting
the prior is rejected (counted) and the window keeps its previous estimate.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, X

from dr_fg.vo import geometry
from dr_fg.vo.config import BundleConfig
from dr_fg.vo.motion_prior import disagrees, misses_wheel, on_wheel_path, turns_too_far
from factors import nonholonomic_factor

GAUGE_SIGMA = 1e-6  # rad and m: the oldest window pose is held fixed
CRAB = gtsam.symbol("c", 0)  # the crab angle of the non-holonomic factors, shared by every window
TWO_VIEW_RANSAC_PX = 1.0  # Sampson threshold of the start-up essential matrix, undistorted pixels
# An adjustment may move a pose that sat near the motion-prior tolerance slightly past it; only a move
# past this multiple of the tolerance is taken as divergence.
OPTIMISATION_PRIOR_SLACK = 2.0
# A PnP pose moved onto the wheel path keeps this fraction of its supporting landmarks within the
# reprojection threshold when only a calibration bias had moved it (measured >= 0.88 with a focal length
# 0.5 % off), and about half when the images really were taken elsewhere.
WHEEL_PLACED_SUPPORT = 0.75


@dataclass
class _Keyframe:
    serial: int
    frame_index: int
    T_world_body: np.ndarray  # (4, 4)
    ids: np.ndarray  # (M,) int64 track ids, sorted
    px: np.ndarray  # (M, 2) undistorted pixels
    wheel_distance_m: float  # since the previous keyframe (0 for the first of a window)
    factors: dict = field(default_factory=dict)  # track id -> projection factor, built once
    # The factors of the last window graph, and their track ids (sorted): reused while unchanged.
    graph: gtsam.NonlinearFactorGraph = field(default_factory=gtsam.NonlinearFactorGraph)
    graph_ids: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))


@dataclass
class BundleStatistics:
    """Per-keyframe figures of the back end (lists grow by one per added keyframe).

    ``init`` is how the keyframe pose was first guessed: ``"first"``, ``"pnp"``, ``"two_view"``,
    ``"prior"`` (wheel-propagated, placed by the adjustment) or ``"reinit"`` (the window restarted there).
    ``reprojection_rms_px`` is over every observation in the optimised window, before culling; NaN where
    no optimisation ran. ``ba_ms`` is the wall time of building the window's graph and running
    Levenberg-Marquardt. ``n_rejected_pnp`` counts PnP poses (keyframes and located frames) and
    ``n_rejected_two_view`` essential-matrix poses that were found but rejected: too few landmarks in
    front of the camera within the reprojection threshold, or a contradiction of the motion prior.
    ``n_rejected_optimisations`` counts optimisations whose result was discarded for contradicting it.
    ``n_wheel_placed`` counts PnP poses whose position missed the wheel displacement while their rotation
    was plausible: they were moved onto the wheel path and their rotation solved again from there.
    """

    frame_index: list[int] = field(default_factory=list)
    init: list[str] = field(default_factory=list)
    n_landmarks: list[int] = field(default_factory=list)
    n_observations: list[int] = field(default_factory=list)
    n_culled_observations: list[int] = field(default_factory=list)
    reprojection_rms_px: list[float] = field(default_factory=list)
    ba_ms: list[float] = field(default_factory=list)
    crab_rad: list[float] = field(default_factory=list)
    n_failed_optimisations: int = 0
    n_rejected_pnp: int = 0
    n_rejected_two_view: int = 0
    n_rejected_optimisations: int = 0
    n_wheel_placed: int = 0

    @property
    def n_reinitialisations(self) -> int:
        return self.init.count("reinit")


def propagate(T_world_body: np.ndarray, distance_m: float) -> np.ndarray:
    """Move a body pose ``distance_m`` along its own x axis (dead reckoning at constant attitude)."""
    out = T_world_body.copy()
    out[:3, 3] += distance_m * T_world_body[:3, 0]
    return out


class SlidingWindowBundle:
    """Sliding-window bundle adjustment over the last ``window_keyframes`` keyframes.

    Parameters
    ----------
    K : (3, 3) pinhole intrinsics of the undistorted pixel observations.
    T_body_camera : (4, 4) maps camera-frame points into the body frame.
    T_world_body_initial : (4, 4) body pose given to the first keyframe (the VO's frame origin).
    config : back-end settings; defaults when None.
    """

    def __init__(
        self,
        K: np.ndarray,
        T_body_camera: np.ndarray,
        T_world_body_initial: np.ndarray,
        config: BundleConfig | None = None,
    ) -> None:
        self.config = config or BundleConfig()
        self.K = np.asarray(K, dtype=float)
        self.T_body_camera = np.asarray(T_body_camera, dtype=float)
        self._T_camera_body = geometry.invert(self.T_body_camera)
        self._T_initial = np.asarray(T_world_body_initial, dtype=float)
        self._cal = gtsam.Cal3_S2(self.K[0, 0], self.K[1, 1], self.K[0, 1], self.K[0, 2], self.K[1, 2])
        self._body_P_camera = gtsam.Pose3(self.T_body_camera)
        self._pixel_noise = gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(self.config.huber_k),
            gtsam.noiseModel.Isotropic.Sigma(2, self.config.pixel_sigma_px),
        )
        self._gauge_noise = gtsam.noiseModel.Isotropic.Sigma(6, GAUGE_SIGMA)
        self._window: list[_Keyframe] = []
        self._final: list[_Keyframe] = []
        self._landmarks: dict[int, np.ndarray] = {}
        self._serial = 0
        self._crab_rad = 0.0
        self.stats = BundleStatistics()

    # ------------------------------------------------------------------ public

    def add_keyframe(self, frame_index: int, ids: np.ndarray, px: np.ndarray, wheel_distance_m: float) -> str:
        """Add a keyframe and re-optimise the window.

        Parameters
        ----------
        frame_index : index of the frame in the sequence (kept with the pose).
        ids : (M,) persistent track ids of the inlier observations.
        px : (M, 2) their undistorted pixel coordinates.
        wheel_distance_m : wheel distance travelled since the previous keyframe, m (ignored for the first).

        Returns
        -------
        How the keyframe pose was initialised: ``"first"``, ``"pnp"``, ``"two_view"``, ``"prior"`` or
        ``"reinit"``.
        """
        order = np.argsort(ids, kind="stable")
        ids = np.asarray(ids, dtype=np.int64)[order]
        px = np.asarray(px, dtype=float)[order]
        if not self._window and not self._final:
            init, T = "first", self._T_initial.copy()
        else:
            init, T = self._initial_pose(ids, px, wheel_distance_m)
        if init == "reinit":
            for old in self._window:
                self._retire(old)
            self._window = []
            self._landmarks.clear()
        kf = _Keyframe(self._serial, frame_index, T, ids, px, wheel_distance_m if self._window else 0.0)
        self._serial += 1
        self._window.append(kf)
        if len(self._window) > self.config.window_keyframes:
            self._retire(self._window.pop(0))
            self._window[0].wheel_distance_m = 0.0
        self.stats.frame_index.append(frame_index)
        self.stats.init.append(init)
        self._optimise()
        return init

    def _retire(self, k: _Keyframe) -> None:
        # A keyframe that leaves the window keeps only its pose, so a long drive does not hoard factors.
        k.factors.clear()
        k.graph, k.graph_ids = gtsam.NonlinearFactorGraph(), k.graph_ids[:0]
        k.ids, k.px = k.ids[:0], k.px[:0]
        self._final.append(k)

    def keyframe_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """All keyframes so far: frame indices (K,) and body poses ``T_world_body`` (K, 4, 4).

        Keyframes that left the window carry their final estimate; window keyframes their current one.
        """
        kfs = self._final + self._window
        if not kfs:
            return np.zeros(0, dtype=np.int64), np.zeros((0, 4, 4))
        return np.array([k.frame_index for k in kfs]), np.stack([k.T_world_body for k in kfs])

    def locate(self, ids: np.ndarray, px: np.ndarray, wheel_distance_m: float) -> np.ndarray | None:
        """Body pose ``T_world_body`` (4, 4) of a non-keyframe by PnP against the window's landmarks.

        Parameters
        ----------
        ids : (M,) track ids of the frame's inlier observations.
        px : (M, 2) their undistorted pixels.
        wheel_distance_m : wheel distance travelled since the newest keyframe, m (the motion prior).

        Returns
        -------
        The pose, or None when fewer than ``pnp_min_points`` landmarks are seen or the pose is rejected
        (counted in ``stats.n_rejected_pnp``). The window is unchanged.
        """
        if not self._window:
            return None
        ids, px = np.asarray(ids, dtype=np.int64), np.asarray(px, dtype=float)
        return self._accepted_pnp(ids, px, self._window[-1].T_world_body, wheel_distance_m)

    @property
    def last_keyframe(self) -> tuple[int, np.ndarray] | None:
        """Frame index and current body pose (4, 4) of the newest keyframe, or None before the first."""
        if not self._window:
            return None
        return self._window[-1].frame_index, self._window[-1].T_world_body.copy()

    @property
    def crab_rad(self) -> float:
        """The non-holonomic factors' crab angle (rad): the direction of travel against the body x axis
        that ``T_body_camera`` gives; 0 without the constraint."""
        return self._crab_rad

    @property
    def n_landmarks(self) -> int:
        """Landmarks currently held (triangulated and still observed in the window)."""
        return len(self._landmarks)

    def landmarks(self) -> tuple[np.ndarray, np.ndarray]:
        """The landmarks currently held: track ids (N,) in increasing order and positions ``p_world_m``
        (N, 3) in the VO's world frame, m."""
        ids = np.array(sorted(self._landmarks), dtype=np.int64)
        if ids.size == 0:
            return ids, np.zeros((0, 3))
        return ids, np.stack([self._landmarks[i] for i in ids.tolist()])

    # ----------------------------------------------------------- initialisation

    def _T_camera_world(self, T_world_body: np.ndarray) -> np.ndarray:
        return self._T_camera_body @ geometry.invert(T_world_body)

    def _initial_pose(
        self, ids: np.ndarray, px: np.ndarray, wheel_distance_m: float
    ) -> tuple[str, np.ndarray]:
        prev = self._window[-1]
        if np.intersect1d(prev.ids, ids, assume_unique=True).size < self.config.pnp_min_points:
            return "reinit", propagate(prev.T_world_body, wheel_distance_m)
        T = self._accepted_pnp(ids, px, prev.T_world_body, wheel_distance_m)
        if T is not None:
            return "pnp", T
        T = self._two_view(prev, ids, px, wheel_distance_m)
        if T is not None:
            if not disagrees(prev.T_world_body, T, wheel_distance_m, self.config):
                return "two_view", T
            self.stats.n_rejected_two_view += 1
        return "prior", propagate(prev.T_world_body, wheel_distance_m)

    def _accepted_pnp(
        self, ids: np.ndarray, px: np.ndarray, T_ref: np.ndarray, wheel_distance_m: float
    ) -> np.ndarray | None:
        """PnP pose that is supported by enough landmarks and agrees with the motion prior from ``T_ref``.

        A pose that turns plausibly but whose position misses the wheel displacement is moved onto the
        wheel path and its rotation solved again from there (counted in ``stats.n_wheel_placed``): a
        focal length a fraction of a percent off biases PnP positions by that fraction of the landmark
        depth, tens of centimetres, and rejecting such poses in a corner starts keyframes at the
        wheel-propagated pose without any turn. None when too few landmarks are seen, or when rejected
        (counted in ``stats.n_rejected_pnp``).
        """
        T, obj, img = self._pnp(ids, px)
        if T is None:
            return None
        d = wheel_distance_m
        if len(obj) >= self.config.pnp_min_points and not turns_too_far(T_ref, T, d, self.config):
            if not misses_wheel(T_ref, T, d, self.config):
                return T
            T = self._rotation_on_wheel_path(T_ref, T, d, obj, img)
            n_kept = np.count_nonzero(self._supports(T, obj, img))
            enough = max(self.config.pnp_min_points, WHEEL_PLACED_SUPPORT * len(obj))
            if n_kept >= enough and not turns_too_far(T_ref, T, d, self.config):
                self.stats.n_wheel_placed += 1
                return T
        self.stats.n_rejected_pnp += 1
        return None

    def _rotation_on_wheel_path(
        self, T_ref: np.ndarray, T: np.ndarray, wheel_distance_m: float, obj: np.ndarray, img: np.ndarray
    ) -> np.ndarray:
        """Body pose on the wheel path from ``T_ref`` whose attitude best aligns the bearings of the
        landmarks ``obj`` (S, 3) from its camera centre with those of their pixels ``img`` (S, 2). The
        path's direction depends on the attitude, so the two are solved in turn (three rounds: the
        direction changes by the small rotation update only)."""
        rays = geometry.bearings(self.K, img)
        for _ in range(3):
            T = on_wheel_path(T_ref, T, wheel_distance_m)
            centre = (T @ self.T_body_camera)[:3, 3]
            to_points = obj - centre
            to_points /= np.linalg.norm(to_points, axis=1, keepdims=True)
            R_cw = geometry.rotation_aligning(to_points, rays)
            T_wc = np.eye(4)
            T_wc[:3, :3], T_wc[:3, 3] = R_cw.T, centre
            T = T_wc @ self._T_camera_body
        return on_wheel_path(T_ref, T, wheel_distance_m)

    def _pnp(self, ids: np.ndarray, px: np.ndarray) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
        """RANSAC PnP against the known landmarks, refined on its inliers: the body pose and the landmarks
        (S, 3) and pixels (S, 2) that support it (in front of the camera, within the reprojection
        threshold); None and empty arrays when too few landmarks are seen or RANSAC finds nothing."""
        cfg = self.config
        none = None, np.zeros((0, 3)), np.zeros((0, 2))
        known = np.array([i in self._landmarks for i in ids.tolist()], dtype=bool)
        if known.sum() < cfg.pnp_min_points:
            return none
        obj = np.stack([self._landmarks[i] for i in ids[known].tolist()])
        img = px[known]
        # No extrinsic guess: seeded iterative PnP can settle on a mirrored pose with the points behind
        # the camera. SQPnP hypotheses are globally optimal for their sample.
        ok, rvec, tvec, inliers = cv2.solvePnPRansac(
            obj,
            img,
            self.K,
            None,
            iterationsCount=100,
            reprojectionError=cfg.max_reprojection_px,
            confidence=0.999,
            flags=cv2.SOLVEPNP_SQPNP,
        )
        if not ok or inliers is None or len(inliers) < cfg.pnp_min_points:
            return none
        inl = inliers[:, 0]
        rvec, tvec = cv2.solvePnPRefineLM(obj[inl], img[inl], self.K, None, rvec, tvec)
        T_cw = np.eye(4)
        T_cw[:3, :3] = cv2.Rodrigues(rvec)[0]
        T_cw[:3, 3] = tvec[:, 0]
        T = geometry.invert(T_cw) @ self._T_camera_body
        support = self._supports(T, obj, img)
        return T, obj[support], img[support]

    def _supports(self, T_world_body: np.ndarray, obj: np.ndarray, img: np.ndarray) -> np.ndarray:
        """Which landmarks (S, 3) project within the reprojection threshold of their pixels (S, 2) from
        the body pose, in front of the camera. OpenCV's PnP inlier test ignores which side of the camera
        a point lies on (project() gives NaN behind)."""
        T_cw = self._T_camera_world(T_world_body)
        pc = geometry.to_camera(np.repeat(T_cw[None], len(obj), axis=0), obj)
        err = np.linalg.norm(geometry.project(self.K, pc) - img, axis=1)
        return (err <= self.config.max_reprojection_px) & (pc[:, 2] > self.config.min_depth_m)

    def _two_view(self, prev: _Keyframe, ids: np.ndarray, px: np.ndarray, wheel_distance_m: float):
        common, ia, ib = np.intersect1d(prev.ids, ids, assume_unique=True, return_indices=True)
        if common.size < self.config.pnp_min_points or abs(wheel_distance_m) < 1e-9:
            return None
        pa, pb = prev.px[ia], px[ib]
        E, mask = cv2.findEssentialMat(pa, pb, self.K, cv2.RANSAC, 0.999, TWO_VIEW_RANSAC_PX)
        if E is None or E.shape[0] < 3:
            return None
        E = E[:3]  # stacked solutions come only from minimal input: take the first
        n_good, R, t, _ = cv2.recoverPose(E, pa, pb, self.K, mask=mask)
        if n_good < self.config.pnp_min_points:
            return None
        T_b_a = np.eye(4)  # camera b (new) from camera a (previous keyframe)
        T_b_a[:3, :3] = R
        T_b_a[:3, 3] = t[:, 0] * abs(wheel_distance_m)
        T_world_camera_a = prev.T_world_body @ self.T_body_camera
        return T_world_camera_a @ geometry.invert(T_b_a) @ self._T_camera_body

    # ------------------------------------------------------------ optimisation

    def _gather(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Window observations: keyframe position in the window, track id, pixel; sorted by id."""
        kf = np.concatenate([np.full(k.ids.size, w) for w, k in enumerate(self._window)]).astype(np.int64)
        ids = np.concatenate([k.ids for k in self._window])
        px = np.concatenate([k.px for k in self._window])
        order = np.lexsort((kf, ids))
        return kf[order], ids[order], px[order]

    def _triangulate_new(self, kf: np.ndarray, ids: np.ndarray, px: np.ndarray, T_cw: np.ndarray) -> None:
        """Triangulate tracks without a landmark from their two window views furthest apart."""
        uniq, first, counts = np.unique(ids, return_index=True, return_counts=True)
        new = np.array([i not in self._landmarks for i in uniq.tolist()], dtype=bool) & (counts >= 2)
        if not new.any():
            return
        a = first[new]
        b = a + counts[new] - 1
        T_wc = geometry.invert(T_cw)
        angle = geometry.ray_angle_rad(self.K, T_wc[kf[a]], px[a], T_wc[kf[b]], px[b])
        ok = angle >= np.radians(self.config.min_parallax_deg)
        a, b = a[ok], b[ok]
        if a.size == 0:
            return
        p = geometry.triangulate_two_view(self.K, T_cw[kf[a]], px[a], T_cw[kf[b]], px[b])
        good = np.all(np.isfinite(p), axis=1)
        for obs in (a, b):
            pc = geometry.to_camera(T_cw[kf[obs]], np.nan_to_num(p))
            err = np.linalg.norm(geometry.project(self.K, pc) - px[obs], axis=1)
            good &= (pc[:, 2] > self.config.min_depth_m) & (pc[:, 2] < self.config.max_depth_m)
            good &= err < self.config.max_reprojection_px
        for i, pt in zip(ids[a[good]].tolist(), p[good], strict=True):
            self._landmarks[i] = pt

    def _optimise(self) -> None:
        cfg = self.config
        kf, ids, px = self._gather()
        # Landmarks no window keyframe sees any more are forgotten.
        seen = set(np.unique(ids).tolist())
        for i in [i for i in self._landmarks if i not in seen]:
            del self._landmarks[i]
        if len(self._window) < 2:
            self._record(0, 0, 0, float("nan"), 0.0)
            return
        T_cw = np.stack([self._T_camera_world(k.T_world_body) for k in self._window])
        self._triangulate_new(kf, ids, px, T_cw)

        uniq, inverse, counts = np.unique(ids, return_inverse=True, return_counts=True)
        ok = (counts >= cfg.min_landmark_views) & np.array([i in self._landmarks for i in uniq.tolist()])
        usable = uniq[ok].tolist()
        use = ok[inverse]
        kf_u, ids_u, px_u = kf[use], ids[use], px[use]

        t0 = time.perf_counter()
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        for w, k in enumerate(self._window):
            values.insert(X(k.serial), gtsam.Pose3(k.T_world_body))
            if w == 0:
                graph.add(gtsam.PriorFactorPose3(X(k.serial), gtsam.Pose3(k.T_world_body), self._gauge_noise))
            else:
                d = abs(k.wheel_distance_m)
                sigma = max(cfg.wheel_sigma_ratio * d, cfg.wheel_sigma_floor_m)
                graph.add(
                    gtsam.RangeFactorPose3(
                        X(self._window[w - 1].serial),
                        X(k.serial),
                        d,
                        gtsam.noiseModel.Isotropic.Sigma(1, sigma),
                    )
                )
        if cfg.nonholonomic:
            self._add_nonholonomic(graph, values)
        for i in usable:
            values.insert(L(i), self._landmarks[i])
        for w, k in enumerate(self._window):
            graph.push_back(self._keyframe_graph(k, ids_u[kf_u == w]))
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(cfg.lm_max_iterations)
        params.setRelativeErrorTol(cfg.lm_relative_tolerance)
        if cfg.elimination == "schur":
            params.setLinearSolverType("SEQUENTIAL_CHOLESKY")
            ordering = gtsam.Ordering()
            for i in usable:
                ordering.push_back(L(i))
            for k in self._window:
                ordering.push_back(X(k.serial))
            if cfg.nonholonomic:
                ordering.push_back(CRAB)
            params.setOrdering(ordering)
        try:
            result = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
        except RuntimeError:
            # An indeterminate system (e.g. a keyframe that sees no landmark): keep the initial guess.
            self.stats.n_failed_optimisations += 1
            result = values
        ba_ms = 1e3 * (time.perf_counter() - t0)

        T_before = np.stack([k.T_world_body for k in self._window])
        T_after = np.stack([result.atPose3(X(k.serial)).matrix() for k in self._window])
        if self._contradicts_prior(T_after, T_before):
            self.stats.n_rejected_optimisations += 1
        else:
            for k, T in zip(self._window, T_after, strict=True):
                k.T_world_body = T
            for i in usable:
                self._landmarks[i] = result.atPoint3(L(i))
            if cfg.nonholonomic:
                self._crab_rad = result.atDouble(CRAB)
        p_used = np.stack([self._landmarks[i] for i in usable]) if usable else np.zeros((0, 3))
        n_culled, rms = self._cull(kf_u, ids_u, px_u, p_used[np.searchsorted(uniq[ok], ids_u)])
        self._record(len(usable), int(ids_u.size), n_culled, rms, ba_ms)

    def _add_nonholonomic(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> None:
        """The window's non-holonomic factor (one chain over its keyframes) and the crab angle with its
        prior at the last estimate."""
        cfg = self.config
        d = np.abs([k.wheel_distance_m for k in self._window[1:]])
        sigmas = np.maximum(cfg.nonholonomic_sigma_ratio * d, cfg.wheel_sigma_floor_m)
        keys = [X(k.serial) for k in self._window]
        graph.add(nonholonomic_factor(keys, CRAB, gtsam.noiseModel.Diagonal.Sigmas(sigmas)))
        values.insert(CRAB, self._crab_rad)
        walk = gtsam.noiseModel.Isotropic.Sigma(1, np.radians(cfg.crab_walk_deg))
        graph.add(gtsam.PriorFactorDouble(CRAB, self._crab_rad, walk))

    def _contradicts_prior(self, T_after: np.ndarray, T_before: np.ndarray) -> bool:
        """Whether an optimisation left a consecutive window pair contradicting the motion prior (with
        ``OPTIMISATION_PRIOR_SLACK``) that agreed with it before (a diverged or mis-converged adjustment)."""
        d = np.array([k.wheel_distance_m for k in self._window[1:]])
        slack = OPTIMISATION_PRIOR_SLACK
        bad_after = disagrees(T_after[:-1], T_after[1:], d, self.config, slack)
        bad_before = disagrees(T_before[:-1], T_before[1:], d, self.config, slack)
        return bool(np.any(bad_after & ~bad_before))

    def _keyframe_graph(self, k: _Keyframe, track_ids: np.ndarray) -> gtsam.NonlinearFactorGraph:
        """The keyframe's projection factors on the given landmarks (sorted track ids it observes).

        Adding factors one by one dominates the Python cost of a window, and a keyframe's set changes
        little between windows: its graph only grows by new landmarks, and is rebuilt when one left.
        """
        # Both id lists are sorted and unique: membership by binary search (np.isin sorts again).
        pos = np.minimum(np.searchsorted(track_ids, k.graph_ids), max(track_ids.size - 1, 0))
        if track_ids.size and np.array_equal(track_ids[pos], k.graph_ids):
            fresh = np.ones(track_ids.size, dtype=bool)
            fresh[pos] = False
            new = track_ids[fresh]
        else:
            k.graph, new = gtsam.NonlinearFactorGraph(), track_ids
        rows = np.searchsorted(k.ids, new)
        for i, uv in zip(new.tolist(), k.px[rows], strict=True):
            f = k.factors.get(i)
            if f is None:
                f = gtsam.GenericProjectionFactorCal3_S2(
                    uv, self._pixel_noise, X(k.serial), L(i), self._cal, self._body_P_camera
                )
                k.factors[i] = f
            k.graph.add(f)
        k.graph_ids = track_ids
        return k.graph

    def _cull(self, kf: np.ndarray, ids: np.ndarray, px: np.ndarray, p: np.ndarray) -> tuple[int, float]:
        """Drop observations with a large reprojection error and landmarks behind or too near a camera.

        ``p`` (N, 3) is the landmark of each observation. Returns the number of observations removed
        and the reprojection RMS (px) before removal.
        """
        if ids.size == 0:
            return 0, float("nan")
        cfg = self.config
        T_cw = np.stack([self._T_camera_world(k.T_world_body) for k in self._window])
        pc = geometry.to_camera(T_cw[kf], p)
        err = np.linalg.norm(geometry.project(self.K, pc) - px, axis=1)
        rms = float(np.sqrt(np.nanmean(err**2))) if np.isfinite(err).any() else float("nan")
        bad_depth = (pc[:, 2] < cfg.min_depth_m) | (pc[:, 2] > cfg.max_depth_m)
        for i in set(ids[bad_depth].tolist()):
            del self._landmarks[i]
        bad_obs = ~(err <= cfg.max_reprojection_px) | bad_depth
        for w in np.unique(kf[bad_obs]).tolist():
            k = self._window[w]
            drop = ids[bad_obs & (kf == w)]
            keep = ~np.isin(k.ids, drop)
            k.ids, k.px = k.ids[keep], k.px[keep]
            for i in drop.tolist():
                k.factors.pop(i, None)
        return int(bad_obs.sum()), rms

    def _record(self, n_landmarks: int, n_obs: int, n_culled: int, rms: float, ba_ms: float) -> None:
        s = self.stats
        s.n_landmarks.append(n_landmarks)
        s.n_observations.append(n_obs)
        s.n_culled_observations.append(n_culled)
        s.reprojection_rms_px.append(rms)
        s.ba_ms.append(ba_ms)
        s.crab_rad.append(self._crab_rad)
