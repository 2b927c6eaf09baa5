"""Receiver positions for the line of sight along a dead-reckoned trajectory.

In a canyon the single-point fixes scatter by tens to hundreds of metres (NLOS pseudoranges), and even
their robust track (:func:`dr_fg.products.receiver_positions`) is off by 37 m at the median and by
190 m at the 95th percentile on the simulated demo drive. The line of sight turns by ``error / 20,000
km``, and times a satellite speed of ~3.9 km/s that is 0.04 m/s of range rate at 190 m: a satellite-
and time-dependent bias of the Doppler models, twice the simulated noise of a strong signal.

A dead-reckoned trajectory (wheel + gyro, corrected by the TC heading) keeps its shape to decimetres
over hundreds of metres; only where it sits is unknown. Moved onto the fixes by a robust offset (the
per-axis median of ``fix - track`` over the fixes of a 600 s window within ``max_deviation_m`` of it,
found by iteration from the median of all; :func:`dead_reckoned_positions`), it puts the receiver
within 8 m of the truth at the median on that drive, but no closer than the fixes' common NLOS bias.
:func:`pseudorange_shift` then moves it by the offset that best explains the pseudoranges themselves
(on that drive by 4.5 m: 8.0 -> 4.5 m off the truth at the median).
``RunConfig.receiver_track = "dead-reckoning"`` runs a first ``imu+gps-tc`` pass for it and computes
every product again on it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dr_fg.constants import C_MPS
from dr_fg.errors import DataError
from dr_fg.frames import R_ecef_enu, ecef_to_enu, enu_to_ecef
from dr_fg.gnss.ephemeris import satellite_states_at_reception
from dr_fg.gnss.geometry import elevation_azimuth
from dr_fg.gnss.velocity import cn0_variance
from dr_fg.io.containers import Ephemerides, GnssObservations, Origin
from dr_fg.products import ReceiverPositions
from dr_fg.trajectory import Trajectory

SOURCE_DEAD_RECKONED = 4
"""``ReceiverPositions.source`` of a dead-reckoned track."""

_CLOCK_ITERATIONS = 5
_MAX_CONDITION = 1e8
_CONVERGED_STEP_M = 1e-3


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


@dataclass(frozen=True)
class PseudorangeShift:
    """How the pseudoranges moved a track.

    Attributes
    ----------
    shift_enu_m : (E, 3) the shift added to the track at each GNSS epoch, ENU m.
    n_pseudoranges : pseudoranges above the mask, with C/N0, at epochs with at least two of them (with a
        clock per epoch a lone pseudorange says nothing about the position).
    n_inliers : those within ``robust_k`` sigma of the shifted track and their epoch's clock.
    longer : (E, S) the used pseudoranges more than ``robust_k`` sigma longer than the shifted track and
        their epoch's clock give: likely reflected.
    n_windows, n_windows_solved : distinct windows, and those with a geometry to solve (the others take
        their shift from their neighbours).
    """

    shift_enu_m: np.ndarray
    n_pseudoranges: int
    n_inliers: int
    longer: np.ndarray
    n_windows: int
    n_windows_solved: int


def pseudorange_shift(
    positions: ReceiverPositions,
    obs: GnssObservations,
    eph: Ephemerides,
    origin: Origin,
    *,
    window_s: float = 600.0,
    elevation_mask_deg: float = 10.0,
    sigma_floor_m: float = 1.0,
    cn0_coeff_m2hz: float = 1.0e5,
    robust_k: float = 2.0,
    max_iterations: int = 20,
) -> tuple[ReceiverPositions, PseudorangeShift]:
    """``positions`` shifted by the offset, per window, that best explains the pseudoranges.

    The fixes' median leaves a track as far off as the fixes' common NLOS bias: where one street keeps
    the same reflections for minutes, tens of metres. The pseudoranges themselves say more: over a
    window of a track whose shape is right, one 3-vector and a clock per epoch explain every direct
    pseudorange to metres, and an NLOS pseudorange is only ever longer. Model, per epoch k and
    satellite i: ``P_ki = |s_ki - (x_k + o)| + b_k - c dts_ki``, solved for ``o`` by Gauss-Newton
    with robust weights (Cauchy, then Geman-McClure, scale ``robust_k`` sigma); each epoch's clock
    ``b_k`` by the same weights, started from the lower quartile of its residuals because a reflection
    only lengthens a range.

    Parameters
    ----------
    positions : the track (ECEF m) to shift, at the epochs of ``obs``.
    obs, eph : the observations (pseudoranges, C/N0) and broadcast ephemerides.
    origin : the drive's ENU origin (for the shift's report in ENU).
    window_s : span of epochs each shift is solved over, s; grid every ``window_s / 8``, interpolated.
    elevation_mask_deg : satellites below are not used.
    sigma_floor_m, cn0_coeff_m2hz : pseudorange sigma ``sqrt(floor^2 + coeff 10^(-C/N0 / 10))``, m
        (2 m at 45 dB-Hz, 10 m at 30 dB-Hz).
    robust_k : scale of the robust weights, in sigmas.
    max_iterations : Gauss-Newton iterations per window (it stops below 1 mm).

    Returns
    -------
    (ReceiverPositions shifted, with the source and fixes of ``positions``; PseudorangeShift).

    Raises DataError when no window has a geometry to solve.
    """
    x = positions.pos_ecef_m
    if x.shape != (obs.n_epochs, 3) or not np.isfinite(x).all():
        raise DataError(f"a pseudorange shift needs a finite track at all {obs.n_epochs} epochs")
    sat = satellite_states_at_reception(obs, eph, x)
    el, _ = elevation_azimuth(x[:, None, :], sat.pos_ecef_m)
    used = sat.valid & np.isfinite(obs.pseudorange_m) & np.isfinite(obs.cn0_dbhz)
    used &= el >= np.radians(elevation_mask_deg)
    used &= (used.sum(axis=1) >= 2)[:, None]
    sigma = np.sqrt(cn0_variance(np.where(used, obs.cn0_dbhz, 0.0), sigma_floor_m, cn0_coeff_m2hz))
    corrected = np.where(used, obs.pseudorange_m + C_MPS * sat.clock_bias_s, 0.0)
    geometry = _PseudorangeGeometry(sat.pos_ecef_m, corrected, sigma * robust_k, used)
    t = obs.t_gps_s
    grid = np.arange(t[0], t[-1] + window_s / 8.0, window_s / 8.0)
    lo = np.searchsorted(t, grid - window_s / 2.0, "left")
    hi = np.searchsorted(t, grid + window_s / 2.0, "right")
    solved: dict[tuple[int, int], np.ndarray | None] = {}  # a drive shorter than the window: one solve
    for a, b in zip(lo, hi, strict=True):
        if (a, b) not in solved:
            solved[(a, b)] = geometry.solve(x, slice(a, b), max_iterations)
    nan = np.full(3, np.nan)
    grid_shift = np.array([nan if solved[key] is None else solved[key] for key in zip(lo, hi, strict=True)])
    if not np.isfinite(grid_shift[:, 0]).any():
        raise DataError("no window of the drive has a pseudorange geometry to shift the track by")
    shift = _offset_at(t, grid, grid_shift)
    moved = x + shift
    res = geometry.scaled_residuals(moved)
    report = PseudorangeShift(
        shift @ R_ecef_enu(origin.lat_deg, origin.lon_deg),
        int(used.sum()),
        int((used & (np.abs(res) <= 1.0)).sum()),
        used & (res > 1.0),
        len(solved),
        sum(s is not None for s in solved.values()),
    )
    return ReceiverPositions(moved, positions.source, positions.fix_ecef_m), report


@dataclass(frozen=True)
class _PseudorangeGeometry:
    """The pseudoranges of a drive on its (E, S) grid, for the shift of a track over windows of it.

    ``corrected_m`` is the pseudorange plus the satellite clock (``P + c dts``, 0 where ``used`` is
    False), ``scale_m`` the robust scale per measurement (``robust_k`` sigma; unread where unused)."""

    sat_ecef_m: np.ndarray
    corrected_m: np.ndarray
    scale_m: np.ndarray
    used: np.ndarray

    def residuals(self, x: np.ndarray, ep: slice, power: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(residual m, unit line of sight, weight) at the epochs ``ep`` of the track ``x``: the residual
        after each epoch's clock, the clock from the lower quartile refined by the same weights."""
        d = self.sat_ecef_m[ep] - x[ep, None, :]
        rho = np.linalg.norm(d, axis=-1)
        used, scale = self.used[ep], self.scale_m[ep]
        r = np.where(used, self.corrected_m[ep] - rho, np.nan)
        clock = np.zeros(r.shape[0])
        some = used.any(axis=1)
        clock[some] = _lower_quartile(r[some])
        for _ in range(_CLOCK_ITERATIONS):
            w = _robust_weights(r - clock[:, None], used, scale, power)
            clock[some] = (w * np.nan_to_num(r)).sum(axis=1)[some] / w.sum(axis=1)[some]
        res = np.where(used, r - clock[:, None], 0.0)
        los = np.where(used[..., None], d / rho[..., None], 0.0)
        return res, los, _robust_weights(res, used, scale, power)

    def solve(self, x: np.ndarray, ep: slice, max_iterations: int) -> np.ndarray | None:
        """The shift (3,) ECEF m of ``x`` over the epochs ``ep``, or None where the epochs' lines of
        sight (after each epoch's mean is taken off: its clock) leave the shift singular. Cauchy
        first, then Geman-McClure from there: the Cauchy minimum is found from tens of metres off, but
        its tail still lets the reflections pull (decimetres at a third of them reflected)."""
        shift = np.zeros(3)
        for power in (_CAUCHY, _GEMAN_MCCLURE):
            for _ in range(max_iterations):
                res, los, w = self.residuals(x + shift, ep, power)
                wsum = w.sum(axis=1, keepdims=True)
                mean_los = np.einsum("es,esi->ei", w, los) / np.where(wsum > 0, wsum, 1.0)
                c = np.where(w[..., None] > 0, los - mean_los[:, None, :], 0.0)
                N = np.einsum("esi,es,esj->ij", c, w, c)
                if not np.linalg.cond(N) < _MAX_CONDITION:
                    return None
                # the range shortens by los . step, so the residual grows by it: solve res + c . step = 0
                step = -np.linalg.solve(N, np.einsum("esi,es,es->i", c, w, res))
                shift += step
                if np.linalg.norm(step) < _CONVERGED_STEP_M:
                    break
        return shift

    def scaled_residuals(self, x: np.ndarray) -> np.ndarray:
        """(E, S) the residuals of the track ``x`` after each epoch's clock over the robust scale (0 where
        unused)."""
        res, _, _ = self.residuals(x, slice(0, x.shape[0]), _GEMAN_MCCLURE)
        return np.where(self.used, res / np.where(self.used, self.scale_m, 1.0), 0.0)


_CAUCHY, _GEMAN_MCCLURE = 1, 2


def _lower_quartile(r: np.ndarray) -> np.ndarray:
    """Per row of (N, S) the 25 % quantile of the finite values (linear between order statistics, as
    ``numpy.nanpercentile``, which loops over rows in Python: 20x slower here); each row has one."""
    n = np.isfinite(r).sum(axis=1)
    ordered = np.sort(r, axis=1)  # NaN last
    pos = 0.25 * (n - 1)
    lo = np.floor(pos).astype(int)
    hi = np.minimum(lo + 1, n - 1)
    rows = np.arange(r.shape[0])
    return ordered[rows, lo] + (pos - lo) * (ordered[rows, hi] - ordered[rows, lo])


def _robust_weights(res, used, scale, power: int) -> np.ndarray:
    """IRLS weights ``1 / ((1 + (res / scale)^2)^power scale^2)`` (the scale is ``robust_k`` sigma):
    Cauchy (1) or Geman-McClure (2); 0 where unused."""
    with np.errstate(invalid="ignore", divide="ignore"):
        w = 1.0 / ((1.0 + (res / scale) ** 2) ** power * scale**2)
    return np.where(used, w, 0.0)
