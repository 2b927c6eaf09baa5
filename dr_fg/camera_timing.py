"""The camera's clock against the CAN log's, from the turns the images see and the gyro measures.

The data format asks for every stamp in GPS time, but frames are often stamped by another computer
than the CAN: a clock in UTC (18 s behind GPS time), or one set by hand. Frames seconds off that still
fall inside the CAN log pass every per-row check and :func:`dr_fg.vo.pipeline.run_vo`'s span check, and
the VO then scales its steps by the wheel distance of another moment.

The images alone measure how the camera turns: the front end's essential matrix gives each frame's
rotation since its keyframe (:attr:`dr_fg.vo.frontend.FrameTracks.R_frame_keyframe`), and
:class:`ImageYawChain` chains those into a body yaw per frame through the calibration's mounting. Over
spans of ``span_s`` the yaw change of the images is compared with the calibrated gyro's at the frame
stamps moved by a lag; :func:`camera_clock_lag` searches the lag (frame stamp minus CAN time of one
moment) at which they match best, and :func:`check_camera_clock` stops a run where a lag of a second
or more clearly fits better than the stamps as written.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np

from dr_fg.can_timing import GPS_MINUS_UTC_S, search_lag
from dr_fg.checks import as_times
from dr_fg.errors import DataError
from dr_fg.staged.dead_reckoning import integrate_yaw_rate
from dr_fg.vo.config import FrontEndConfig
from dr_fg.vo.frontend import STATUS_STARTED, FrameTracks, FrontEnd

_MAX_SPANS = 4000
TURNING_DEGPS = 2.0
"""A span whose images turn faster than this (deg/s) counts as turning: well above the chained
rotations' noise (about 0.1 deg per keyframe) and the yaw rate of a straight road's lane changes."""


@dataclass(frozen=True)
class ImageYaw:
    """Body yaw per frame from the images alone, rad (NaN on a failed frame), and the stretch of
    continuous tracking each frame belongs to (-1 on a failed frame); yaw is comparable only within a
    stretch, each of which starts at 0."""

    t_s: np.ndarray
    yaw_rad: np.ndarray
    segment: np.ndarray


class ImageYawChain:
    """Chains the front end's keyframe-relative rotations (in frame order) into an :class:`ImageYaw`.

    Parameters
    ----------
    R_body_camera : (3, 3) the calibration's camera-to-body rotation (``T_body_camera[:3, :3]``).
    """

    def __init__(self, R_body_camera) -> None:
        self._R_bc = np.asarray(R_body_camera, dtype=float)
        self._t: list[float] = []
        self._yaw: list[float] = []
        self._segment: list[int] = []
        self._yaw_keyframe = 0.0
        self._n_segments = 0

    def add(self, tracks: FrameTracks) -> None:
        """Take the next frame's tracks."""
        self._t.append(float(tracks.t_s))
        if tracks.R_frame_keyframe is None:  # failed: tracking starts afresh on the next frame
            self._yaw.append(np.nan)
            self._segment.append(-1)
            return
        if tracks.status == STATUS_STARTED:
            self._n_segments += 1
            self._yaw_keyframe = 0.0
        # The essential matrix maps keyframe camera coordinates into the frame's; the frame's camera
        # in the keyframe's is its transpose, and the mounting turns that into the body's rotation.
        R_b = self._R_bc @ tracks.R_frame_keyframe.T @ self._R_bc.T
        yaw = self._yaw_keyframe + float(np.arctan2(R_b[1, 0], R_b[0, 0]))
        if tracks.is_keyframe:
            self._yaw_keyframe = yaw
        self._yaw.append(yaw)
        self._segment.append(self._n_segments - 1)

    def result(self) -> ImageYaw:
        return ImageYaw(np.asarray(self._t), np.asarray(self._yaw), np.asarray(self._segment, dtype=int))


