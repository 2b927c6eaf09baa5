"""Online calibration of the wheel-speed scale (paper 3.3) and of the gyro (its bias, paper 3.4, and
optionally its scale).

Both fit a CAN quantity against a reference from GPS Doppler (the Doppler speed and the Doppler heading)
by least squares over a growing history: the estimate at each reference sample uses every accepted
sample up to and including it, so the online series is causal and its last value is the batch fit.
Reference samples are screened first (:mod:`dr_fg.staged.screening`: invalid, low speed, short-term
variation, innovation against the fit so far) and every rejected sample is counted.

Wheel scale ``s`` (this module): ``ref_speed = s * wheel_speed``, the wheel speed interpolated linearly at
the reference times. Its innovation test starts after ``innovation_min_samples`` accepted samples, and
each online fit also leaves out the samples of its own history that it puts more than
``max_innovation_mps`` off (:func:`_online_scale`: the first samples have no fit before them). The
gyro fit (bias and scale correction) lives in :mod:`dr_fg.staged.gyro_bias` and is re-exported here.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from pydantic import Field

from dr_fg.staged.config import StagedConfig
from dr_fg.staged.gyro_bias import GyroBiasConfig, GyroBiasFit, fit_gyro_bias
from dr_fg.staged.scale_history import online_scale
from dr_fg.staged.screening import (
    ScreenedFit,
    Screening,
    as_series,
    gate_innovations,
    online_at,
    screen_candidates,
    trailing_median_outliers,
)

__all__ = [
    "GyroBiasConfig",
    "GyroBiasFit",
    "Screening",
    "WheelScaleConfig",
    "WheelScaleFit",
    "fit_gyro_bias",
    "fit_wheel_scale",
    "trailing_median_outliers",
]


class WheelScaleConfig(StagedConfig):
    """Screening of the reference speed for the wheel-scale fit (see :mod:`dr_fg.staged.screening`)."""

    min_speed_mps: float = Field(1.0, ge=0.0)
    window_s: float = Field(1.0, gt=0.0)
    min_window_samples: int = Field(3, ge=1)
    max_variation_mps: float = Field(0.3, gt=0.0)
    max_innovation_mps: float = Field(0.3, gt=0.0)
    innovation_passes: int = Field(3, ge=0)
    innovation_min_samples: int = Field(10, ge=1)
    # An online estimate comes into force once its references span this many distinct whole seconds:
    # those of one short burst share one error (simulated seed 24: eight in 0.45 s, one satellite set,
    # 0.10-0.22 m/s high, held the scale 4-7 % high for 16 s). 1: in force from the first reference.
    # Where the references of the whole drive never span that many seconds, each estimate is in force
    # as it comes. 10 over 1 on 50 camera-less seeds: imu+gps-tc 0.278 -> 0.228 m per 100 m (README,
    # "Ten more drives").
    min_reference_seconds: int = Field(10, ge=1)
    # Beyond the paper, off by default so that the staged methods stay the paper's: the scale refined
    # by the accepted TC windows' own scale errors (dr_fg.staged.tc_scale), in force once
    # tc_min_windows windows are in it (README, "The wheel scale refined by the TC windows").
    refine_with_tc: bool = False
    tc_min_windows: int = Field(50, ge=1)
    # Each TC pass holds eps to a prior about the scale it is given, so one pass keeps part of the error
    # (most of it where the paper's fit found no references); more passes refine the refined scale.
    tc_passes: int = Field(1, ge=1)


@dataclass(frozen=True)
class WheelScaleFit(ScreenedFit):
    """Least-squares wheel-speed scale: ``true speed = scale * wheel speed``.

    ``scale`` and ``sigma`` (1-sigma, from the residual scatter) use every accepted sample (the
    screening's ``accepted`` is what the last fit kept). The online arrays are at the reference times
    ``t_s``: the fit over the samples at or before each time that passed the screening, less those that
    fit puts more than ``max_innovation_mps`` off (NaN before the first accepted sample; ``sigma_online``
    needs two; ``n_used_online`` counts what each fit kept). ``n_seconds_online`` counts the distinct
    whole seconds (from the first reference time) of the samples that passed the screening so far; an
    estimate is in force (``scale_in_force``, NaN before) from the first time that count reaches
    ``min_reference_seconds``; where it never does, every estimate is in force as it comes.
    """

    scale: float
    sigma: float
    residual_rms_mps: float
    screening: Screening
    t_s: np.ndarray
    scale_online: np.ndarray
    sigma_online: np.ndarray
    n_used_online: np.ndarray
    n_seconds_online: np.ndarray
    min_reference_seconds: int

    @property
    def scale_in_force(self) -> np.ndarray:
        """(R,) the online scale from the time it rests on ``min_reference_seconds`` seconds of
        references on, NaN before (the online scale itself where it never does)."""
        in_force = np.maximum.accumulate(self.n_seconds_online >= self.min_reference_seconds)
        return np.where(in_force, self.scale_online, np.nan) if in_force.any() else self.scale_online

    def scale_at(self, t_s, default: float = 1.0) -> np.ndarray:
        """The online scale in force at times ``t_s`` (latest estimate at or before), ``default`` before
        the first estimate in force."""
        return online_at(self.t_s, self.scale_in_force, t_s, default)


def _online_scale(w: np.ndarray, ref: np.ndarray, accepted: np.ndarray, min_samples: int, max_dev: float):
    """The online fit at every reference time, over the accepted samples up to it, less those more than
    ``max_dev`` off that very fit once it has ``min_samples`` (iterated until the set settles;
    :func:`dr_fg.staged.scale_history.online_scale`, O(n log n) over the drive).

    The innovation test checks a sample against the fit *before* it, so the first samples of a drive
    are never checked; a wrong one among them (seed 5 of the simulated canyon: one Doppler speed 0.48 m/s
    low among the first ten) would stay in every later fit. Here each online fit checks its own history
    again: still causal, it drops that sample as soon as the others outweigh it.

    Returns (scale, sigma, n_used, kept): (R,) each, ``kept`` the samples the last fit uses.
    """
    R = w.size
    idx = np.flatnonzero(accepted)  # at least one (the caller raises otherwise)
    fit_s, fit_sigma, fit_n, fit_kept = online_scale(w[idx], ref[idx], min_samples, max_dev)
    scale, sigma, n_used = np.full(R, np.nan), np.full(R, np.nan), np.zeros(R, dtype=int)
    scale[idx], sigma[idx], n_used[idx] = fit_s, fit_sigma, fit_n
    # between accepted samples the latest fit holds
    last = np.maximum.accumulate(np.where(accepted, np.arange(R), -1))
    held = last >= 0
    for x in (scale, sigma, n_used):
        x[held] = x[last[held]]
    kept = np.zeros(R, dtype=bool)
    kept[idx[fit_kept]] = True
    return scale, sigma, n_used, kept


def fit_wheel_scale(
    t_s, wheel_speed_mps, ref_t_s, ref_speed_mps, *, config: WheelScaleConfig | None = None
) -> WheelScaleFit:
    """Fit the wheel-speed scale to a reference (Doppler) speed over a growing history.

    Parameters
    ----------
    t_s : (N,) CAN times, s, strictly increasing.
    wheel_speed_mps : (N,) wheel speed as the car reports it, m/s.
    ref_t_s : (R,) reference times on the same time base, s, strictly increasing.
    ref_speed_mps : (R,) reference speed, m/s (NaN where there is none).
    config : screening thresholds.

    Returns
    -------
    WheelScaleFit; raises DataError when no reference sample survives the screening.
    """
    cfg = config or WheelScaleConfig()
    t, wheel = as_series("wheel speed", t_s, wheel_speed_mps)
    rt, ref = as_series("reference speed", ref_t_s, ref_speed_mps)
    inside = (rt >= t[0]) & (rt <= t[-1])
    w = np.where(inside, np.interp(rt, t, wheel), np.nan)
    masks = screen_candidates(
        rt, ref - w, ref, cfg.min_speed_mps, cfg.window_s, cfg.min_window_samples, cfg.max_variation_mps
    )

    def innovation(accepted: np.ndarray) -> np.ndarray:
        a, y = np.where(accepted, w, 0.0), np.where(accepted, ref, 0.0)
        s_ww, s_wy, n = (np.cumsum(x) for x in (a * a, a * y, accepted))
        with np.errstate(invalid="ignore", divide="ignore"):
            innov = ref - (s_wy - a * y) / (s_ww - a * a) * w  # the fit of the accepted samples before
        return np.where(n - accepted >= cfg.innovation_min_samples, innov, np.nan)

    scr = gate_innovations(masks, innovation, cfg.max_innovation_mps, cfg.innovation_passes)
    if scr.n_used == 0:
        raise scr.no_reference("wheel-scale fit: no usable reference speed", cfg.min_speed_mps)
    scale, sigma, n, kept = _online_scale(
        w, ref, scr.accepted, cfg.innovation_min_samples, cfg.max_innovation_mps
    )
    seconds = _distinct_seconds(rt, scr.accepted)
    scr = replace(scr, accepted=kept)  # what the history check dropped counts as turned away
    res = (ref - scale[-1] * w)[kept]
    return WheelScaleFit(
        scale=float(scale[-1]),
        sigma=float(sigma[-1]),
        residual_rms_mps=float(np.sqrt(np.mean(res**2))),
        screening=scr,
        t_s=rt,
        scale_online=scale,
        sigma_online=sigma,
        n_used_online=n,
        n_seconds_online=seconds,
        min_reference_seconds=cfg.min_reference_seconds,
    )


def _distinct_seconds(t_s: np.ndarray, accepted: np.ndarray) -> np.ndarray:
    """(R,) how many distinct whole seconds, counted from ``t_s[0]``, the accepted samples up to each
    one fall in."""
    second = np.floor(t_s - t_s[0]).astype(np.int64)
    first_in_second = np.zeros(t_s.size, dtype=bool)
    idx = np.flatnonzero(accepted)
    _, first = np.unique(second[idx], return_index=True)  # the earliest accepted sample of each second
    first_in_second[idx[first]] = True
    return np.cumsum(first_in_second)
