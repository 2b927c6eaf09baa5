"""The C/N0 a line-of-sight signal has at each elevation, learned from a drive's own signals.

A receiver's C/N0 rises with the satellite's elevation (the antenna's gain pattern, the path through
the atmosphere). A signal that reaches the antenna only by a reflection (NLOS) arrives weaker than a
direct one at the same elevation: the reflection loses power. Judged against one fixed C/N0, a strong
reflected signal from high up and a weak direct one from low down look alike; judged against the C/N0
expected at its own elevation they do not.

The template is the ``quantile`` (default 90 %) of the C/N0 of the signals in each elevation bin, made
non-decreasing in elevation and interpolated linearly between the bins' mean elevations (held flat
beyond the first and last). Even in a canyon where many signals are reflected, the strongest tenth at
each elevation is mostly direct (on the simulated demo drive 38 % of the signals are reflected). A
bin with fewer than ``min_samples`` signals is left out.

Measured: on the real static ESBC00DNK station (1 h at 30 s, GPS L1, open sky, every signal direct;
``tests/test_gnss_cn0_template.py``) 99 % of the 1,047 signals above 10 deg lie within 3.2 dB of
their template and the weakest 5.4 dB below it. On the simulated demo drive (seed 0, the 6,476
signals above 10 deg) 98 % of the direct ones lie within 3.2 dB and every one within 4.2 dB, and
the reflected ones 6.6-17.7 dB below: the simulator dims a reflection by 8-15 dB with 1 dB of noise,
and a real car's antenna and real reflections overlap more.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dr_fg.errors import EstimationError


@dataclass(frozen=True)
class Cn0Template:
    """The expected line-of-sight C/N0 against elevation.

    Attributes
    ----------
    el_deg : (B,) the bins' mean elevations, deg, increasing.
    cn0_dbhz : (B,) the expected C/N0 there, dB-Hz, non-decreasing.
    n_samples : (B,) signals per bin.
    """

    el_deg: np.ndarray
    cn0_dbhz: np.ndarray
    n_samples: np.ndarray

    def expected_dbhz(self, el_rad) -> np.ndarray:
        """The expected C/N0 (dB-Hz) at elevations ``el_rad`` (any shape; NaN stays NaN)."""
        el = np.degrees(np.asarray(el_rad, dtype=float))
        return np.where(np.isfinite(el), np.interp(np.nan_to_num(el), self.el_deg, self.cn0_dbhz), np.nan)

    def deficit_db(self, cn0_dbhz, el_rad) -> np.ndarray:
        """How far each signal lies below the template at its elevation, dB (positive: weaker)."""
        return self.expected_dbhz(el_rad) - np.asarray(cn0_dbhz, dtype=float)

    def weaker_than(self, cn0_dbhz, el_rad, deficit_db: float) -> np.ndarray:
        """(bool, same shape) the signals more than ``deficit_db`` below the template (False where the
        C/N0 or the elevation is NaN): likely reflected."""
        with np.errstate(invalid="ignore"):
            return self.deficit_db(cn0_dbhz, el_rad) > deficit_db


def learn_los_cn0_template(
    cn0_dbhz, el_rad, *, bin_deg: float = 5.0, quantile: float = 0.9, min_samples: int = 30
) -> Cn0Template:
    """Learn the line-of-sight C/N0 template from signals (module text).

    Parameters
    ----------
    cn0_dbhz, el_rad : C/N0 (dB-Hz) and elevation (rad) of the signals, any equal shapes; pairs with a
        NaN or an elevation below 0 are not used.
    bin_deg : width of the elevation bins, deg.
    quantile : the share of a bin's signals at or below its template value, in (0, 1].
    min_samples : fewest signals a bin needs to count.

    Raises
    ------
    EstimationError
        Fewer than two bins hold ``min_samples`` signals: too little to tell the C/N0's rise with
        elevation.
    """
    cn0 = np.asarray(cn0_dbhz, dtype=float)
    el = np.asarray(el_rad, dtype=float)
    if cn0.shape != el.shape:
        raise ValueError(f"cn0_dbhz {cn0.shape} and el_rad {el.shape} must have the same shape")
    if not (bin_deg > 0 and 0 < quantile <= 1 and min_samples >= 1):
        raise ValueError(
            "need bin_deg > 0, 0 < quantile <= 1 and min_samples >= 1, "
            f"got {bin_deg}, {quantile}, {min_samples}"
        )
    ok = np.isfinite(cn0) & np.isfinite(el) & (el >= 0.0)
    el_deg, c = np.degrees(el[ok]), cn0[ok]
    b = np.floor(el_deg / bin_deg).astype(int)
    centres, values, counts = [], [], []
    for k in np.unique(b):
        in_bin = b == k
        if in_bin.sum() >= min_samples:
            centres.append(el_deg[in_bin].mean())
            values.append(np.quantile(c[in_bin], quantile))
            counts.append(int(in_bin.sum()))
    if len(centres) < 2:
        raise EstimationError(
            f"too few signals to learn the C/N0 template: {ok.sum()} usable, {len(centres)} elevation "
            f"bin(s) of {bin_deg:g} deg with at least {min_samples}"
        )
    return Cn0Template(np.array(centres), np.maximum.accumulate(np.array(values)), np.array(counts))