def image_yaw(frames, config: FrontEndConfig | None = None, progress=None) -> ImageYaw:
    """The frames' body yaw from the images alone: the front end over every frame (``frames``: a
    :class:`dr_fg.vo.pipeline.FrameSource`), its rotations chained; ``progress(i, n)`` after each."""
    front = FrontEnd(frames.calibration, config)
    chain = ImageYawChain(np.asarray(frames.calibration.T_body_camera, dtype=float)[:3, :3])
    n = len(frames)
    for i in range(n):
        chain.add(front.process(float(frames.t_s[i]), frames.image(i)))
        if progress is not None:
            progress(i + 1, n)
    return chain.result()


@dataclass(frozen=True)
class CameraClockLag:
    """How far the frame stamps run from the CAN's time: ``lag_s`` (frame stamp minus CAN time of one
    moment, s) at which the images' yaw changes match the gyro's best, the mean ``|image - gyro|`` yaw
    change per second there and as stamped (deg/s), over ``n_spans`` spans, and for how long the
    images turned faster than :data:`TURNING_DEGPS` (``turning_s``, s). NaN lag where no span could be
    compared."""

    lag_s: float
    mismatch_degps: float
    mismatch_as_stamped_degps: float
    n_spans: int
    turning_s: float

    def significant(
        self, *, min_spans: int = 20, min_turning_s: float = 3.0, min_lag_s: float = 0.01
    ) -> bool:
        """Whether the lag is worth taking off: ``min_lag_s`` or more (on simulated drives the estimate
        is within 6 ms of the truth), found over ``min_spans`` spans with the images turning for
        ``min_turning_s`` (on a straight road the lag is not observable)."""
        observed = self.n_spans >= min_spans and self.turning_s >= min_turning_s
        return bool(observed and abs(self.lag_s) >= min_lag_s)

    def as_dict(self) -> dict:
        return {
            "lag_s": self.lag_s,
            "mismatch_degps": self.mismatch_degps,
            "mismatch_as_stamped_degps": self.mismatch_as_stamped_degps,
            "n_spans": self.n_spans,
            "turning_s": self.turning_s,
        }


