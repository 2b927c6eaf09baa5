"""VO landmarks of the joint graph: projection factors on keyframe poses, initialised by triangulation.

Every keyframe's inlier tracks (persistent ids from :class:`dr_fg.vo.frontend.FrontEnd`) are kept as
candidate observations. A track seen by ``min_observations`` keyframes still in the smoother's window,
whose first and newest rays differ by ``min_parallax_deg``, is triangulated from the current pose
estimates (two-view DLT, :mod:`dr_fg.vo.geometry`). It becomes a landmark ``L(track id)`` only if it lies
between ``min_depth_m`` and ``max_depth_m`` in front of every observing camera and reprojects within
``max_reprojection_px`` in each; otherwise it is culled. A landmark's later observations are added while
it reprojects within ``gate_reprojection_px`` at the keyframe's predicted pose. Observations are
projection factors (C++, so they cost no Python call in the optimiser) with Huber pixel noise, plus a
weak range prior from the keyframe that created the landmark. With ``estimate_extrinsic`` (the default)
the body-to-camera mounting is a state, ``E(0)`` (Pose3, ``T_body_camera``), shared by every observation
(``ProjectionFactorPPPCal3_S2``), with a prior at the dataset's calibration; otherwise the calibration is
held fixed (``GenericProjectionFactorCal3_S2`` with ``body_P_sensor = T_body_camera``). Why: the wheel
factors hold the car's travel along body x, so a camera whose mounting is off in yaw by even 1 deg sees
every keyframe's travel turned by that angle, and the two pull the trajectory apart. With
``estimate_focal_length`` the intrinsics are a state too, ``K(0)`` (Cal3_S2 with one scale of both
focal lengths free, the rest held by a tight prior; ``ProjectionFactorPPPCCal3_S2``): a focal length
off by ``e`` makes the landmarks see every turn about ``1 / (1 + e)`` times the gyro's. The
observations stay the pixels undistorted with the dataset's intrinsics. Neither state is ever
marginalised (the smoother restamps them at every update).

A landmark's timestamp is its newest observation, so the fixed lag marginalises it once no keyframe in
the window sees it; while it lives on, its observations from keyframes that leave the window are
dropped (:meth:`Landmarks.before_update`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import gtsam
import gtsam_unstable
import numpy as np
from gtsam.symbol_shorthand import E, K, L, X

from dr_fg.graph.builder import NodeState
from dr_fg.graph.config import CameraConfig
from dr_fg.io.containers import CameraCalibration
from dr_fg.vo import geometry
from dr_fg.vo.frontend import FrameTracks

if TYPE_CHECKING:
    from dr_fg.graph.online import OnlineSmoother


@dataclass
class LandmarkCounts:
    """Running counts (JSON-ready through :meth:`Landmarks.counts`)."""

    n_landmarks: int = 0
    n_projection_factors: int = 0
    n_culled_landmarks: int = 0
    n_gated_observations: int = 0
    n_unused_tracks: int = 0
    n_dropped_observations: int = 0
    capped: int = 0


@dataclass
class _Track:
    nodes: list[int] = field(default_factory=list)
    t_s: list[float] = field(default_factory=list)
    px: list[np.ndarray] = field(default_factory=list)


EXTRINSIC = E(0)
"""Key of the estimated body-to-camera mounting (Pose3 ``T_body_camera``)."""
INTRINSICS = K(0)
"""Key of the estimated intrinsics (Cal3_S2: fx, fy, skew, cx, cy, px)."""

_PROJECTION_TYPES = (
    gtsam.GenericProjectionFactorCal3_S2,
    gtsam_unstable.ProjectionFactorPPPCal3_S2,
    gtsam_unstable.ProjectionFactorPPPCCal3_S2,
)
_LANDMARK_CHR = ord("l")
# Skew and principal point are held where the calibration puts them when the focal lengths are
# estimated: the principal point trades against the mounting's yaw and pitch (1 px at fx = 686 is
# 0.08 deg), which the mounting state already takes up. 0.05 px, not tighter: with 1e-3 px the
# smoother's Cholesky failed once on the demo drive (the QR fallback made the run 4x slower).
_HELD_INTRINSICS_SIGMA_PX = 0.05


def _pose(state: NodeState) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = state.R_enu_body, state.p_enu_m
    return T


class Landmarks:
    """Landmark bookkeeping for the online smoother (see module text).

    Parameters
    ----------
    calibration : camera intrinsics (the observations are undistorted pixels of ``K``) and extrinsic
        (held fixed, or the prior of the estimated one: ``config.estimate_extrinsic``).
    config : landmark settings.
    """

    def __init__(self, calibration: CameraCalibration, config: CameraConfig) -> None:
        self.config = config
        self.K = calibration.K
        self._cal = gtsam.Cal3_S2(calibration.fx, calibration.fy, 0.0, calibration.cx, calibration.cy)
        self.T_body_camera = np.asarray(calibration.T_body_camera, dtype=float)  # the estimate, if estimated
        self._body_P_camera = gtsam.Pose3(self.T_body_camera)  # the calibration
        self.estimate_extrinsic = config.estimate_extrinsic
        self.estimate_focal_length = config.estimate_focal_length
        self._noise = gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(config.huber_k),
            gtsam.noiseModel.Isotropic.Sigma(2, config.pixel_sigma_px),
        )
        self._tracks: dict[int, _Track] = {}
        self._live: dict[int, float] = {}  # track id -> newest observation time, s
        # track id -> (observation time, smoother slot, index in the recorded graph)
        self._slots: dict[int, list[tuple[float, int, int]]] = {}
        self._record_of: dict[int, dict[float, int]] = {}  # track id -> time -> record index
        self.dropped_records: list[int] = []  # recorded observations dropped at marginalisation
        self._culled: set[int] = set()  # culled, or marginalised: never a landmark again
        self._cutoff = -np.inf
        self.stats = LandmarkCounts()

    def extrinsic_prior(self) -> tuple[gtsam.Pose3, gtsam.PriorFactorPose3]:
        """The estimated mounting's initial value and prior: the dataset's ``T_body_camera`` with the
        configured rotation and lever-arm sigmas (isotropic, so the frame of Pose3's tangent does not
        matter)."""
        cfg = self.config
        sigmas = np.r_[
            np.full(3, np.radians(cfg.extrinsic_rotation_sigma_deg)),
            np.full(3, cfg.extrinsic_translation_sigma_m),
        ]
        noise = gtsam.noiseModel.Diagonal.Sigmas(sigmas)
        return self._body_P_camera, gtsam.PriorFactorPose3(EXTRINSIC, self._body_P_camera, noise)

    def intrinsics_prior(self) -> tuple[gtsam.Cal3_S2, gtsam.PriorFactorCal3_S2]:
        """The estimated intrinsics' initial value and prior: the dataset's, with the focal lengths free
        by one common scale, ``(fx, fy) = (1 + e) (fx0, fy0)`` with ``e`` of sigma
        ``focal_length_sigma_ratio``, and the pixel aspect ratio, skew and principal point held (to
        ``_HELD_INTRINSICS_SIGMA_PX``). With fx and fy free apart, fy wandered by up to 1.1 % on the
        demo drive: little in a car's motion turns the camera about its x axis, which fy scales."""
        c, ratio, held = self._cal, self.config.focal_length_sigma_ratio, _HELD_INTRINSICS_SIGMA_PX
        f = np.array([c.fx(), c.fy(), 0.0, 0.0, 0.0])
        cov = ratio**2 * np.outer(f, f) + held**2 * np.eye(5)
        return c, gtsam.PriorFactorCal3_S2(INTRINSICS, c, gtsam.noiseModel.Gaussian.Covariance(cov))

    def counts(self) -> dict:
        s = self.stats
        return {
            "n_landmarks": s.n_landmarks,
            "n_projection_factors": s.n_projection_factors,
            "n_culled_landmarks": s.n_culled_landmarks,
            "n_gated_observations": s.n_gated_observations,
            "n_unused_tracks": s.n_unused_tracks,
            "n_observations_dropped_at_marginalisation": s.n_dropped_observations,
            "n_candidates_over_cap": s.capped,
        }

    # ------------------------------------------------------------- keyframes

    def on_keyframe(
        self, k: int, t_s: float, ft: FrameTracks, state: NodeState, host: OnlineSmoother
    ) -> None:
        """Add keyframe node ``k`` (predicted ``state``) observing the inlier tracks of ``ft``."""
        cfg = self.config
        if self.estimate_extrinsic:  # gate and triangulate through the mounting as now estimated
            self.T_body_camera = host.body_T_camera()
        if self.estimate_focal_length:  # ... and through the intrinsics
            self.K = host.camera_K()
        ids = ft.ids[ft.inlier]
        px = ft.px_undistorted[ft.inlier]
        T_cw = geometry.invert(_pose(state) @ self.T_body_camera)
        seen = set(ids.tolist())
        for tid in [t for t in self._tracks if t not in seen]:
            del self._tracks[tid]
            self.stats.n_unused_tracks += 1

        live = np.array([tid in self._live for tid in ids.tolist()], dtype=bool)
        if live.any():
            lids = ids[live]
            P = np.array([host.point_of(L(t)) for t in lids.tolist()])
            uv = geometry.project(self.K, geometry.to_camera(np.repeat(T_cw[None], len(P), 0), P))
            err = np.linalg.norm(uv - px[live], axis=1)
            ok = np.isfinite(err) & (err <= cfg.gate_reprojection_px)
            self.stats.n_gated_observations += int(np.count_nonzero(~ok))
            for tid, p in zip(lids[ok].tolist(), px[live][ok], strict=True):
                self._observe(host, k, tid, p, t_s)

        ready = []
        for tid, p in zip(ids[~live].tolist(), px[~live], strict=True):
            if tid in self._culled:
                continue
            tr = self._tracks.setdefault(tid, _Track())
            keep = [i for i, t in enumerate(tr.t_s) if host.stamp(t) >= self._cutoff]
            tr.nodes = [tr.nodes[i] for i in keep] + [k]
            tr.t_s = [tr.t_s[i] for i in keep] + [t_s]
            tr.px = [tr.px[i] for i in keep] + [p]
            if len(tr.nodes) >= cfg.min_observations:
                ready.append(tid)
        if ready:
            self._triangulate(host, ready, k, state)

    def _triangulate(self, host: OnlineSmoother, ready: list[int], k: int, state: NodeState) -> None:
        cfg = self.config
        poses: dict[int, np.ndarray] = {k: _pose(state) @ self.T_body_camera}

        def T_wc(node: int) -> np.ndarray:
            if node not in poses:
                poses[node] = host.pose_of(node) @ self.T_body_camera
            return poses[node]

        tracks = [self._tracks[t] for t in ready]
        Ta = np.array([T_wc(tr.nodes[0]) for tr in tracks])
        Tb = np.array([T_wc(tr.nodes[-1]) for tr in tracks])
        pa = np.array([tr.px[0] for tr in tracks])
        pb = np.array([tr.px[-1] for tr in tracks])
        angle = geometry.ray_angle_rad(self.K, Ta, pa, Tb, pb)
        wide = angle >= np.radians(cfg.min_parallax_deg)
        if not wide.any():
            return
        idx = np.flatnonzero(wide)
        P = geometry.triangulate_two_view(
            self.K, geometry.invert(Ta[idx]), pa[idx], geometry.invert(Tb[idx]), pb[idx]
        )
        good = np.isfinite(P).all(1)
        for n, i in enumerate(idx.tolist()):
            if not good[n]:
                continue
            tr = tracks[i]
            T_cw = geometry.invert(np.array([T_wc(nd) for nd in tr.nodes]))
            pc = geometry.to_camera(T_cw, np.repeat(P[n][None], len(tr.nodes), 0))
            uv = geometry.project(self.K, pc)
            err = np.linalg.norm(uv - np.array(tr.px), axis=1)
            good[n] = bool(
                (pc[:, 2] >= cfg.min_depth_m).all()
                and (pc[:, 2] <= cfg.max_depth_m).all()
                and np.isfinite(err).all()
                and (err <= cfg.max_reprojection_px).all()
            )
        for n in np.flatnonzero(~good).tolist():
            tid = ready[idx[n]]
            self._culled.add(tid)
            del self._tracks[tid]
            self.stats.n_culled_landmarks += 1
        accepted = np.flatnonzero(good).tolist()
        # Best observed tracks first; the rest wait (they are retried at the next keyframe).
        accepted.sort(key=lambda n: -len(tracks[idx[n]].nodes))
        self.stats.capped += max(0, len(accepted) - cfg.max_landmarks_per_keyframe)
        for n in accepted[: cfg.max_landmarks_per_keyframe]:
            tid = ready[idx[n]]
            tr = self._tracks.pop(tid)
            host.add_value(L(tid), P[n], tr.t_s[-1])
            self._range_prior(host, k, state, tid, P[n])
            self._live[tid] = tr.t_s[-1]
            self.stats.n_landmarks += 1
            for node, p, t in zip(tr.nodes, tr.px, tr.t_s, strict=True):
                self._observe(host, node, tid, p, t)

    def _range_prior(self, host: OnlineSmoother, k: int, state: NodeState, tid: int, P: np.ndarray) -> None:
        """The weak range prior of a new landmark from keyframe k (bearing unconstrained). It is never
        dropped, so a landmark that keeps one observation stays determinate."""
        p_body = state.R_enu_body.T @ (P - state.p_enu_m)
        r = float(np.linalg.norm(p_body))
        noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([1.0, 1.0, self.config.range_prior_ratio * r]))
        factor = gtsam.BearingRangeFactor3D(X(k), L(tid), gtsam.Unit3(p_body), r, noise)
        host.add_factor(factor)

    def _observe(self, host: OnlineSmoother, node: int, tid: int, px: np.ndarray, t_s: float) -> None:
        uv = np.asarray(px, dtype=float)
        if self.estimate_focal_length:
            factor = gtsam_unstable.ProjectionFactorPPPCCal3_S2(
                uv, self._noise, X(node), EXTRINSIC, L(tid), INTRINSICS
            )
        elif self.estimate_extrinsic:
            factor = gtsam_unstable.ProjectionFactorPPPCal3_S2(
                uv, self._noise, X(node), EXTRINSIC, L(tid), self._cal
            )
        else:
            factor = gtsam.GenericProjectionFactorCal3_S2(
                uv, self._noise, X(node), L(tid), self._cal, self._body_P_camera
            )
        newest = max(self._live[tid], t_s)
        self._live[tid] = newest
        host.add_factor(factor, {L(tid): newest}, tag=(tid, t_s))
        self.stats.n_projection_factors += 1

    def reslot(self, factors: gtsam.NonlinearFactorGraph, node_t_s: list[float]) -> None:
        """Re-read the slots of the live landmarks' observations from a rebuilt smoother's graph."""
        self._slots = {}
        for slot in range(factors.size()):
            if not factors.exists(slot):
                continue
            f = factors.at(slot)
            if isinstance(f, _PROJECTION_TYPES):
                kx = f.keys()[0]
                kl = next(k for k in f.keys() if gtsam.Symbol(k).chr() == _LANDMARK_CHR)
                tid = gtsam.Symbol(kl).index()
                if tid in self._live:
                    t = node_t_s[gtsam.Symbol(kx).index()]
                    self._slots.setdefault(tid, []).append((t, slot, self._record_of[tid][t]))

    def placed(self, tagged: list[tuple[tuple[int, float, int], int]]) -> None:
        """The smoother's slots of the observations just added: ``((track id, time, record), slot)``."""
        for (tid, t_s, record), slot in tagged:
            self._slots.setdefault(tid, []).append((t_s, slot, record))
            self._record_of.setdefault(tid, {})[t_s] = record

    # ---------------------------------------------------------------- update

    def before_update(self, cutoff: float, host: OnlineSmoother) -> list[int]:
        """Prepare an update whose marginalisation cutoff is ``cutoff`` (host timestamps).

        Landmarks whose newest observation is stamped before the cutoff leave with the old states: their
        estimate is recorded into ``host.values``. A landmark that stays loses its observations from the
        keyframes that leave (returned as smoother slots to remove): marginalising those keyframes with
        their observations would tie the landmark to the window in a prior fixed at today's estimate,
        and when the Doppler later turns the window's heading that stale prior drags the whole window
        sideways. The dropped observations are remembered in ``dropped_records`` (indices into the
        smoother's recorded graph), and the batch leaves them out too.
        """
        gone = [tid for tid, t in self._live.items() if host.stamp(t) < cutoff]
        for tid in gone:
            host.values.insert(L(tid), point3=host.point_of(L(tid)))
            del self._live[tid]
            self._slots.pop(tid, None)
            self._record_of.pop(tid, None)
            self._culled.add(tid)
        remove = []
        for tid, slots in self._slots.items():
            old = [(slot, record) for t, slot, record in slots if host.stamp(t) < cutoff]
            if old:
                remove.extend(slot for slot, _ in old)
                self.dropped_records.extend(record for _, record in old)
                self._slots[tid] = [entry for entry in slots if host.stamp(entry[0]) >= cutoff]
        self.stats.n_dropped_observations += len(remove)
        self._cutoff = cutoff
        return remove
