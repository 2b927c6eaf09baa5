"""Visual front end: Shi-Tomasi corners tracked by pyramidal KLT, checked forward-backward and by an
essential-matrix RANSAC against the last keyframe, topped up in empty image regions at keyframes.

Tracks carry persistent integer ids. New tracks are born only at keyframes, so every live track has an
observation in the last keyframe, which is what the epipolar check and the parallax measure compare to.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from dr_fg.errors import DataError
from dr_fg.frames import rotation_angle_rad
from dr_fg.io.containers import CameraCalibration
from dr_fg.vo.config import FrontEndConfig

STATUS_OK = "ok"
STATUS_STATIONARY = "stationary"  # no measurable image motion since the keyframe
STATUS_STARTED = "started"  # tracks (re)started on this frame
STATUS_FAILED = "failed"  # too few tracks survived: tracking restarts on the next frame


@dataclass(frozen=True)
class FrameTracks:
    """The tracks seen in one frame.

    Attributes
    ----------
    t_s : frame time, s.
    ids : (M,) persistent track ids.
    px : (M, 2) pixel coordinates in the (distorted) image, full resolution.
    px_undistorted : (M, 2) the same points undistorted, as pixels of the pinhole camera ``K``.
    inlier : (M,) True where the track passed the epipolar check (outliers are dropped after this frame).
    is_keyframe : the frame became a keyframe (the parallax or track-loss test fired, or tracks started).
    status : one of ``"ok"``, ``"stationary"``, ``"started"``, ``"failed"``.
    parallax_px : median flow since the last keyframe with the camera rotation taken out (the rotation of
        the essential matrix), undistorted pixels; the plain median flow on a stationary or failed frame,
        0 on a started one.
    R_frame_keyframe : (3, 3) the camera's rotation since the last keyframe from the images alone (the
        essential matrix's: keyframe camera coordinates into this frame's), identity on a stationary
        frame (its flow is below any measurable rotation) and on a started one; None on a failed frame.
        On a frame that became a keyframe it is the rotation from the previous keyframe.
    """

    t_s: float
    ids: np.ndarray
    px: np.ndarray
    px_undistorted: np.ndarray
    inlier: np.ndarray
    is_keyframe: bool
    status: str
    parallax_px: float
    R_frame_keyframe: np.ndarray | None = None

    @property
    def n_inliers(self) -> int:
        return int(self.inlier.sum())


@dataclass
class FrontEndStatistics:
    """Per-frame figures (one entry per processed frame)."""

    n_tracks: list[int] = field(default_factory=list)
    n_inliers: list[int] = field(default_factory=list)
    is_keyframe: list[bool] = field(default_factory=list)
    status: list[str] = field(default_factory=list)

    @property
    def inlier_ratio(self) -> np.ndarray:
        """Inliers over tracked points per frame (NaN where nothing was tracked)."""
        n = np.asarray(self.n_tracks, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(n > 0, np.asarray(self.n_inliers, dtype=float) / n, np.nan)

    @property
    def n_failed(self) -> int:
        return self.status.count(STATUS_FAILED)


class FrontEnd:
    """Feature tracker for one camera.

    Parameters
    ----------
    calibration : intrinsics and distortion of the images (``width`` x ``height`` pixels).
    config : front-end settings; defaults when None.
    """

    def __init__(self, calibration: CameraCalibration, config: FrontEndConfig | None = None) -> None:
        self.config = config or FrontEndConfig()
        self.calibration = calibration
        self.K = calibration.K
        self.distortion = np.asarray(calibration.distortion, dtype=float)
        self.stats = FrontEndStatistics()
        w, h = calibration.width, calibration.height
        tw = self.config.track_width_px
        self._track_size = (w, h) if tw == 0 or w <= tw else (tw, max(round(h * tw / w), 8))
        self._scale = np.array([self._track_size[0] / w, self._track_size[1] / h])  # x, y
        self._win = (self.config.klt_window_px, self.config.klt_window_px)
        self._next_id = 0
        self._prev: np.ndarray | None = None  # previous image at the tracking scale
        self._ids = np.zeros(0, dtype=np.int64)
        self._pts = np.zeros((0, 2), dtype=np.float32)  # at the tracking scale
        self._kf_undist = np.zeros((0, 2))  # undistorted full-resolution pixels at the last keyframe
        self._n_at_keyframe = 0

    # ------------------------------------------------------------------ public

    def process(self, t_s: float, image: np.ndarray) -> FrameTracks:
        """Track into a new frame.

        Parameters
        ----------
        t_s : frame time, s (kept with the result).
        image : (H, W) 8-bit grayscale, or (H, W, 3) BGR, full resolution.

        Returns
        -------
        The frame's tracks. Raises DataError if the image size differs from the calibration.
        """
        small = self._prepare(t_s, image)
        if self._prev is None or self._ids.size == 0:
            out = self._start(t_s, small)
        else:
            out = self._track(t_s, small)
        self._prev = small if self._ids.size else None
        s = self.stats
        s.n_tracks.append(int(out.ids.size))
        s.n_inliers.append(out.n_inliers)
        s.is_keyframe.append(out.is_keyframe)
        s.status.append(out.status)
        return out

    # ----------------------------------------------------------------- helpers

    def _prepare(self, t_s: float, image: np.ndarray) -> np.ndarray:
        img = np.asarray(image)
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        if img.dtype != np.uint8:
            raise DataError(f"camera image must be 8-bit, got {img.dtype}", epoch=t_s)
        h, w = img.shape
        if (w, h) != (self.calibration.width, self.calibration.height):
            raise DataError(
                f"image is {w}x{h} px but the calibration is "
                f"{self.calibration.width}x{self.calibration.height}",
                epoch=t_s,
            )
        if self._track_size == (w, h):
            return img
        return cv2.resize(img, self._track_size, interpolation=cv2.INTER_AREA)

    def _to_full(self, pts: np.ndarray) -> np.ndarray:
        # Pixel centres: full-resolution pixel i covers [i - 0.5, i + 0.5].
        return (pts.astype(float) + 0.5) / self._scale - 0.5

    def _undistort(self, px: np.ndarray) -> np.ndarray:
        if px.size == 0:
            return np.zeros((0, 2))
        if not self.distortion.any():
            return px.copy()
        return cv2.undistortPoints(px.reshape(-1, 1, 2), self.K, self.distortion, P=self.K).reshape(-1, 2)

    def _detect(self, small: np.ndarray) -> np.ndarray:
        """New corners (N, 2) at the tracking scale, away from live tracks, bucketed over a grid."""
        cfg = self.config
        room = cfg.max_corners - self._ids.size
        if room <= cfg.redetect_free_ratio * cfg.max_corners:
            return np.zeros((0, 2), dtype=np.float32)
        min_dist = max(cfg.min_corner_distance_px * float(self._scale.mean()), 1.0)
        mask = np.full(small.shape, 255, dtype=np.uint8)
        for x, y in np.round(self._pts).astype(int).tolist():
            cv2.circle(mask, (x, y), int(round(min_dist)), 0, -1)
        found = cv2.goodFeaturesToTrack(small, 2 * cfg.max_corners, cfg.quality_level, min_dist, mask=mask)
        if found is None:
            return np.zeros((0, 2), dtype=np.float32)
        cand = found.reshape(-1, 2)
        # Bucketing: each grid cell holds at most its share of the budget, live tracks included, so
        # corners spread over the image instead of piling up on the richest texture.
        h, w = small.shape
        n_cells = cfg.grid_rows * cfg.grid_cols
        cap = int(np.ceil(cfg.max_corners / n_cells))

        def cell(p: np.ndarray) -> np.ndarray:
            c = np.clip((p[:, 0] * cfg.grid_cols / w).astype(int), 0, cfg.grid_cols - 1)
            r = np.clip((p[:, 1] * cfg.grid_rows / h).astype(int), 0, cfg.grid_rows - 1)
            return r * cfg.grid_cols + c

        used = np.bincount(cell(self._pts), minlength=n_cells) if self._pts.size else np.zeros(n_cells, int)
        c = cell(cand)
        order = np.argsort(c, kind="stable")  # quality order kept within each cell
        first = np.searchsorted(c[order], np.arange(n_cells))
        rank = np.empty(c.size, dtype=int)
        rank[order] = np.arange(c.size) - first[c[order]]
        keep = np.flatnonzero(rank < cap - used[c])[:room]
        if keep.size == 0:
            return np.zeros((0, 2), dtype=np.float32)
        pts = np.ascontiguousarray(cand[keep], dtype=np.float32).reshape(-1, 1, 2)
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 20, 0.03)
        cv2.cornerSubPix(small, pts, (5, 5), (-1, -1), criteria)
        return pts.reshape(-1, 2)

    def _add_tracks(self, small: np.ndarray) -> None:
        new = self._detect(small)
        ids = np.arange(self._next_id, self._next_id + len(new), dtype=np.int64)
        self._next_id += len(new)
        self._ids = np.concatenate([self._ids, ids])
        self._pts = np.concatenate([self._pts, new]).astype(np.float32)
        self._kf_undist = self._undistort(self._to_full(self._pts))
        self._n_at_keyframe = self._ids.size

    def _start(self, t_s: float, small: np.ndarray) -> FrameTracks:
        self._ids = np.zeros(0, dtype=np.int64)
        self._pts = np.zeros((0, 2), dtype=np.float32)
        self._add_tracks(small)
        ok = self._ids.size >= self.config.min_tracks
        status = STATUS_STARTED if ok else STATUS_FAILED
        px = self._to_full(self._pts)
        out = FrameTracks(
            t_s,
            self._ids.copy(),
            px,
            self._kf_undist.copy(),
            np.full(self._ids.size, ok),
            ok,
            status,
            0.0,
            np.eye(3) if ok else None,
        )
        if not ok:
            self._reset()
        return out

    def _reset(self) -> None:
        self._ids = np.zeros(0, dtype=np.int64)
        self._pts = np.zeros((0, 2), dtype=np.float32)
        self._kf_undist = np.zeros((0, 2))

    def _track(self, t_s: float, small: np.ndarray) -> FrameTracks:
        cfg = self.config
        p0 = self._pts.reshape(-1, 1, 2)
        klt = dict(winSize=self._win, maxLevel=cfg.klt_levels)
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(self._prev, small, p0, None, **klt)
        p0b, st0, _ = cv2.calcOpticalFlowPyrLK(small, self._prev, p1, None, **klt)
        p1, p0b = p1.reshape(-1, 2), p0b.reshape(-1, 2)
        h, w = small.shape
        fb = np.linalg.norm((p0b - self._pts) / self._scale, axis=1)  # full-resolution pixels
        good = (st1[:, 0] == 1) & (st0[:, 0] == 1) & (fb < cfg.fb_max_error_px)
        good &= (p1[:, 0] >= 0) & (p1[:, 0] <= w - 1) & (p1[:, 1] >= 0) & (p1[:, 1] <= h - 1)

        ids, pts, kf_u = self._ids[good], p1[good], self._kf_undist[good]
        px = self._to_full(pts)
        und = self._undistort(px)
        flow = float(np.median(np.linalg.norm(und - kf_u, axis=1))) if ids.size else 0.0
        status = STATUS_OK
        parallax = flow
        R = np.eye(3)
        if ids.size < cfg.min_tracks:
            inlier = np.zeros(ids.size, dtype=bool)
        elif flow < cfg.min_motion_px:
            inlier = np.ones(ids.size, dtype=bool)
            status = STATUS_STATIONARY
        else:
            inlier, parallax, R = self._epipolar_inliers(kf_u, und)
        if inlier.sum() < cfg.min_tracks:
            self._reset()
            return FrameTracks(t_s, ids, px, und, inlier, False, STATUS_FAILED, parallax)

        self._ids, self._pts, self._kf_undist = ids[inlier], pts[inlier], kf_u[inlier]
        is_kf = status != STATUS_STATIONARY and (
            parallax >= cfg.keyframe_parallax_ratio * self.K[0, 0]
            or rotation_angle_rad(R) >= np.radians(cfg.keyframe_rotation_deg)
            or self._ids.size < cfg.keyframe_min_tracked_ratio * self._n_at_keyframe
        )
        if is_kf:
            n_old = self._ids.size
            self._add_tracks(small)
            # Tracks born here are observed here: report them with the tracked ones.
            ids = np.concatenate([ids, self._ids[n_old:]])
            px = np.concatenate([px, self._to_full(self._pts[n_old:])])
            und = np.concatenate([und, self._kf_undist[n_old:]])
            inlier = np.concatenate([inlier, np.ones(self._ids.size - n_old, dtype=bool)])
        return FrameTracks(t_s, ids, px, und, inlier, is_kf, status, parallax, R)

    def _epipolar_inliers(self, kf_u: np.ndarray, und: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
        """RANSAC inliers of the essential matrix from the keyframe, the median rotation-compensated flow
        of the inliers (translational parallax, undistorted pixels) and the rotation (keyframe camera
        coordinates into the frame's; identity where no essential matrix was found)."""
        E, mask = cv2.findEssentialMat(
            kf_u, und, self.K, cv2.RANSAC, self.config.ransac_confidence, self.config.ransac_threshold_px
        )
        if E is None or mask is None or E.shape[0] < 3:
            return np.zeros(len(und), dtype=bool), 0.0, np.eye(3)
        E = E[:3]  # stacked solutions come only from minimal input: take the first
        inlier = mask[:, 0].astype(bool)
        # E's two candidate rotations differ by a half turn about the baseline, so between a keyframe and
        # a frame (well under 90 deg apart) the smaller one is right. recoverPose's cheirality vote costs
        # a triangulation of every inlier and, with little translation, can pick the wrong one.
        R1, R2, _ = cv2.decomposeEssentialMat(E)
        R = R1 if np.trace(R1) >= np.trace(R2) else R2
        # Where the keyframe points would be after the rotation alone; the rest of the flow is parallax.
        H = self.K @ R @ np.linalg.inv(self.K)
        rotated = cv2.perspectiveTransform(kf_u[inlier].reshape(-1, 1, 2), H).reshape(-1, 2)
        parallax = float(np.median(np.linalg.norm(und[inlier] - rotated, axis=1)))
        return inlier, parallax, R
