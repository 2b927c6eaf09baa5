"""Online joint smoother: the drive in time order, iSAM2 over a fixed lag.

Events (GNSS epochs and camera frames) are consumed in time order. Every camera frame goes through the
visual front end; a keyframe becomes a node (or shares the node of a GNSS epoch within
``merge_tolerance_s``), and its tracks feed the landmarks (:mod:`dr_fg.graph.landmarks`; with them
the camera mounting, a state that is restamped at every update so the lag never takes it). Every GNSS
epoch becomes a node with its stacked Doppler factor, and then the smoother is updated once
(``gtsam.IncrementalFixedLagSmoother``): the newest pose after that update is the epoch's *filtered*
pose. States older than the lag are marginalised; a node's estimate just before it leaves the window is
its *smoothed* (fixed-lag) estimate.

Why the bound matters: a ``CustomFactor`` called inside ``ISAM2.update`` receives a copy of the whole
Values, so the cost of an update grows with the number of states held. The fixed lag keeps that number
constant over the drive, and the stacked Doppler factor keeps the Python factors per epoch at four.

The heading starts unknown: :mod:`dr_fg.graph.heading_init` resolves it from the first window with
motion, and the smoother starts from that guess. The epochs of that first window are therefore processed
once the window is complete (in a burst), like a receiver that starts filtering after initialisation.

For the offline batch the smoother also keeps every factor it added (``graph``) and every state's
smoothed estimate (``values``).
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field, replace
from functools import partial

import gtsam
import numpy as np

from dr_fg.antenna import antenna_motion
from dr_fg.camera_timing import ImageYaw, ImageYawChain
from dr_fg.errors import EstimationError
from dr_fg.graph.builder import DopplerFactorRecord, FactorBuilder, NodeState, node_keys, segment_keys
from dr_fg.graph.config import JointConfig, SmootherConfig
from dr_fg.graph.doppler import DopplerRows, doppler_rows
from dr_fg.graph.heading_init import HeadingInit, initial_heading, window_end
from dr_fg.graph.inputs import CanIntegrals, JointInputs
from dr_fg.graph.landmarks import EXTRINSIC, INTRINSICS, Landmarks
from dr_fg.io.containers import gaps
from dr_fg.vo.ahead import TracksAhead
from dr_fg.vo.config import FrontEndConfig
from dr_fg.vo.frontend import STATUS_FAILED


@dataclass
class NodeLog:
    """Per-node series (one entry per node, in time order)."""

    t_s: list[float] = field(default_factory=list)
    epoch: list[int] = field(default_factory=list)  # GNSS epoch index, -1 for a keyframe-only node
    frame: list[int] = field(default_factory=list)  # camera keyframe index, -1 for an epoch-only node
    segment: list[int] = field(default_factory=list)  # segment of the slowly varying states


@dataclass(frozen=True)
class OnlineResult:
    """What the online smoother produced.

    Attributes
    ----------
    node_t_s : (N,) node times, s. node_epoch, node_frame : (N,) GNSS epoch / keyframe index or -1.
    node_segment : (N,) segment of each node's scale, bias and drift slope.
    smoothed : per node, the fixed-lag estimate (:class:`NodeState`), in node order.
    filtered_t_s : (M,) GNSS epoch times with an update. filtered_R_enu_body (M, 3, 3), filtered_p_enu_m
        (M, 3) : the newest pose right after each update.
    update_s : (M,) wall time of each update (graph building, front end excluded, and iSAM2), s.
    frontend_s : total front-end time, s.
    graph : every factor added, for the batch. values : every state's smoothed estimate.
    dropped : indices into ``graph`` of the landmark observations the smoother dropped when their
        keyframe left the window (see :meth:`dr_fg.graph.landmarks.Landmarks.before_update`).
    doppler : the stacked Doppler factors with their epochs and satellite columns.
    heading_init : the initial heading guess.
    T_body_camera : (4, 4) the estimated body-to-camera mounting at the end of the drive, or None where
        it is held fixed (or there is no camera).
    K : (3, 3) the estimated intrinsics at the end of the drive, px, or None where they are held fixed.
    rejection_weight : robust weight below which a Doppler measurement counts as rejected.
    counts : JSON-ready counts (epochs used / outside the CAN span / without satellites, landmarks ...).
    image_yaw : the frames' body yaw from the images alone (:class:`dr_fg.camera_timing.ImageYawChain`),
        or None without a camera.
    """

    node_t_s: np.ndarray
    node_epoch: np.ndarray
    node_frame: np.ndarray
    node_segment: np.ndarray
    smoothed: list[NodeState]
    filtered_t_s: np.ndarray
    filtered_R_enu_body: np.ndarray
    filtered_p_enu_m: np.ndarray
    update_s: np.ndarray
    frontend_s: float
    graph: gtsam.NonlinearFactorGraph
    values: gtsam.Values
    dropped: np.ndarray
    doppler: list[DopplerFactorRecord]
    heading_init: HeadingInit
    rejection_weight: float
    counts: dict
    T_body_camera: np.ndarray | None = None
    K: np.ndarray | None = None
    image_yaw: ImageYaw | None = None

    def batch_graph(self) -> gtsam.NonlinearFactorGraph:
        """The factors the smoother itself used: ``graph`` without the ``dropped`` observations.

        The offline batch optimises this set. Measured on simulated Shinjuku drives, the batch over every
        observation is erratic (better on one drive, three times worse on another: long tracks then tie
        distant keyframes with the tracker's correlated errors), while the batch over the smoother's own
        set is never worse than the smoother.
        """
        if self.dropped.size == 0:
            return self.graph
        keep = np.ones(self.graph.size(), dtype=bool)
        keep[self.dropped] = False
        out = gtsam.NonlinearFactorGraph()
        for i in np.flatnonzero(keep).tolist():
            out.push_back(self.graph.at(i))
        return out


def _frame_pairs(t_epoch: np.ndarray, t_frame: np.ndarray, tol_s: float) -> np.ndarray:
    """For each frame, the GNSS epoch within ``tol_s`` (-1 if none)."""
    if t_epoch.size == 0 or t_frame.size == 0:
        return np.full(t_frame.size, -1)
    i = (
        np.clip(np.searchsorted(t_epoch, t_frame), 1, t_epoch.size - 1)
        if t_epoch.size > 1
        else np.zeros(t_frame.size, int)
    )
    before = np.clip(i - 1, 0, None)
    nearest = np.where(np.abs(t_epoch[before] - t_frame) <= np.abs(t_epoch[i] - t_frame), before, i)
    return np.where(np.abs(t_epoch[nearest] - t_frame) <= tol_s, nearest, -1)


class OnlineSmoother:
    """The online joint smoother over one drive; :meth:`run` processes it and returns the result.

    Parameters
    ----------
    inputs : the drive's measurements.
    config : the joint graph's settings; defaults when None.
    frontend : settings of the visual front end (the run's VO front end); defaults when None.
    """

    def __init__(
        self, inputs: JointInputs, config: JointConfig | None = None, frontend: FrontEndConfig | None = None
    ) -> None:
        self.inputs = inputs
        self.config = config or JointConfig()
        self.frontend_config = frontend
        self.rows = doppler_rows(inputs.gnss, self.config.doppler)
        self.builder = FactorBuilder(inputs, self.rows, self.config)
        self.smoother = _fixed_lag(self.config.smoother, self.config.smoother.factorization)
        self.n_fallbacks = 0
        self.graph = gtsam.NonlinearFactorGraph()
        self.values = gtsam.Values()
        self.nodes = NodeLog()
        self.doppler: list[DopplerFactorRecord] = []
        self._smoothed: dict[int, NodeState] = {}
        self._new_factors = gtsam.NonlinearFactorGraph()
        self._new_values = gtsam.Values()
        self._new_stamps: dict[int, float] = {}
        self._new_tags: list = []  # per new factor: None, or a landmark observation's tag
        self._queue: deque[tuple[float, int]] = deque()  # (time, node) not yet recorded, in time order
        self._last: NodeState | None = None
        self._can_prev = (0.0, 0.0, 0.0, 0.0)  # CAN integrals (and gap time) at the newest node
        self._segment_start = 0.0  # time of the newest segment's first node, s
        self._t0 = 0.0
        self._hold_until_s = 0.0  # states before this stay until it (the heading initialisation window)
        # headings re-found after CAN gaps, oldest first: (gap end s, heading rad, gyro integral there rad)
        self._after_gaps: deque[tuple[float, float, float]] = deque()
        self._n_after_gaps = 0
        self._cutoff = -np.inf  # the smoother's marginalisation cutoff at the last update (timestamps)
        self._stamps: dict[float, float] = {}  # time (s) -> smoother timestamp
        self.landmarks: Landmarks | None = None

    # ------------------------------------------------------------------ run

    def run(self, progress=None) -> OnlineResult:
        """Process the whole drive. ``progress(i, n)`` is called after each GNSS epoch i of n."""
        inp, cfg = self.inputs, self.config
        g = inp.gnss
        ct = inp.can_t_s
        t_e_all = g.t_gps_s
        in_can = (t_e_all >= ct[0]) & (t_e_all <= ct[-1])
        epochs = np.flatnonzero(in_can)
        if epochs.size < 2:
            raise EstimationError("fewer than 2 GNSS epochs inside the CAN time span")
        t_e = t_e_all[epochs]
        cam = inp.camera if cfg.camera.enabled else None
        if cam is not None:
            t_f_all = np.asarray(cam.t_s, dtype=float)
            frames = np.flatnonzero((t_f_all >= max(ct[0], t_e[0])) & (t_f_all <= ct[-1]))
            t_f = t_f_all[frames]
            self.landmarks = Landmarks(cam.calibration, cfg.camera)
        else:
            frames, t_f = np.zeros(0, int), np.zeros(0)
        pair = _frame_pairs(t_e, t_f, cfg.merge_tolerance_s)
        can_e = CanIntegrals.at(inp, t_e)
        can_f = CanIntegrals.at(inp, t_f)
        self._t0 = float(t_e[0])
        self._hold_until_s = self._t0

        antenna_speed, course_offset = antenna_motion(
            can_e.wheel_speed_mps, can_e.yaw_rate_radps, inp.lever_arm_body_m
        )
        heading_from = partial(self._heading_from, t_e, epochs, can_e, antenna_speed, course_offset)
        init = heading_from(0)
        self._hold_until_s = init.t_end_s
        self._after_gaps = deque(self._headings_after_gaps(t_e, can_e, heading_from))
        self._n_after_gaps = 0
        self._stamps.clear()
        if self._estimates_extrinsic():
            value, prior = self.landmarks.extrinsic_prior()
            self._new_values.insert(EXTRINSIC, value)
            self._add(prior)
        if self._estimates_intrinsics():
            value, prior = self.landmarks.intrinsics_prior()
            self._new_values.insert(INTRINSICS, value)
            self._add(prior)
        c, s = np.cos(init.heading0_rad), np.sin(init.heading0_rad)
        first = NodeState(
            R_enu_body=np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]),
            p_enu_m=np.asarray(inp.p0_enu_m, dtype=float),
            drift_mps=init.drift0_mps,
            scale=1.0,
            bias_radps=0.0,
            slope_mps2=init.slope_mps2,
        )

        # Merge the two streams: a frame paired with an epoch is handled right before that epoch.
        order = np.concatenate([np.zeros(t_e.size, int), np.ones(t_f.size, int)])
        index = np.concatenate([np.arange(t_e.size), np.arange(t_f.size)])
        times = np.concatenate([t_e, np.where(pair >= 0, t_e[np.maximum(pair, 0)], t_f)])
        events = np.lexsort((-order, times))  # frames (1) before epochs (0) at equal times

        filtered_t, filtered_R, filtered_p, update_s = [], [], [], []
        pending_tracks = None  # keyframe tracks waiting for their paired epoch's node
        n_no_sats = n_in_gap = 0
        calibration = None if cam is None else cam.calibration
        ahead = TracksAhead(calibration, self.frontend_config, t_f, cam, frames, cfg.frontend_queue)
        chain = None if cam is None else ImageYawChain(cam.calibration.T_body_camera[:3, :3])
        with ahead:
            for ev in events.tolist():
                if order[ev] == 1:
                    f = int(index[ev])
                    ft = ahead.next(f)
                    chain.add(ft)
                    if not ft.is_keyframe or ft.status == STATUS_FAILED:
                        continue
                    if pair[f] >= 0:
                        pending_tracks = (int(frames[f]), ft)
                        continue
                    k = self._add_node(float(t_f[f]), -1, int(frames[f]), can_f, f, first)
                    self.landmarks.on_keyframe(k, float(t_f[f]), ft, self._last, self)
                    continue
                e = int(index[ev])
                t0 = time.perf_counter()
                frame = pending_tracks[0] if pending_tracks is not None else -1
                k = self._add_node(float(t_e[e]), int(epochs[e]), frame, can_e, e, first)
                # the antenna's turn about the body origin needs the true rate: the raw one's bias
                # (0.6 deg/s) times a lever arm 1.3 m ahead is 1.4 cm/s sideways, 0.1 deg of heading
                est = self._last
                rec = None
                if can_e.in_gap[e]:  # the factor's wheel speed would be interpolated across the gap
                    n_in_gap += 1
                else:
                    rec = self.builder.doppler(
                        k,
                        self.nodes.segment[k],
                        int(epochs[e]),
                        float(can_e.wheel_speed_mps[e]),
                        (1.0 + est.gyro_scale) * float(can_e.yaw_rate_radps[e]) - est.bias_radps,
                    )
                    n_no_sats += rec is None
                if rec is not None:
                    self._add(rec.factor)
                    self.doppler.append(rec)
                if pending_tracks is not None:
                    self.landmarks.on_keyframe(k, float(t_e[e]), pending_tracks[1], self._last, self)
                    pending_tracks = None
                self._update(int(epochs[e]))
                update_s.append(time.perf_counter() - t0)
                filtered_t.append(float(t_e[e]))
                filtered_R.append(self._last.R_enu_body)
                filtered_p.append(self._last.p_enu_m)
                if progress is not None:
                    progress(e, t_e.size)
            frontend_s = ahead.busy_s

        self._record_window()
        smoothed = [self._smoothed[k] for k in range(len(self.nodes.t_s))]
        counts = {
            "n_epochs": int(t_e_all.size),
            "n_epochs_outside_can": int(t_e_all.size - epochs.size),
            "n_epochs_without_satellites": n_no_sats,
            "n_epochs_in_can_gaps": n_in_gap,
            "n_headings_after_can_gaps": self._n_after_gaps,
            "n_doppler_measurements": int(sum(r.columns.size for r in self.doppler)),
            "n_doppler_excluded": self.rows.n_excluded,
            "n_nodes": len(self.nodes.t_s),
            "n_keyframe_nodes": int(np.count_nonzero(np.asarray(self.nodes.frame) >= 0)),
            "n_frames": int(t_f.size),
            "n_factorization_fallbacks": self.n_fallbacks,
        }
        if self.landmarks is not None:
            counts.update(self.landmarks.counts())
        return OnlineResult(
            node_t_s=np.asarray(self.nodes.t_s),
            node_epoch=np.asarray(self.nodes.epoch),
            node_frame=np.asarray(self.nodes.frame),
            node_segment=np.asarray(self.nodes.segment),
            smoothed=smoothed,
            filtered_t_s=np.asarray(filtered_t),
            filtered_R_enu_body=np.asarray(filtered_R).reshape(-1, 3, 3),
            filtered_p_enu_m=np.asarray(filtered_p).reshape(-1, 3),
            update_s=np.asarray(update_s),
            frontend_s=frontend_s,
            graph=self.graph,
            values=self.values,
            dropped=np.asarray(self.landmarks.dropped_records if self.landmarks else [], dtype=int),
            doppler=self.doppler,
            heading_init=init,
            rejection_weight=self.builder.rejection_weight,
            counts=counts,
            T_body_camera=self.body_T_camera() if self._estimates_extrinsic() else None,
            K=self.camera_K() if self._estimates_intrinsics() else None,
            image_yaw=None if chain is None else chain.result(),
        )

    # -------------------------------------------------------------- helpers

    def add_factor(self, factor, stamps: dict[int, float] | None = None, tag=None) -> None:
        """Queue a factor (and key timestamps, absolute s) for the next update; used by the landmarks.
        A ``tag`` is handed back with the factor's slot in the smoother
        (:meth:`dr_fg.graph.landmarks.Landmarks.placed`), so that the factor can be removed later."""
        self._add(factor)
        if tag is not None:
            self._new_tags[-1] = (*tag, self.graph.size() - 1)
        if stamps:
            self._new_stamps.update({key: self.stamp(t) for key, t in stamps.items()})

    def add_value(self, key: int, value, t_s: float) -> None:
        """Queue a new state (a landmark) with its timestamp (absolute s)."""
        self._new_values.insert(key, point3=value)
        self._new_stamps[key] = self.stamp(t_s)

    def stamp(self, t_s: float) -> float:
        """The smoother's timestamp of a state at ``t_s`` (absolute s): time since the first node, rounded
        down to ``marginalize_every_s``, so that old states leave the window in batches. States of the
        heading initialisation's window are stamped no earlier than its end minus the lag: they all stay
        until that window has been processed (its headings are only settled by its later epochs)."""
        # Memoised: the landmarks ask for the stamps of the same few keyframe times at every update.
        stamp = self._stamps.get(t_s)
        if stamp is None:
            q = self.config.smoother.marginalize_every_s
            t = max(t_s, self._hold_until_s - self.config.smoother.lag_s)
            stamp = self._stamps[t_s] = float(np.floor((t - self._t0) / q) * q)
        return stamp

    def pose_of(self, k: int) -> np.ndarray:
        """Current estimate (4, 4) ``T_enu_body`` of node ``k`` (pending or in the smoother)."""
        kx, _ = node_keys(k)
        if self._new_values.exists(kx):
            return self._new_values.atPose3(kx).matrix()
        return self.smoother.calculateEstimatePose3(kx).matrix()

    def body_T_camera(self) -> np.ndarray:
        """Current estimate (4, 4) of the body-to-camera mounting (only while it is estimated)."""
        if self._new_values.exists(EXTRINSIC):
            return self._new_values.atPose3(EXTRINSIC).matrix()
        return self.smoother.calculateEstimatePose3(EXTRINSIC).matrix()

    def _estimates_extrinsic(self) -> bool:
        return self.landmarks is not None and self.landmarks.estimate_extrinsic

    def camera_K(self) -> np.ndarray:
        """Current estimate (3, 3) of the camera intrinsics, px (only while they are estimated)."""
        return self._intrinsics().K()

    def _intrinsics(self) -> gtsam.Cal3_S2:
        if self._new_values.exists(INTRINSICS):
            return self._new_values.atCal3_S2(INTRINSICS)
        return self.smoother.calculateEstimateCal3_S2(INTRINSICS)

    def _estimates_intrinsics(self) -> bool:
        return self.landmarks is not None and self.landmarks.estimate_focal_length

    def point_of(self, key: int) -> np.ndarray:
        """Current estimate (3,) of landmark ``key`` (pending or in the smoother), ENU m."""
        if self._new_values.exists(key):
            return self._new_values.atPoint3(key)
        return self.smoother.calculateEstimatePoint3(key)

    def _add(self, factor) -> None:
        self._new_factors.push_back(factor)
        self._new_tags.append(None)
        self.graph.push_back(factor)

    def _heading_from(self, t_e, epochs, can_e, antenna_speed, course_offset, j: int) -> HeadingInit:
        """:func:`initial_heading` over the window from epoch index ``j`` of ``t_e`` (only its epochs are
        copied: after a gap the rest of a long drive would be, once per gap)."""
        cfg = self.config.heading_init
        w = slice(j, j + window_end(t_e[j:], antenna_speed[j:], cfg) + 1)
        return initial_heading(
            t_e[w],
            _rows_at(self.rows, epochs[w]),
            self.inputs.gnss.los_enu[epochs[w]],
            antenna_speed[w],
            can_e.yaw_rad[w],
            float(t_e[j]),
            float(can_e.yaw_rad[j]),
            kernel_k=self.config.doppler.kernel_k,
            config=cfg,
            course_offset_rad=course_offset[w],
        )

    def _headings_after_gaps(self, t_e: np.ndarray, can_e: CanIntegrals, heading_from) -> list:
        """For each CAN gap of at least ``heading_init.after_gap_min_s`` (with ``heading_init.after_gaps``),
        the heading the Doppler of the window after it gives at its first epoch ``j``, as at the start
        (``heading_from(j)``; like the start, the online estimate there so looks that window ahead):
        ``(gap end, heading, gyro integral at j)``. A window that finds none is left out, and the nodes
        after that gap keep their propagated heading."""
        cfg = self.config.heading_init
        out = []
        if not cfg.after_gaps:
            return out
        for start, end in gaps(self.inputs.can_t_s):
            j = int(np.searchsorted(t_e, end, side="left"))
            if end - start < cfg.after_gap_min_s or end <= t_e[0] or j >= t_e.size - 1:
                continue
            try:
                out.append((float(end), heading_from(j).heading0_rad, float(can_e.yaw_rad[j])))
            except EstimationError:
                continue
        return out

    def _add_node(
        self, t_s: float, epoch: int, frame: int, can: CanIntegrals, i: int, first: NodeState
    ) -> int:
        """Append a node at ``t_s`` with its motion factors (or priors for the first); returns its index.
        The first node after a gap whose heading was found again takes that heading (carried to it by
        the gyro) as its initial value instead of the propagated one."""
        k = len(self.nodes.t_s)
        m = int((t_s - self._t0) // self.config.motion.segment_s)
        new_segment = k == 0 or m != self.nodes.segment[-1]
        can_now = (can.distance_m[i], can.travel_m[i], can.yaw_rad[i], can.unobserved_s[i])
        if k == 0:
            state = first
            for f in self.builder.priors(k, m, state):
                self._add(f)
        else:
            (d0, s0, y0, u0), (d1, s1, y1, u1) = self._can_prev, can_now
            dt = t_s - self.nodes.t_s[-1]
            state = self._last.predict(dt, d1 - d0, y1 - y0)
            if self._after_gaps and t_s >= self._after_gaps[0][0]:
                _, heading, gyro_at = self._after_gaps.popleft()
                self._n_after_gaps += 1
                R = state.R_enu_body
                turn = heading + (y1 - gyro_at) - np.arctan2(R[1, 0], R[0, 0])
                c, s = np.cos(turn), np.sin(turn)
                state = replace(state, R_enu_body=np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ R)
            m_prev = self.nodes.segment[-1]
            for f in self.builder.motion(k - 1, k, m_prev, dt, d1 - d0, s1 - s0, y1 - y0, u1 - u0):
                self._add(f)
            if new_segment:
                for f in self.builder.segment_walk(m_prev, m, t_s - self._segment_start):
                    self._add(f)
        self._can_prev = can_now
        if new_segment:
            self._segment_start = t_s
        state.insert_into(self._new_values, k, m if new_segment else None)
        stamp = self.stamp(t_s)
        for key in (*node_keys(k), *segment_keys(m)):
            self._new_stamps[key] = stamp
        self._queue.append((t_s, k))
        self.nodes.t_s.append(t_s)
        self.nodes.epoch.append(epoch)
        self.nodes.frame.append(frame)
        self.nodes.segment.append(m)
        self._last = state
        return k

    def _update(self, epoch: int) -> None:
        """Record what this update marginalises, run iSAM2, refresh the newest state."""
        cutoff = self.stamp(self.nodes.t_s[-1]) - self.config.smoother.lag_s
        remove = []
        if cutoff != self._cutoff:  # this update marginalises a batch
            self._cutoff = cutoff
            while self._queue and self.stamp(self._queue[0][0]) < cutoff:
                _, k = self._queue.popleft()
                if k not in self._smoothed:
                    self._record(k)
            if self.landmarks is not None:
                remove = self.landmarks.before_update(cutoff, self)
        # The mounting and the intrinsics are never marginalised: they stay the newest states.
        newest = self.stamp(self.nodes.t_s[-1])
        if self._estimates_extrinsic():
            self._new_stamps[EXTRINSIC] = newest
        if self._estimates_intrinsics():
            self._new_stamps[INTRINSICS] = newest
        try:
            self.smoother.update(self._new_factors, self._new_values, self._new_stamps, remove)
        except RuntimeError as err:
            if self.n_fallbacks:
                raise EstimationError(f"iSAM2 update failed at GNSS epoch {epoch}: {err}") from None
            self._rebuild_with_qr()
        else:
            if self.landmarks is not None:
                slots = self.smoother.getISAM2Result().getNewFactorsIndices()
                tagged = [(t, int(i)) for t, i in zip(self._new_tags, slots, strict=True) if t is not None]
                self.landmarks.placed(tagged)
        self._new_factors = gtsam.NonlinearFactorGraph()
        self._new_values = gtsam.Values()
        self._new_stamps = {}
        self._new_tags = []
        k = len(self.nodes.t_s) - 1
        self._last = self._estimate(k)

    def _rebuild_with_qr(self) -> None:
        """After Cholesky found the window indeterminate: the same window (its factors including the
        marginals and this update's additions, linearisation point and timestamps) in a new smoother
        that factorises by QR. Factor slots change, so the landmarks re-read theirs."""
        old = self.smoother
        factors, theta = old.getFactors(), old.getLinearizationPoint()
        stamps = dict(old.timestamps())
        self.n_fallbacks += 1
        self.smoother = _fixed_lag(self.config.smoother, "QR")
        graph = gtsam.NonlinearFactorGraph()
        for i in range(factors.size()):
            if factors.exists(i):
                graph.push_back(factors.at(i))
        self.smoother.update(graph, theta, stamps)
        if self.landmarks is not None:
            self.landmarks.reslot(self.smoother.getFactors(), self.nodes.t_s)

    def _estimate(self, k: int) -> NodeState:
        """Node ``k``'s current estimate, from the pending states or from the smoother."""
        m = self.nodes.segment[k]
        kx, kd = node_keys(k)
        ks, kb, ka, kg = segment_keys(m)
        new, sm = self._new_values, self.smoother

        def double(key: int) -> float:
            return new.atDouble(key) if new.exists(key) else sm.calculateEstimateDouble(key)

        T = (new.atPose3(kx) if new.exists(kx) else sm.calculateEstimatePose3(kx)).matrix()
        return NodeState(T[:3, :3], T[:3, 3], double(kd), double(ks), double(kb), double(ka), double(kg))

    def _record(self, k: int) -> None:
        """Keep node ``k``'s estimate (and its segment's, overwritten by the segment's later nodes)."""
        state = self._estimate(k)
        self._smoothed[k] = state
        kx, kd = node_keys(k)
        self.values.insert(kx, pose3=gtsam.Pose3(gtsam.Rot3(state.R_enu_body), state.p_enu_m))
        self.values.insert(kd, c=state.drift_mps)
        seg = (state.scale, state.bias_radps, state.slope_mps2, state.gyro_scale)
        for key, v in zip(segment_keys(self.nodes.segment[k]), seg, strict=True):
            self.values.insert_or_assign(key, c=v)

    def _record_window(self) -> None:
        """At the end: the nodes and landmarks still in the window take their current estimates."""
        for _, k in self._queue:
            if k not in self._smoothed:
                self._record(k)
        self._queue.clear()
        if self.landmarks is not None:
            self.landmarks.before_update(np.inf, self)
        if self._estimates_extrinsic():
            self.values.insert(EXTRINSIC, gtsam.Pose3(self.body_T_camera()))
        if self._estimates_intrinsics():
            self.values.insert(INTRINSICS, self._intrinsics())


def _fixed_lag(cfg: SmootherConfig, factorization: str) -> gtsam.IncrementalFixedLagSmoother:
    params = gtsam.ISAM2Params()
    params.setRelinearizeThreshold(_thresholds(cfg))
    params.relinearizeSkip = cfg.relinearize_skip
    # Slots are never reused, so a slot remembered for a landmark observation stays that factor's
    # (with reuse, removing remembered slots crashed the smoother on a simulated drive).
    params.findUnusedFactorSlots = False
    params.setFactorization(factorization)
    return gtsam.IncrementalFixedLagSmoother(cfg.lag_s, params)


def _thresholds(cfg: SmootherConfig) -> gtsam.ISAM2ThresholdMap:
    """Relinearisation thresholds per state type. The gyro bias and scale and the drift slope enter
    every factor linearly, so they never need it: their bound is finite but far above any step (an
    infinite bound makes iSAM2 relinearise every variable at every update)."""
    out = gtsam.ISAM2ThresholdMap()
    rot, pos = cfg.relinearize_rotation_rad, cfg.relinearize_position_m
    for symbol, limit in (
        ("x", [rot, rot, rot, pos, pos, pos]),
        ("s", [cfg.relinearize_scale]),
        ("d", [cfg.relinearize_drift_mps]),
        ("b", [1e3]),
        ("a", [1e3]),
        ("g", [1e3]),
        ("l", [cfg.relinearize_landmark_m] * 3),
        ("e", [rot, rot, rot, pos, pos, pos]),
        ("k", [cfg.relinearize_intrinsics_px] * 5),
    ):
        out.insert((symbol, np.array(limit, dtype=float)))
    return out


def _rows_at(rows: DopplerRows, epochs: np.ndarray) -> DopplerRows:
    """The Doppler rows of a subset of epochs."""
    return replace(
        rows, usable=rows.usable[epochs], sigma_mps=rows.sigma_mps[epochs], y_mps=rows.y_mps[epochs]
    )
