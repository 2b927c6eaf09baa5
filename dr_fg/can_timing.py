"""The CAN log's time offset against GPS time, from the yaw rate and the Doppler headings in turns.

The data format asks for every time stamp in GPS time, but the bus and a logger's clock often delay the
car's signals by tens of milliseconds, and in a turn a late yaw rate turns the gyro heading late (20 ms
at 0.3 rad/s is 0.34 deg). On the simulated Shinjuku drive (seed 0) CAN stamps 20 ms late took
``imu+gps-tc`` from 0.074 to 0.353 m per 100 m and ``joint-novo`` from 0.042 to 0.208.

Each turn (the yaw rate above ``turn_rate_radps``, runs less than ``merge_gap_s`` apart joined) with the
reference headings of its ``pad_s`` either side is one estimate. With ``H`` the integrated measured yaw
rate and ``phi_j`` the reference (body) headings, a CAN log whose stamps run ``delta`` late gives::

    wrap(phi_j - H(t_j)) = h0 + b (t_j - mean t) + delta * omega(t_j) + noise

(``H(t + delta) ~ H(t) + delta omega(t)``; ``h0`` and ``b``, the gyro bias, are the turn's own, so slow
errors of either stay out), solved again with ``H`` and ``omega`` taken at ``t + delta`` until the
step is below 0.1 ms (Gauss-Newton: on a noise-free synthetic drive 100 ms late the linear model
alone gives 99.2 ms). References
more than ``rejection_sigmas`` robust standard deviations off a turn's fit are left out and counted.
A turn's estimate counts where it is plausible (within
``max_offset_s``, sigma below ``max_turn_sigma_s``). The turns are combined by their weighted mean; its
sigma is widened by the turns' disagreement beyond their own sigmas, because in a street canyon a
reflected signal biases the Doppler headings for seconds and the residuals are not white. It takes two
turns that agree to call an offset significant.

Stamps seconds off (a logger's clock in UTC, 18 s behind GPS time, or a wrong epoch) lie beyond that
linear model. :func:`can_clock_lag` searches them from the wheel speed against the Doppler speeds over
60 s either way, and :func:`check_can_clock` stops a run where a lag of a second or more clearly fits
better than the stamps as written (on the demo drive's streams stamped 18 s early, ``imu+gps-tc`` ran
to 4009 m per 100 m).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np

from dr_fg.checks import as_times
from dr_fg.errors import DataError
from dr_fg.frames import wrap_angle
from dr_fg.staged.dead_reckoning import integrate_yaw_rate

_ROBUST_PASSES = 5
_REFINEMENTS = 6
_CONVERGED_S = 1e-4
_UNKNOWNS = 3  # h0, b, delta per turn


@dataclass(frozen=True)
class CanTimeOffset:
    """The combined estimate ``offset_s`` (CAN stamps minus GPS time, s; positive: the CAN runs late) and
    its 1-sigma ``sigma_s`` (NaN and inf without a usable turn); per usable turn its time (s), offset
    (s) and sigma (s); ``n_used`` references entered those fits, ``n_rejected`` were left out as
    outliers; ``n_turns_skipped`` turns had too few references or an implausible estimate."""

    offset_s: float
    sigma_s: float
    turn_t_s: np.ndarray
    turn_offset_s: np.ndarray
    turn_sigma_s: np.ndarray
    n_used: int
    n_rejected: int
    n_turns_skipped: int

    def lever_x_equivalent_m(self, can_t_s, wheel_speed_mps) -> float:
        """The error of the antenna's lever arm along body x that would turn the turns' Doppler headings
        as this offset does, m (NaN without a turn): a lever ``l_x`` puts the antenna's course
        ``omega l_x / V`` ahead of the body heading in a turn, as a CAN log ``l_x / V`` late does. Each
        turn's offset times the wheel speed (m/s, at the CAN times ``can_t_s``) in its middle, weighted
        by its sigma so scaled; positive: the antenna sits that much further ahead than the drive says."""
        if self.turn_t_s.size == 0:
            return float("nan")
        t, v = np.asarray(can_t_s, dtype=float), np.asarray(wheel_speed_mps, dtype=float)
        speed = np.abs(np.interp(self.turn_t_s, t, v))
        weight = 1.0 / np.maximum(self.turn_sigma_s * speed, 1e-9) ** 2
        return float(np.sum(weight * self.turn_offset_s * speed) / np.sum(weight))

    def significant(self, min_offset_s: float = 0.01, n_sigma: float = 3.0) -> bool:
        """Whether at least two turns tell an offset of ``min_offset_s`` or more, ``n_sigma`` sigmas
        from zero."""
        return (
            self.turn_offset_s.size >= 2
            and abs(self.offset_s) >= min_offset_s
            and abs(self.offset_s) > n_sigma * self.sigma_s
        )


def _turns(
    t: np.ndarray, rate: np.ndarray, turn_rate: float, merge_gap_s: float
) -> list[tuple[float, float]]:
    """(start, end) times of the runs of ``|rate| > turn_rate``, runs closer than ``merge_gap_s`` joined."""
    idx = np.flatnonzero(np.abs(rate) > turn_rate)
    if idx.size == 0:
        return []
    runs = np.split(idx, np.flatnonzero(np.diff(t[idx]) > merge_gap_s) + 1)
    return [(float(t[r[0]]), float(t[r[-1]])) for r in runs]


def _fit_turn(tt, e, om, rejection_sigmas: float):
    """Robust least squares of one turn's model; (delta, sigma, used mask) or None if it is singular or
    leaves fewer than three degrees of freedom."""
    A = np.stack([np.ones_like(tt), tt - tt.mean(), om], axis=1)
    used = np.ones(tt.size, dtype=bool)
    for _ in range(_ROBUST_PASSES):
        if used.sum() - _UNKNOWNS < 3:
            return None
        x, *_ = np.linalg.lstsq(A[used], e[used], rcond=None)
        r = e - A @ x
        spread = 1.4826 * np.median(np.abs(r[used] - np.median(r[used])))
        now = np.abs(r) <= rejection_sigmas * max(spread, 1e-12)
        if np.array_equal(now, used):
            break
        used = now
    dof = int(used.sum()) - _UNKNOWNS
    normal = A[used].T @ A[used]
    if dof < 3 or np.linalg.matrix_rank(normal) < _UNKNOWNS:
        return None
    variance = float(np.sum(r[used] ** 2)) / dof
    return float(x[2]), float(np.sqrt(variance * np.linalg.inv(normal)[2, 2])), used


def estimate_can_time_offset(
    can_t_s,
    yaw_rate_radps,
    ref_t_s,
    ref_heading_rad,
    *,
    turn_rate_radps: float = 0.1,
    merge_gap_s: float = 2.0,
    pad_s: float = 3.0,
    min_references: int = 8,
    rejection_sigmas: float = 3.0,
    max_offset_s: float = 0.5,
    max_turn_sigma_s: float = 0.2,
) -> CanTimeOffset:
    """Estimate how late the CAN stamps run from the yaw rate against reference headings in the turns.

    Parameters
    ----------
    can_t_s, yaw_rate_radps : (N,) CAN stamps (s, increasing) and measured yaw rate (rad/s, body z).
    ref_t_s, ref_heading_rad : (R,) times (s, the GPS time base) and body headings (ENU yaw, rad, any
        wrapping) of the references; NaN headings are skipped.
    turn_rate_radps, merge_gap_s, pad_s : what a turn is (module text), rad/s and s.
    min_references : references a turn needs.
    rejection_sigmas : outlier threshold in robust (MAD) standard deviations.
    max_offset_s, max_turn_sigma_s : a turn's estimate beyond either is skipped (the model is linear in
        the offset, and a turn with too few references off the straights tells nothing), s.

    Returns
    -------
    CanTimeOffset (offset NaN, sigma inf where no turn could be used).

    Raises
    ------
    DataError
        CAN times not increasing, a yaw rate not finite or not matching them, or reference arrays of
        unequal shape.
    """
    t = np.asarray(can_t_s, dtype=float)
    w = np.asarray(yaw_rate_radps, dtype=float)
    rt = np.asarray(ref_t_s, dtype=float)
    ref = np.asarray(ref_heading_rad, dtype=float)
    H = integrate_yaw_rate(t, w)  # checks the CAN series
    if rt.ndim != 1 or ref.shape != rt.shape:
        raise DataError(f"CAN time offset: reference times {rt.shape} and headings {ref.shape} differ")
    found, n_used, n_rejected, skipped = [], 0, 0, 0
    for start, end in _turns(t, w, turn_rate_radps, merge_gap_s):
        m = (rt >= max(start - pad_s, t[0])) & (rt <= min(end + pad_s, t[-1])) & np.isfinite(ref)
        fit, shift = None, 0.0
        if m.sum() >= min_references:
            tt = rt[m]
            for _ in range(_REFINEMENTS):  # Gauss-Newton: the model is linear in the offset only near it
                e = np.unwrap(wrap_angle(ref[m] - np.interp(tt + shift, t, H)))
                fit = _fit_turn(tt, e, np.interp(tt + shift, t, w), rejection_sigmas)
                if fit is None or abs(shift + fit[0]) > max_offset_s:
                    break
                shift += fit[0]
                if abs(fit[0]) < _CONVERGED_S:
                    break
        if fit is None or abs(shift) > max_offset_s or fit[1] > max_turn_sigma_s:
            skipped += 1
            continue
        found.append((0.5 * (start + end), shift, fit[1]))
        n_used += int(fit[2].sum())
        n_rejected += int((~fit[2]).sum())
    if not found:
        return CanTimeOffset(np.nan, np.inf, *(np.zeros(0) for _ in range(3)), n_used, n_rejected, skipped)
    tc, d, s = (np.array(col) for col in zip(*found, strict=True))
    weight = 1.0 / s**2
    mean = float(np.sum(weight * d) / np.sum(weight))
    chi2 = float(np.sum(weight * (d - mean) ** 2))
    widen = np.sqrt(max(1.0, chi2 / (d.size - 1))) if d.size > 1 else 1.0
    sigma = float(widen / np.sqrt(np.sum(weight)))
    return CanTimeOffset(mean, sigma, tc, d, s, n_used, n_rejected, skipped)


_MAX_LAG_REFERENCES = 2000
GPS_MINUS_UTC_S = 18.0
"""GPS time runs this far ahead of UTC (leap seconds since 1980, unchanged since 2017), s."""


@dataclass(frozen=True)
class CanClockLag:
    """How far the CAN stamps run from GPS time on the scale of seconds, from the wheel speed against
    the Doppler speeds: ``lag_s`` (CAN stamp minus GPS time of one moment, s) at which they match best,
    the median ``|Doppler speed - wheel speed|`` there and as stamped (m/s), over ``n_fixes`` fixes."""

    lag_s: float
    mismatch_mps: float
    mismatch_as_stamped_mps: float
    n_fixes: int


def _mismatch(lags_s, can_t_s, wheel_mps, ref_t_s, ref_mps, min_inside: int) -> np.ndarray:
    """Median |reference speed - wheel speed at the stamp t + lag| over the references whose stamp the
    CAN log covers (inf where fewer than ``min_inside`` are covered), for each lag (L,)."""
    tq = ref_t_s[None, :] + np.asarray(lags_s, dtype=float)[:, None]
    inside = (tq >= can_t_s[0]) & (tq <= can_t_s[-1])
    err = np.where(inside, np.abs(ref_mps[None, :] - np.interp(tq, can_t_s, wheel_mps)), np.nan)
    # a lag that covers no reference would warn as an all-NaN median; it is refused below in any case
    med = np.nanmedian(np.where(inside.any(axis=1, keepdims=True), err, 0.0), axis=1)
    return np.where(inside.sum(axis=1) >= min_inside, med, np.inf)


def can_clock_lag(
    can_t_s,
    wheel_speed_mps,
    ref_t_s,
    ref_speed_mps,
    *,
    max_lag_s: float = 60.0,
    coarse_step_s: float = 0.25,
    fine_step_s: float = 0.05,
) -> CanClockLag:
    """Search the lag of the CAN stamps against GPS time at which the wheel speed matches the Doppler
    speeds best, within ``max_lag_s`` either way: in ``coarse_step_s``, then in ``fine_step_s`` about
    the best coarse lag. Starts and stops make the speed profile distinct; the median keeps reflected
    fixes out. A lag counts only where half the references' stamps fall inside the CAN log.

    Parameters
    ----------
    can_t_s, wheel_speed_mps : (N,) CAN stamps (s, increasing) and wheel speed (m/s).
    ref_t_s, ref_speed_mps : (R,) GPS times (s) and horizontal Doppler speeds (m/s; NaN: none).

    Returns
    -------
    CanClockLag (NaN lag without a finite reference).
    """
    t, w = as_times("CAN times", can_t_s, min_size=2), np.asarray(wheel_speed_mps, dtype=float)
    if w.shape != t.shape or not np.isfinite(w).all():
        raise DataError(f"CAN clock lag: wheel speeds {w.shape} must be finite, one per CAN time {t.shape}")
    rt, rv = np.asarray(ref_t_s, dtype=float), np.asarray(ref_speed_mps, dtype=float)
    if rt.ndim != 1 or rv.shape != rt.shape:
        raise DataError(f"CAN clock lag: reference times {rt.shape} and speeds {rv.shape} differ")
    keep = np.flatnonzero(np.isfinite(rt) & np.isfinite(rv))
    keep = keep[:: max(1, keep.size // _MAX_LAG_REFERENCES)]  # a long drive's median needs no more
    rt, rv = rt[keep], rv[keep]
    if rt.size == 0:
        return CanClockLag(np.nan, np.nan, np.nan, 0)
    mismatch = partial(
        _mismatch, can_t_s=t, wheel_mps=w, ref_t_s=rt, ref_mps=rv, min_inside=max(1, rt.size // 2)
    )
    lag, at_lag, at_zero = search_lag(mismatch, max_lag_s, coarse_step_s, fine_step_s)
    return CanClockLag(lag, at_lag, at_zero, int(rt.size))


def search_lag(
    mismatch, max_lag_s: float, coarse_step_s: float, fine_step_s: float
) -> tuple[float, float, float]:
    """The lag within ``max_lag_s`` either way at which ``mismatch`` (lags (L,) -> (L,)) is least: in
    ``coarse_step_s``, then in ``fine_step_s`` about the best coarse lag. Returns the lag (s), the
    mismatch there and the mismatch at lag 0."""
    coarse = np.arange(-max_lag_s, max_lag_s + 0.5 * coarse_step_s, coarse_step_s)
    best = coarse[int(np.argmin(mismatch(coarse)))]
    fine = best + np.arange(-coarse_step_s, coarse_step_s + 0.5 * fine_step_s, fine_step_s)
    m = mismatch(fine)
    k = int(np.argmin(m))
    # the grid's sums leave 1e-16 where the lag is 0
    return round(float(fine[k]), 9), float(m[k]), float(mismatch(np.zeros(1))[0])


def check_can_clock(lag: CanClockLag, path, *, min_fixes: int = 20, min_lag_s: float = 1.0) -> None:
    """Raise :class:`DataError`, naming ``can.csv``, where its stamps clearly run seconds off GPS time:
    at least ``min_fixes`` fixes, a best lag of ``min_lag_s`` or more that matches at least three times
    (and 0.3 m/s) better than the stamps as written. Latencies under a second are
    :func:`estimate_can_time_offset`'s."""
    if lag.n_fixes < min_fixes or not abs(lag.lag_s) >= min_lag_s:
        return
    gain = lag.mismatch_as_stamped_mps - lag.mismatch_mps
    if not (lag.mismatch_as_stamped_mps >= 3.0 * lag.mismatch_mps and gain >= 0.3):
        return
    utc = abs(lag.lag_s + GPS_MINUS_UTC_S) < 0.5
    raise DataError(
        f"the CAN stamps run {lag.lag_s:+.1f} s from GPS time: the wheel speed matches the Doppler speed "
        f"best there (median mismatch {lag.mismatch_mps:.2f} m/s over {lag.n_fixes} fixes, against "
        f"{lag.mismatch_as_stamped_mps:.2f} m/s as stamped)"
        + (f"; {GPS_MINUS_UTC_S:g} s behind GPS time is UTC (the leap seconds)" if utc else "")
        + "; write them in GPS time (or give can_time_offset in seconds in a --config file)",
        path,
    )
