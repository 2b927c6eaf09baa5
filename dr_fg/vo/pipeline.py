"""Monocular visual odometry over a camera sequence, scaled by wheel odometry (paper sec. 2).

Front end (KLT tracks) -> keyframes -> sliding-window bundle adjustment -> a pose at every frame time.
A frame between keyframes is located by PnP against the window's landmarks when it is processed; that
pose is kept relative to the newest keyframe at the time and re-attached to that keyframe's final
estimate (a PnP pose whose position alone misses the wheel displacement is put on the wheel path,
``stats["n_wheel_placed"]``). Frames that PnP cannot locate (failed tracking, too few landmarks, or a
pose that contradicts the wheel-distance motion prior, counted in ``stats["n_rejected_pnp"]``) are
interpolated between the located frames around them (rotation by slerp, position linearly, at the
fraction of the wheel distance travelled, or of the time where the wheel did not move). Frames after the
last located frame, and all frames when none could be located, are propagated from the last pose along
the body x axis by the wheel distance.

Tracking failures are counted in ``n_failed_frames``: the front end restarts its tracks and the back end
restarts its window at the wheel-propagated pose (``stats["n_reinitialisations"]``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from dr_fg.checks import as_times
from dr_fg.errors import DataError
from dr_fg.frames import rot_zyx
from dr_fg.io.containers import CameraCalibration, check_finite
from dr_fg.vo import geometry
from dr_fg.vo.bundle import SlidingWindowBundle, propagate
from dr_fg.vo.config import VoConfig
from dr_fg.vo.frontend import STATUS_FAILED, STATUS_STARTED, STATUS_STATIONARY, FrameTracks, FrontEnd


class FrameSource(Protocol):
    """What :func:`run_vo` reads: frame times, images on demand and the calibration
    (:class:`dr_fg.io.containers.CameraFrames` is one)."""

    t_s: np.ndarray
    calibration: CameraCalibration

    def image(self, i: int) -> np.ndarray: ...

    def __len__(self) -> int: ...


@dataclass(frozen=True)
class VoResult:
    """Visual odometry at every frame time, in the VO's own frame: the ENU-aligned frame in which the
    first frame's camera pose is the given initial body pose through the calibrated ``T_body_camera``
    (so the first body pose is the given one up to the mounting correction below).

    Attributes
    ----------
    t_s : (N,) frame times, s.
    R_enu_body : (N, 3, 3) body attitude: the camera attitude through ``T_body_camera``, so body x is
        the direction of travel even when the calibration's mounting yaw is off.
    p_enu_m : (N, 3) body origin, m.
    R_enu_camera : (N, 3, 3) camera attitude (OpenCV camera axes).
    p_enu_camera_m : (N, 3) camera centre, m.
    T_body_camera : (4, 4) the extrinsic relating the camera and body poses above: the calibration's,
        its rotation turned about body z by minus the bundle's final crab angle (``stats["crab_deg"]``,
        0 without the non-holonomic constraint) and its lever arm kept.
    is_keyframe : (N,) frames that were bundle-adjusted keyframes.
    is_located : (N,) frames with a measured pose (keyframes and PnP-located frames; the rest are
        interpolated or propagated).
    status : (N,) front-end status per frame (``"ok"``, ``"stationary"``, ``"started"``, ``"failed"``).
    tracks : per-frame tracks (ids, pixels, inlier flags), for visualisation.
    n_failed_frames : frames on which tracking failed.
    stats : summary figures (see :func:`run_vo`) and per-frame arrays ``n_tracks``, ``inlier_ratio``.
    """

    t_s: np.ndarray
    R_enu_body: np.ndarray
    p_enu_m: np.ndarray
    R_enu_camera: np.ndarray
    p_enu_camera_m: np.ndarray
    T_body_camera: np.ndarray
    is_keyframe: np.ndarray
    is_located: np.ndarray
    status: np.ndarray
    tracks: list[FrameTracks]
    n_failed_frames: int
    stats: dict


def wheel_distance_at(t_s: np.ndarray, wheel_t_s: np.ndarray, wheel_speed_mps: np.ndarray) -> np.ndarray:
    """Signed wheel distance (N,) in metres travelled from ``wheel_t_s[0]`` to each time ``t_s``.

    The speed is integrated by the trapezoidal rule and the cumulative distance interpolated linearly.
    Raises DataError when a time in ``t_s`` lies outside the wheel-speed time span.
    """
    wheel_t_s = as_times("wheel speed time", wheel_t_s)
    wheel_speed_mps = np.asarray(wheel_speed_mps, dtype=float)
    check_finite("wheel_speed_mps", wheel_speed_mps, wheel_t_s.size, None)
    outside = np.flatnonzero((t_s < wheel_t_s[0]) | (t_s > wheel_t_s[-1]))
    if outside.size:
        # the frames' own overhang: a clock seconds off shows as one of about that size
        early, late = wheel_t_s[0] - np.min(t_s), np.max(t_s) - wheel_t_s[-1]
        raise DataError(
            f"{outside.size} camera frame(s) lie outside the wheel-speed time span "
            f"[{wheel_t_s[0]:.3f}, {wheel_t_s[-1]:.3f}] s (the frames start {early:+.3f} s before it and "
            f"end {late:+.3f} s after it); if both are stamped in GPS time, trim the frames or extend the "
            "CAN log; frames 18 s early are stamped in UTC, which runs the leap seconds behind GPS time",
            epoch=float(t_s[outside[0]]),
        )
    step = 0.5 * (wheel_speed_mps[1:] + wheel_speed_mps[:-1]) * np.diff(wheel_t_s)
    return np.interp(t_s, wheel_t_s, np.concatenate([[0.0], np.cumsum(step)]))


def _initial_pose(R: np.ndarray | None, p: np.ndarray | None) -> np.ndarray:
    T = np.eye(4)
    if R is not None:
        R = np.asarray(R, dtype=float)
        if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise DataError("initial_R_enu_body must be a 3x3 rotation matrix")
        T[:3, :3] = R
    if p is not None:
        p = np.asarray(p, dtype=float)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise DataError("initial_p_enu_m must be 3 finite numbers (metres)")
        T[:3, 3] = p
    return T


def _interpolate(
    t_s: np.ndarray, s_m: np.ndarray, anchor_idx: np.ndarray, anchor_T: np.ndarray
) -> np.ndarray:
    """Body poses (N, 4, 4) at every frame from poses at anchor frames (sorted, the first is frame 0)."""
    n = t_s.size
    T = np.tile(np.eye(4), (n, 1, 1))
    seg = np.clip(np.searchsorted(anchor_idx, np.arange(n), side="right") - 1, 0, anchor_idx.size - 1)
    a = anchor_idx[seg]
    inside = seg < anchor_idx.size - 1
    # Frames after the last anchor: dead reckoning from it.
    for i in np.flatnonzero(~inside):
        T[i] = propagate(anchor_T[seg[i]], s_m[i] - s_m[a[i]])
    idx = np.flatnonzero(inside)
    if idx.size:
        ka, kb = seg[idx], seg[idx] + 1
        ia, ib = anchor_idx[ka], anchor_idx[kb]
        ds = s_m[ib] - s_m[ia]
        moved = np.abs(ds) > 1e-6
        with np.errstate(divide="ignore", invalid="ignore"):
            f = np.where(moved, (s_m[idx] - s_m[ia]) / ds, (t_s[idx] - t_s[ia]) / (t_s[ib] - t_s[ia]))
        f = np.clip(f, 0.0, 1.0)
        T[idx, :3, 3] = (1 - f)[:, None] * anchor_T[ka, :3, 3] + f[:, None] * anchor_T[kb, :3, 3]
        rots = Rotation.from_matrix(anchor_T[:, :3, :3])
        slerp = Slerp(np.arange(anchor_idx.size, dtype=float), rots)
        T[idx, :3, :3] = slerp(ka + f).as_matrix()
    return T


def _add_frame(
    bundle: SlidingWindowBundle,
    i: int,
    ft: FrameTracks,
    s_m: np.ndarray,
    is_last: bool,
    config: VoConfig,
    located: dict[int, tuple[int, np.ndarray]],
) -> None:
    """Give one tracked frame to the back end: as a keyframe, or located by PnP against the window."""
    last = bundle.last_keyframe
    d = s_m[i] - s_m[last[0]] if last is not None else 0.0
    ids, px = ft.ids[ft.inlier], ft.px_undistorted[ft.inlier]
    if ft.is_keyframe or is_last:
        # Too little travel leaves the scale unobservable; a restart must still open its window.
        if last is None or ft.status == STATUS_STARTED or abs(d) >= config.bundle.min_keyframe_distance_m:
            bundle.add_keyframe(i, ids, px, d)
            return
    if last is not None:
        T = bundle.locate(ids, px, d)
        if T is not None:
            located[i] = (last[0], np.linalg.inv(last[1]) @ T)


def run_vo(
    frames: FrameSource,
    wheel_t_s: np.ndarray,
    wheel_speed_mps: np.ndarray,
    *,
    initial_R_enu_body: np.ndarray | None = None,
    initial_p_enu_m: np.ndarray | None = None,
    config: VoConfig | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> VoResult:
    """Run the monocular visual odometry over a camera sequence.

    Parameters
    ----------
    frames : frame times ``t_s`` (s), ``image(i)`` (8-bit), ``calibration`` (K, distortion, T_body_camera).
    wheel_t_s, wheel_speed_mps : wheel (CAN) speed samples, s and m/s, covering the frame times; the
        speed may already be scale-corrected. Its integral fixes the monocular scale.
    initial_R_enu_body : (3, 3) body attitude at the first frame; identity when None.
    initial_p_enu_m : (3,) body position at the first frame, m; zero when None.
    config : VO settings; defaults when None.
    progress : called as ``progress(i, n)`` after frame i of n.

    Returns
    -------
    VoResult. ``stats`` holds: ``n_frames``, ``n_keyframes``, ``n_located_frames``, ``n_failed_frames``,
    ``n_stationary_frames``, ``n_reinitialisations``, ``n_failed_optimisations``,
    ``n_rejected_optimisations``, ``n_rejected_pnp``, ``n_rejected_two_view`` (poses rejected by the
    wheel-distance motion prior or for lack of support, see :class:`dr_fg.vo.bundle.BundleStatistics`),
    ``n_wheel_placed`` (PnP poses whose rotation was kept and whose position was put on the wheel path,
    because it missed the wheel displacement),
    ``n_prior_keyframes`` (keyframes started at the wheel-propagated pose), ``crab_deg`` (the
    non-holonomic factors' crab angle at the end; NaN without them) and ``crab_deg_p10``,
    ``crab_deg_median``, ``crab_deg_p90`` (its spread over the windows), ``tracks_per_frame``
    (mean), ``inlier_ratio`` (mean), ``reprojection_rms_px`` (median over windows),
    ``landmarks_per_window`` (mean), ``ba_ms_per_frame`` and ``ba_ms_per_keyframe`` (building the
    window's graph and Levenberg-Marquardt), ``frontend_ms_per_frame``, ``backend_ms_per_frame``
    (keyframes, triangulation, PnP, culling and the optimiser), and the per-frame arrays
    ``n_tracks_per_frame``, ``inlier_ratio_per_frame``.
    """
    config = config or VoConfig()
    cal = frames.calibration
    source = getattr(frames, "source", None)
    t_s = as_times("camera frame times", frames.t_s, path=source)
    n = len(frames)
    if n == 0 or t_s.size != n:
        raise DataError(f"{n} camera frames with {t_s.size} frame times", source)
    s_m = wheel_distance_at(t_s, wheel_t_s, wheel_speed_mps)
    T0 = _initial_pose(initial_R_enu_body, initial_p_enu_m)
    T_body_camera = np.asarray(cal.T_body_camera, dtype=float)

    front = FrontEnd(cal, config.frontend)
    bundle: SlidingWindowBundle | None = None
    tracks: list[FrameTracks] = []
    located: dict[int, tuple[int, np.ndarray]] = {}  # frame -> (keyframe, T_keyframe_body)
    fe_s = be_s = 0.0
    for i in range(n):
        image = frames.image(i)
        t0 = time.perf_counter()
        ft = front.process(float(t_s[i]), image)
        fe_s += time.perf_counter() - t0
        tracks.append(ft)
        if ft.status != STATUS_FAILED:
            if bundle is None:
                # The first keyframe may come after failed frames: start it where the wheel put it.
                bundle = SlidingWindowBundle(
                    cal.K, T_body_camera, propagate(T0, s_m[i] - s_m[0]), config.bundle
                )
            t0 = time.perf_counter()
            _add_frame(bundle, i, ft, s_m, i == n - 1, config, located)
            be_s += time.perf_counter() - t0
        if progress is not None:
            progress(i, n)

    kf_idx, kf_T = bundle.keyframe_poses() if bundle is not None else (np.zeros(0, int), np.zeros((0, 4, 4)))
    final = dict(zip(kf_idx.tolist(), kf_T, strict=True))
    for i, (k, T_k_body) in located.items():
        final[i] = final[k] @ T_k_body
    if 0 not in final:
        final[0] = T0
    anchors = np.array(sorted(final))
    T = _interpolate(t_s, s_m, anchors, np.stack([final[i] for i in anchors.tolist()]))
    T_cam = T @ T_body_camera
    # The body poses of a camera whose calibrated mounting yaw is off travel at the crab angle against
    # their x axis: the mounting's rotation is turned by it (its lever arm, measured, is kept), and the
    # body poses follow from the camera poses through that mounting, x along the car's travel again.
    # The last window's crab is taken; stats give its spread over the windows, which tells a crab that
    # the drive's end pulled off (the simulated 19-minute Nagoya drive, parking at its end: -0.94 deg
    # last, 10/50/90 % -0.19 / -0.01 / +0.10, the mounting exact).
    found = T_body_camera.copy()
    crab = bundle.crab_rad if bundle is not None else 0.0
    found[:3, :3] = rot_zyx(-crab, 0.0, 0.0) @ T_body_camera[:3, :3]
    T = T_cam @ geometry.invert(found)

    status = np.array([ft.status for ft in tracks])
    is_kf = np.zeros(n, dtype=bool)
    is_kf[kf_idx] = True
    is_located = is_kf.copy()
    is_located[list(located)] = True
    fs = front.stats
    bs = bundle.stats if bundle is not None else None
    n_failed = int(np.sum(status == STATUS_FAILED))
    ba_ms = float(np.sum(bs.ba_ms)) if bs else 0.0
    rms = np.asarray(bs.reprojection_rms_px if bs else [], dtype=float)
    stats = {
        "n_frames": n,
        "n_keyframes": int(is_kf.sum()),
        "n_located_frames": int(is_located.sum()),
        "n_failed_frames": n_failed,
        "n_stationary_frames": int(np.sum(status == STATUS_STATIONARY)),
        "n_reinitialisations": bs.n_reinitialisations if bs else 0,
        "n_failed_optimisations": bs.n_failed_optimisations if bs else 0,
        "n_rejected_optimisations": bs.n_rejected_optimisations if bs else 0,
        "n_rejected_pnp": bs.n_rejected_pnp if bs else 0,
        "n_rejected_two_view": bs.n_rejected_two_view if bs else 0,
        "n_wheel_placed": bs.n_wheel_placed if bs else 0,
        "n_prior_keyframes": bs.init.count("prior") if bs else 0,
        "crab_deg": float(np.degrees(crab)) if bs and config.bundle.nonholonomic else float("nan"),
        **{
            f"crab_deg_{name}": (
                float(np.degrees(np.percentile(bs.crab_rad, q)))
                if bs and bs.crab_rad and config.bundle.nonholonomic
                else float("nan")
            )
            for name, q in (("p10", 10), ("median", 50), ("p90", 90))
        },
        "tracks_per_frame": float(np.mean(fs.n_tracks)),
        "inlier_ratio": float(np.nanmean(fs.inlier_ratio)) if np.isfinite(fs.inlier_ratio).any() else 0.0,
        "reprojection_rms_px": float(np.median(rms[np.isfinite(rms)])) if np.isfinite(rms).any() else np.nan,
        "landmarks_per_window": float(np.mean(bs.n_landmarks)) if bs else 0.0,
        "ba_ms_per_frame": ba_ms / n,
        "ba_ms_per_keyframe": ba_ms / max(len(bs.ba_ms), 1) if bs else 0.0,
        "frontend_ms_per_frame": 1e3 * fe_s / n,
        "backend_ms_per_frame": 1e3 * be_s / n,
        "n_tracks_per_frame": np.asarray(fs.n_tracks),
        "inlier_ratio_per_frame": fs.inlier_ratio,
    }
    return VoResult(
        t_s=t_s,
        R_enu_body=T[:, :3, :3].copy(),
        p_enu_m=T[:, :3, 3].copy(),
        R_enu_camera=T_cam[:, :3, :3].copy(),
        p_enu_camera_m=T_cam[:, :3, 3].copy(),
        T_body_camera=found,
        is_keyframe=is_kf,
        is_located=is_located,
        status=status,
        tracks=tracks,
        n_failed_frames=n_failed,
        stats=stats,
    )