def _spans(image: ImageYaw, span_s: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Frame pairs (i, j), ``j`` the first frame ``span_s`` or more after ``i`` in the same stretch, and
    the time each pair stands for (the frame interval, times the thinning of a long drive's), s."""
    i = np.arange(image.t_s.size)
    j = np.searchsorted(image.t_s, image.t_s + span_s)
    ok = j < image.t_s.size
    i, j = i[ok], j[ok]
    same = (image.segment[i] >= 0) & (image.segment[i] == image.segment[j])
    same &= np.isfinite(image.yaw_rad[i]) & np.isfinite(image.yaw_rad[j])
    i, j = i[same], j[same]
    step = max(1, i.size // _MAX_SPANS)  # a long drive's mean needs no more
    each_s = float(np.median(np.diff(image.t_s))) * step if image.t_s.size > 1 else 0.0
    return i[::step], j[::step], each_s


def _mismatch(lags_s, *, ti, tj, d_image, can_t_s, heading_rad, min_inside: int) -> np.ndarray:
    """Mean |image yaw change - gyro yaw change| per second over the spans the CAN log covers at the
    stamps moved by each lag (L,), rad/s (inf where fewer than ``min_inside`` are covered)."""
    lag = np.asarray(lags_s, dtype=float)[:, None]
    a, b = ti[None, :] - lag, tj[None, :] - lag  # the CAN times of the frames' moments
    inside = (a >= can_t_s[0]) & (b <= can_t_s[-1])
    d_gyro = np.interp(b, can_t_s, heading_rad) - np.interp(a, can_t_s, heading_rad)
    err = np.abs(d_image[None, :] - d_gyro) / (tj - ti)[None, :]
    n = inside.sum(axis=1)
    mean = np.where(inside, err, 0.0).sum(axis=1) / np.maximum(n, 1)
    return np.where(n >= min_inside, mean, np.inf)


def camera_clock_lag(
    image: ImageYaw,
    can_t_s,
    yaw_rate_radps,
    *,
    span_s: float = 0.5,
    max_lag_s: float = 60.0,
    coarse_step_s: float = 0.25,
    fine_step_s: float = 0.002,
) -> CameraClockLag:
    """Search the lag of the frame stamps against the CAN's at which the images' yaw changes over
    ``span_s`` match the gyro's best, within ``max_lag_s`` either way: in ``coarse_step_s``, then in
    ``fine_step_s`` about the best coarse lag. Turns make the yaw profile distinct; a lag counts only
    where the CAN log covers half the spans.

    Parameters
    ----------
    image : the frames' body yaw from the images (:class:`ImageYawChain`).
    can_t_s, yaw_rate_radps : (N,) CAN stamps (s, increasing) and calibrated yaw rate (rad/s, body z).

    Returns
    -------
    CameraClockLag (mismatches in deg/s).
    """
    t = as_times("CAN times", can_t_s, min_size=2)
    w = np.asarray(yaw_rate_radps, dtype=float)
    if w.shape != t.shape or not np.isfinite(w).all():
        raise DataError(f"camera clock lag: yaw rates {w.shape} must be finite, one per CAN time {t.shape}")
    i, j, each_s = _spans(image, span_s)
    if i.size == 0:
        return CameraClockLag(np.nan, np.nan, np.nan, 0, 0.0)
    ti, tj = image.t_s[i], image.t_s[j]
    d_image = image.yaw_rad[j] - image.yaw_rad[i]
    turning_s = np.count_nonzero(np.abs(d_image) / (tj - ti) > np.radians(TURNING_DEGPS)) * each_s
    heading = integrate_yaw_rate(t, w)
    mismatch = partial(
        _mismatch,
        ti=ti,
        tj=tj,
        d_image=d_image,
        can_t_s=t,
        heading_rad=heading,
        min_inside=max(1, i.size // 2),
    )
    lag, at_lag, at_zero = search_lag(mismatch, max_lag_s, coarse_step_s, fine_step_s)
    return CameraClockLag(
        lag, float(np.degrees(at_lag)), float(np.degrees(at_zero)), int(i.size), float(turning_s)
    )


def check_camera_clock(
    lag: CameraClockLag,
    path,
    *,
    min_spans: int = 20,
    min_turning_s: float = 3.0,
    min_lag_s: float = 1.0,
    min_gain_degps: float = 0.5,
) -> None:
    """Raise :class:`DataError`, naming ``path`` (camera/frames.csv), where the frame stamps clearly run
    seconds off the CAN's: at least ``min_spans`` spans, the images turning for ``min_turning_s`` (on a
    straight road the lag is not observable), and a best lag of ``min_lag_s`` or more that
    matches at least three times (and ``min_gain_degps``) better than the stamps as written."""
    if not lag.significant(min_spans=min_spans, min_turning_s=min_turning_s, min_lag_s=min_lag_s):
        return
    best, stamped = lag.mismatch_degps, lag.mismatch_as_stamped_degps
    if not (stamped >= 3.0 * best and stamped - best >= min_gain_degps):
        return
    utc = abs(lag.lag_s + GPS_MINUS_UTC_S) < 0.5
    raise DataError(
        f"the camera's frame stamps run {lag.lag_s:+.1f} s from the CAN log's: the turns the images show "
        f"match the gyro's best there (mean mismatch {best:.2f} deg/s over {lag.n_spans} spans, against "
        f"{stamped:.2f} deg/s as stamped)"
        + (f"; {GPS_MINUS_UTC_S:g} s behind GPS time is UTC (the leap seconds)" if utc else "")
        + "; write them in GPS time, as can.csv's (or give camera_time_offset in seconds in a --config file)",
        path,
    )
