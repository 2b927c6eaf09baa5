"""Whether the observation file's Doppler is what RINEX says it is, judged against the orbits.

A Doppler written with the opposite sign, or a range rate in m/s written where the Doppler in Hz
belongs, passes every per-record check and then turns every heading and velocity into noise. Both show
against the broadcast orbits: almost all of a signal's pseudorange rate ``-lambda D`` is the
satellite's own range rate ``u . v_sat - c dts_dot`` (hundreds of m/s; the car adds at most tens), and
the receiver clock drift is common to one epoch. Taking each epoch's median out of both and fitting one
slope through every signal gives 1 for a Doppler as RINEX defines it, -1 for a negated one, and
``-lambda`` (``+lambda``) for a range rate (negated) in m/s. :func:`check_doppler` raises
:class:`~dr_fg.errors.DataError` on those three faults where the fit is clear; the slope and the
fit's R² are reported either way.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dr_fg.constants import GPS_L1_WAVELENGTH_M
from dr_fg.errors import DataError

MIN_EPOCHS = 20
"""Epochs with at least three signals the fit needs before a fault is called."""
MIN_R2 = 0.9
"""The share of the centred pseudorange rates a faulty slope must explain before it is called."""
_MATCH = 0.05  # a slope within 5 % of a fault's is taken for it


@dataclass(frozen=True)
class DopplerFit:
    """The measured pseudorange rates against the satellites' range rates, both less their epoch
    median: ``slope`` (1 expected), ``r2`` (the share of the measured rates' spread the slope
    explains), and the ``n_epochs`` (with at least three signals) and ``n_signals`` fitted."""

    slope: float
    r2: float
    n_epochs: int
    n_signals: int

    def as_dict(self) -> dict:
        return {"slope": self.slope, "r2": self.r2, "n_epochs": self.n_epochs, "n_signals": self.n_signals}


def fit_doppler(prr_mps, sat_range_rate_mps) -> DopplerFit:
    """Fit the measured pseudorange rates to the satellites' own range rates.

    Parameters
    ----------
    prr_mps : (E, S) measured pseudorange rate ``-lambda D``, m/s; NaN where none.
    sat_range_rate_mps : (E, S) ``u . v_sat - c dts_dot``: the rate a static receiver with a perfect
        clock would measure, m/s.

    Returns
    -------
    DopplerFit; NaN slope and R² where no epoch has three signals.
    """
    y, x = np.asarray(prr_mps, dtype=float), np.asarray(sat_range_rate_mps, dtype=float)
    if y.shape != x.shape or y.ndim != 2:
        raise DataError(f"pseudorange rates {y.shape} and satellite range rates {x.shape} must be one (E, S)")
    ok = np.isfinite(y) & np.isfinite(x)
    rows = ok.sum(axis=1) >= 3
    y, x, ok = y[rows], x[rows], ok[rows]
    if not rows.any():
        return DopplerFit(float("nan"), float("nan"), 0, 0)
    # the epoch median carries the receiver clock drift, common to every signal of the epoch
    yc = np.where(ok, y - np.nanmedian(np.where(ok, y, np.nan), axis=1, keepdims=True), 0.0)
    xc = np.where(ok, x - np.nanmedian(np.where(ok, x, np.nan), axis=1, keepdims=True), 0.0)
    sxx, sxy, syy = float(np.sum(xc * xc)), float(np.sum(xc * yc)), float(np.sum(yc * yc))
    slope = sxy / sxx if sxx > 0 else float("nan")
    r2 = 1.0 - float(np.sum((yc - slope * xc) ** 2)) / syy if syy > 0 else float("nan")
    return DopplerFit(slope, r2, int(rows.sum()), int(ok.sum()))


def check_doppler(fit: DopplerFit, path: Path | None = None) -> None:
    """Raise :class:`DataError`, naming the observation file, where the fit shows a negated Doppler or a
    range rate in m/s (see the module text); do nothing where it is 1 or does not tell."""
    if fit.n_epochs < MIN_EPOCHS or not fit.r2 >= MIN_R2:
        return
    where = f"over {fit.n_epochs} epochs (R² {fit.r2:.3f})"
    lam = GPS_L1_WAVELENGTH_M
    if abs(fit.slope + 1.0) <= _MATCH:
        raise DataError(
            f"the L1 Doppler has the wrong sign: -lambda*D follows the satellites' range rates with slope "
            f"{fit.slope:.3f} {where}, where RINEX Doppler (positive for an approaching satellite) gives "
            "+1; negate the Doppler column",
            path,
        )
    for sign, what in ((-1.0, "a range rate"), (1.0, "a negated range rate")):
        if abs(fit.slope / (sign * lam) - 1.0) <= _MATCH:
            raise DataError(
                f"the L1 Doppler holds {what} in m/s, not a Doppler in Hz: -lambda*D follows the "
                f"satellites' range rates with slope {fit.slope:.4f} {where}, {sign * lam:+.4f} for that "
                f"and +1 for a Doppler; divide the column by lambda = {lam:.5f} m"
                + (" and negate it" if sign < 0 else ""),
                path,
            )
