"""Screening of reference samples before an online calibration fit (wheel scale, gyro bias).

Every rejected sample is counted under the first test it fails:

- *invalid*: the reference or its speed is not finite, or the sample lies outside the CAN time span;
- *low speed*: the reference speed is below the fit's ``min_speed_mps`` (the Doppler heading is
  meaningless when the car stands, and the speed ratio is ill-conditioned);
- *variation*: the short-term variation of the reference relative to the CAN quantity is too large:
  with ``d = reference - CAN`` (speed difference, or heading difference after the gyro integration),
  ``|d - median(d over the trailing window_s)| > threshold``, or the trailing window holds fewer than
  ``min_window_samples`` candidates (no basis for the test, e.g. right after a gap);
- *innovation*: the sample is far from what the online fit of the accepted samples *before* it predicts.
  The variation test cannot see a reference that is wrong for seconds on end (a reflected GPS signal
  held by one wall gives a steady bias); the fit over the whole history can. The prediction comes from
  the previous pass's accepted samples, so the test is causal; passes repeat until the accepted set
  settles. A fit starts the test only once it is well determined, so that a first wrong sample cannot
  lock out the good ones after it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dr_fg.checks import as_times
from dr_fg.errors import DataError

LATE_SHARE = 0.25
"""The last quarter of a drive's candidate references, over which a fit's late rejections are counted."""


@dataclass(frozen=True)
class Screening:
    """Which reference samples entered a fit, and why the others did not."""

    accepted: np.ndarray  # (R,) bool
    n_rejected_invalid: int
    n_rejected_low_speed: int
    n_rejected_variation: int
    candidates: np.ndarray  # (R,) bool: passed the first three tests (the innovation test's input)

    @property
    def n_used(self) -> int:
        return int(self.accepted.sum())

    @property
    def n_rejected_innovation(self) -> int:
        """Candidates that the innovation test (or a fit's later check of its history) turned away."""
        return int(np.count_nonzero(self.candidates & ~self.accepted))

    @property
    def n_rejected(self) -> int:
        return (
            self.n_rejected_invalid
            + self.n_rejected_low_speed
            + self.n_rejected_variation
            + self.n_rejected_innovation
        )

    def late_innovation_rejections(self, share: float = LATE_SHARE) -> tuple[int, int]:
        """(turned away by the innovation test, candidates) over the last ``share`` of the candidates
        in time. A fit whose history has come to disagree with its reference (a gyro bias that drifts
        away from the growing history's mean) turns most late samples away while still reporting its
        old value, and the overall count hides it in a long drive's early acceptances."""
        idx = np.flatnonzero(self.candidates)
        late = idx[int(np.floor((1.0 - share) * idx.size)) :]
        return int(np.count_nonzero(~self.accepted[late])), int(late.size)

    def no_reference(self, what: str, min_speed_mps: float) -> DataError:
        """The error of a fit left without enough references, with the rejection counts."""
        return DataError(
            f"{what} ({self.n_rejected_invalid} invalid, {self.n_rejected_low_speed} below "
            f"{min_speed_mps} m/s, {self.n_rejected_variation} varying, {self.n_rejected_innovation} off "
            "the fit)"
        )


class ScreenedFit:
    """The sample counts of a fit that keeps its :class:`Screening` (as ``screening``)."""

    screening: Screening

    @property
    def n_used(self) -> int:
        return self.screening.n_used

    @property
    def n_rejected(self) -> int:
        return self.screening.n_rejected


def as_series(name: str, t_s, values) -> tuple[np.ndarray, np.ndarray]:
    """Times and values as float64 arrays; DataError unless 1-D, of one length, times finite and
    increasing (:func:`~dr_fg.checks.as_times`)."""
    t = as_times(name, t_s, min_size=0)
    v = np.asarray(values, dtype=float)
    if v.shape != t.shape:
        raise DataError(f"{name}: times {t.shape} and values {v.shape} must be 1-D of the same length")
    return t, v


def online_at(t_fit: np.ndarray, online: np.ndarray, t_s, default: float) -> np.ndarray:
    """The latest finite online value at or before each time ``t_s``, ``default`` before any."""
    known = np.isfinite(online)
    tk, vk = t_fit[known], online[known]
    i = np.searchsorted(tk, np.asarray(t_s, dtype=float), side="right") - 1
    return np.where(i >= 0, vk[np.clip(i, 0, None)], default) if tk.size else np.full(np.shape(t_s), default)


def trailing_median_outliers(t_s, x, window_s: float, threshold: float, min_count: int) -> np.ndarray:
    """Flag samples far from the median of a trailing time window.

    Parameters
    ----------
    t_s : (n,) increasing times, s.
    x : (n,) values.
    window_s : the window ``(t - window_s, t]`` (the sample itself included).
    threshold : largest accepted ``|x - median|``, in the unit of ``x``.
    min_count : a window with fewer samples flags its sample too.

    Returns
    -------
    (n,) bool, True where the sample fails.
    """
    t = np.asarray(t_s, dtype=float)
    x = np.asarray(x, dtype=float)
    n = t.size
    if n == 0:
        return np.zeros(0, dtype=bool)
    start = np.searchsorted(t, t - window_s, side="right")
    count = np.arange(n) - start + 1
    back = np.arange(n)[:, None] - np.arange(int(count.max()))[None, :]
    inside = back >= start[:, None]
    median = np.nanmedian(np.where(inside, x[np.clip(back, 0, None)], np.nan), axis=1)
    return (np.abs(x - median) > threshold) | (count < min_count)


def screen_candidates(
    ref_t_s: np.ndarray,
    d: np.ndarray,
    speed: np.ndarray,
    min_speed: float,
    window_s: float,
    min_count: int,
    threshold: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Masks (invalid, low speed, varying) of the first three tests of the module text (exclusive,
    in order) for differences ``d`` (R,) and reference speeds (R,) at times ``ref_t_s`` (R,).

    The variation window spans at least ``min_count`` reference epochs (``(min_count - 0.5)`` times
    their median spacing): from a 1 Hz receiver a 1 s window could never hold the three samples the
    test needs, and every reference failed it."""
    invalid = ~(np.isfinite(d) & np.isfinite(speed))
    low = ~invalid & (speed < min_speed)
    cand = ~invalid & ~low
    varies = np.zeros_like(cand)
    spacing = float(np.median(np.diff(ref_t_s))) if ref_t_s.size > 1 else 0.0
    window_s = max(window_s, (min_count - 0.5) * spacing)
    varies[cand] = trailing_median_outliers(ref_t_s[cand], d[cand], window_s, threshold, min_count)
    return invalid, low, varies


def gate_innovations(masks, innovation, threshold: float, passes: int) -> Screening:
    """The full screening: the candidates that pass ``masks`` (from :func:`screen_candidates`) and
    whose ``|innovation(accepted)|`` stays within ``threshold``, iterated at most ``passes`` times.

    ``innovation(accepted)`` gives, for every sample, its residual against the online fit of the
    accepted samples before it (NaN where that fit is not yet well determined, which passes).
    """
    invalid, low, varies = masks
    candidates = ~invalid & ~low & ~varies
    accepted = candidates
    for _ in range(passes):
        with np.errstate(invalid="ignore"):
            gated = candidates & ~(np.abs(innovation(accepted)) > threshold)
        if np.array_equal(gated, accepted):
            break
        accepted = gated
    return Screening(
        accepted=accepted,
        n_rejected_invalid=int(invalid.sum()),
        n_rejected_low_speed=int(low.sum()),
        n_rejected_variation=int(varies.sum()),
        candidates=candidates,
    )
