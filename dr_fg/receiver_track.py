"""Receiver positions for the line of sight along a dead-reckoned trajectory.

In a canyon the single-point fixes scatter by tens to hundreds of metres (NLOS pseudoranges), and even
their robust track (:func:`dr_fg.products.receiver_positions`) is off by 37 m at the median and by
190 m at the 95th percentile on the simulated demo drive. The line of sight turns by ``error / 20,000
km``, and times a satellite speed of ~3.9 km/s that is 0.04 m/s of range rate at 190 m: a satellite-
and time-dependent bias of the Doppler models, twice the simulated noise of a strong signal.

A dead-reckoned trajectory (wheel + gyro, corrected by the TC heading) keeps its shape to decimetres
over hundreds of metres; only where it sits is unknown. Moved onto the fixes by a robust offset (the
per-axis median of ``fix - track`` over the fixes of a 600 s window within ``max_deviation_m`` of it,
found by iteration from the median of all), it puts the receiver within 8 m of the truth at the
median on that drive. :func:`dead_reckoned_positions` builds it; ``RunConfig.receiver_track =
"dead-reckoning"`` runs a first ``imu+gps-tc`` pass for it and computes every product again on it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dr_fg.errors import DataError
from dr_fg.frames import ecef_to_enu, enu_to_ecef
from dr_fg.io.containers import Origin
from dr_fg.products import ReceiverPositions
from dr_fg.trajectory import Trajectory

SOURCE_DEAD_RECKONED = 4
"""``ReceiverPositions.source`` of a dead-reckoned track."""


@dataclass(frozen=True)
class TrackOffset:
    """How a dead-reckoned track was moved onto the single-point fixes.

    Attributes
    ----------
    offset_enu_m : (E, 3) the offset added to the track at each GNSS epoch, ENU m.
    n_fixes : epochs with a single-point fix.
    n_used : fixes within ``max_deviation_m`` of the moved track, whose medians the offset is.
    median_distance_m : median distance of the used fixes from the moved track, m.
    """

    offset_enu_m: np.ndarray
    n_fixes: int
    n_used: int
    median_distance_m: float


def dead_reckoned_positions(
    rx: ReceiverPositions,
    t_gps_s: np.ndarray,
    trajectory: Trajectory,
    origin: Origin,
    lever_arm_body_m,
    *,
    window_s: float = 600.0,
    max_deviation_m: float = 30.0,
    max_iterations: int = 10,
) -> tuple[ReceiverPositions, TrackOffset]:
    """The antenna's positions along ``trajectory`` at the GNSS epochs, moved onto the fixes of ``rx``.

    The offset is the per-axis median of ``fix - track`` over the fixes within ``window_s / 2`` of a
    grid time (every ``window_s / 8``), interpolated between them: one constant over a drive shorter
    than the window, a slowly varying one where a long drive's dead reckoning drifts by metres.

    Parameters
    ----------
    rx : receiver positions whose ``fix_ecef_m`` holds the single-point fixes (E, 3), ECEF m.
    t_gps_s : (E,) GNSS epoch times, s (the trajectory's time base), increasing; the trajectory is
        interpolated there (:meth:`Trajectory.interpolate`), its end poses held outside its span.
    trajectory : the body's dead-reckoned poses in the drive's ENU frame (positions m).
    origin : the ENU frame's origin.
    lever_arm_body_m : (3,) antenna position in the body frame, m.
    window_s : span of fixes each offset is the median of, s. Not shorter: 120 s windows followed the
        fixes' own NLOS bias for minutes (simulated 2 km seed 7: 9.4 -> 32 m off at the median).
    max_deviation_m : fixes farther than this from the moved track do not pull it (at least half of the
        fixes always do).
    max_iterations : iterations of the offset.

    Returns
    -------
    (ReceiverPositions with source 4 at every epoch and the fixes of ``rx``, TrackOffset).

    Raises DataError when ``rx`` holds no fixes (a static receiver) or none is finite.
    """
    t = np.asarray(t_gps_s, dtype=float)
    if rx.fix_ecef_m is None or not np.isfinite(rx.fix_ecef_m).all(axis=1).any():
        raise DataError("a dead-reckoned receiver track needs single-point fixes, and there are none")
    if rx.fix_ecef_m.shape != (t.size, 3):
        raise DataError(f"{rx.fix_ecef_m.shape[0]} fixes for {t.size} GNSS epochs")
    pose = trajectory.interpolate(np.clip(t, trajectory.t_s[0], trajectory.t_s[-1]))
    antenna = pose.p_enu_m + pose.R_enu_body @ np.asarray(lever_arm_body_m, dtype=float)
    valid = np.isfinite(rx.fix_ecef_m).all(axis=1)
    tf = t[valid]
    d = ecef_to_enu(rx.fix_ecef_m[valid], origin) - antenna[valid]
    grid = np.arange(tf[0], tf[-1] + window_s / 8.0, window_s / 8.0)
    used = np.ones(tf.size, dtype=bool)
    for _ in range(max_iterations):
        grid_offset = _windowed_median(tf, d, used, grid, window_s / 2.0)
        r = np.linalg.norm(d - _offset_at(tf, grid, grid_offset), axis=1)
        now = r <= max(max_deviation_m, float(np.median(r)))
        if np.array_equal(now, used):
            break
        used = now
    else:  # not settled: the offset of the last set of fixes
        grid_offset = _windowed_median(tf, d, used, grid, window_s / 2.0)
        r = np.linalg.norm(d - _offset_at(tf, grid, grid_offset), axis=1)
    offset = _offset_at(t, grid, grid_offset)
    positions = ReceiverPositions(
        enu_to_ecef(antenna + offset, origin), np.full(t.size, SOURCE_DEAD_RECKONED), rx.fix_ecef_m
    )
    return positions, TrackOffset(offset, int(valid.sum()), int(used.sum()), float(np.median(r[used])))


def _windowed_median(tf, d, used, grid, half_s) -> np.ndarray:
    """(G, 3) per grid time the per-axis median of ``d`` over the used fixes within ``half_s`` of it;
    NaN where there are none."""
    out = np.full((grid.size, 3), np.nan)
    lo, hi = np.searchsorted(tf, grid - half_s, "left"), np.searchsorted(tf, grid + half_s, "right")
    for g, (a, b) in enumerate(zip(lo, hi, strict=True)):
        if used[a:b].any():
            out[g] = np.median(d[a:b][used[a:b]], axis=0)
    return out


def _offset_at(t, grid, grid_offset) -> np.ndarray:
    """(N, 3) the grid's offsets interpolated at ``t`` (held beyond the ends), over the grid times
    that have one (at least one has: the used fixes are never fewer than half)."""
    has = np.isfinite(grid_offset[:, 0])
    return np.column_stack([np.interp(t, grid[has], grid_offset[has, k]) for k in range(3)])
