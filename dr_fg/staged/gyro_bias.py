"""Online gyro yaw-rate bias (paper 3.4): the gyro-integrated heading fitted to the Doppler heading.

Model, ``true rate = measured rate - b``: a reference heading at time ``t`` is ``h0 + H(t) - b (t - t_a)``
with ``H`` the trapezoid integral of the measured yaw rate and ``t_a`` the first accepted reference time,
so the difference ``e = ref - H`` is a line in time whose slope is the bias. A Doppler heading's noise
is ``heading_sigma_mps / speed`` (a lateral velocity error over the speed), which weights it.

Two more sources of information enter the same least squares:

- *standstill*: while the wheel speed has read exactly zero for ``standstill_min_s`` the car does not
  turn, so every yaw-rate sample measures the bias itself (sigma ``gyro_sigma_radps``). Stops at lights
  give the bias in seconds even in a street canyon, where Doppler headings are rare and far apart;
- a zero-mean prior of sigma ``bias_prior_sigma_radps`` (a MEMS gyro's bias range), which keeps the
  slope sane while the headings span too short a time to fix it.

The estimate at a reference time uses the accepted headings up to it and the standstill samples up to
it (causal). The online bias is reported once its a-priori 1-sigma is at most ``max_sigma_radps``.
References are screened by :mod:`dr_fg.staged.screening`; ``window_s`` is also the largest gap across
which ``e`` is unwrapped sample to sample, and after a longer gap the next stretch is put on the 2 pi
branch nearest the running fit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import Field

from dr_fg.errors import DataError
from dr_fg.frames import wrap_angle
from dr_fg.staged.config import StagedConfig
from dr_fg.staged.dead_reckoning import gyro_heading_at
from dr_fg.staged.screening import (
    ScreenedFit,
    Screening,
    as_series,
    gate_innovations,
    online_at,
    screen_candidates,
)


class GyroBiasConfig(StagedConfig):
    """Screening, weights and priors of the gyro-bias fit (module text)."""

    min_speed_mps: float = Field(2.0, ge=0.0)
    window_s: float = Field(1.0, gt=0.0)
    min_window_samples: int = Field(3, ge=1)
    max_variation_rad: float = Field(float(np.radians(3.0)), gt=0.0)
    max_innovation_rad: float = Field(float(np.radians(2.0)), gt=0.0)
    innovation_passes: int = Field(3, ge=0)
    innovation_min_samples: int = Field(10, ge=1)
    heading_sigma_mps: float = Field(0.1, gt=0.0)
    gyro_sigma_radps: float = Field(float(np.radians(0.1)), gt=0.0)
    standstill_min_s: float = Field(1.0, ge=0.0)
    bias_prior_sigma_radps: float = Field(float(np.radians(1.0)), gt=0.0)
    max_sigma_radps: float = Field(float(np.radians(0.02)), gt=0.0)


@dataclass(frozen=True)
class GyroBiasFit(ScreenedFit):
    """Least-squares gyro yaw-rate bias, rad/s: ``true rate = measured rate - bias``.

    ``sigma_radps`` is its a-priori 1-sigma. ``heading0_rad`` is the fitted heading at ``t_anchor_s`` (the
    first accepted reference time; both NaN when only standstill samples fixed the bias), so the
    calibrated heading is ``heading0_rad + (H(t) - H(t_anchor_s)) - bias_radps * (t - t_anchor_s)``
    with ``H`` the integral of the measured rate. The online arrays are at the reference times ``t_s``
    (NaN while the bias is not yet known to ``max_sigma_radps``); ``n_standstill`` counts the
    standstill samples used.
    """

    bias_radps: float
    sigma_radps: float
    heading0_rad: float
    t_anchor_s: float
    residual_rms_rad: float
    screening: Screening
    n_standstill: int
    t_s: np.ndarray
    bias_online: np.ndarray
    sigma_online: np.ndarray
    n_used_online: np.ndarray

    def bias_at(self, t_s, default: float = 0.0) -> np.ndarray:
        """The online bias in force at times ``t_s``, ``default`` before it is known."""
        return online_at(self.t_s, self.bias_online, t_s, default)


def standstill_mask(t_s, wheel_speed_mps, min_s: float) -> np.ndarray:
    """(N,) bool: the wheel speed reads exactly zero and has done so for at least ``min_s`` seconds up
    to the sample (causal: the start of a stop is left out, its end is not known in advance)."""
    t = np.asarray(t_s, dtype=float)
    zero = np.asarray(wheel_speed_mps, dtype=float) == 0.0
    start = np.flatnonzero(zero & ~np.concatenate([[False], zero[:-1]]))
    run_start = np.full(t.size, -1)
    run_start[start] = start
    run_start = np.maximum.accumulate(run_start)
    return zero & (run_start >= 0) & (t - t[np.clip(run_start, 0, None)] >= min_s)


@dataclass(frozen=True)
class _Information:
    """Fixed parts of the normal equations at each reference time: the standstill sums (information
    ``G`` and ``G * mean rate``) of the samples up to it, and the prior information of the bias."""

    G: np.ndarray
    GR: np.ndarray
    prior: float


def _line_sums(tau: np.ndarray, e: np.ndarray, weight: np.ndarray, accepted: np.ndarray):
    """Inclusive running sums (w, w t, w t t, w e, w t e, n) of the weighted line ``e = h0 - b tau``
    over the accepted samples, and each sample's own share of them."""
    w = np.where(accepted, weight, 0.0)
    tt, ee = np.where(accepted, tau, 0.0), np.where(accepted, e, 0.0)
    own = (w, w * tt, w * tt * tt, w * ee, w * tt * ee, accepted.astype(float))
    return tuple(np.cumsum(x) for x in own), own


def _bias_solve(sums, G, GR, prior: float):
    """(h0, b, sigma of b) of the normal equations in (h0, b) with the heading sums, the standstill
    sums and the prior (``h0`` NaN without a heading)."""
    s_w, s_wt, s_wtt, s_we, s_wte = sums[:5]
    has = s_w > 0
    sw = np.where(has, s_w, 1.0)
    info = s_wtt + G + prior - np.where(has, s_wt**2 / sw, 0.0)
    b = (GR - s_wte + np.where(has, s_wt * s_we / sw, 0.0)) / info
    return np.where(has, (s_we + s_wt * b) / sw, np.nan), b, 1.0 / np.sqrt(info)


def _align_stretches(t, e, w, G, GR, prior: float, max_gap_s: float) -> np.ndarray:
    """Shift each stretch of ``e`` after a gap longer than ``max_gap_s`` by the multiple of 2 pi that
    puts its first sample nearest the running fit (headings before it, standstill and prior up to it)."""
    e = e.copy()
    starts = np.concatenate([[0], np.flatnonzero(np.diff(t) > max_gap_s) + 1, [t.size]])
    tau = t - t[0]
    for lo, hi in zip(starts[1:-1], starts[2:], strict=True):
        ww, tt, ee = w[:lo], tau[:lo], e[:lo]
        sums = (ww.sum(), (ww * tt).sum(), (ww * tt * tt).sum(), (ww * ee).sum(), (ww * tt * ee).sum())
        h0, b, _ = _bias_solve(sums, G[lo], GR[lo], prior)
        e[lo:hi] -= 2.0 * np.pi * np.round((e[lo] - (h0 - b * tau[lo])) / (2.0 * np.pi))
    return e


def fit_gyro_bias(
    t_s,
    yaw_rate_radps,
    ref_t_s,
    ref_heading_rad,
    *,
    ref_speed_mps,
    wheel_speed_mps=None,
    config: GyroBiasConfig | None = None,
) -> GyroBiasFit:
    """Fit the gyro yaw-rate bias to a reference (Doppler) heading over a growing history.

    Parameters
    ----------
    t_s : (N,) CAN times, s, strictly increasing.
    yaw_rate_radps : (N,) measured yaw rate about up, counter-clockwise, rad/s.
    ref_t_s : (R,) reference times on the same time base, s, strictly increasing.
    ref_heading_rad : (R,) reference heading in ENU (from east, counter-clockwise), rad, any wrapping;
        NaN where there is none.
    ref_speed_mps : (R,) reference speed, m/s: gates and weights the headings.
    wheel_speed_mps : (N,) wheel speed at the CAN times, m/s, for the standstill samples (None: no
        standstill information).
    config : screening thresholds, weights and priors.

    Returns
    -------
    GyroBiasFit; raises DataError when the bias stays less certain than ``max_sigma_radps``.
    """
    cfg = config or GyroBiasConfig()
    t, rate = as_series("yaw rate", t_s, yaw_rate_radps)
    rt, ref = as_series("reference heading", ref_t_s, ref_heading_rad)
    speed = np.asarray(ref_speed_mps, dtype=float)
    if speed.shape != rt.shape:
        raise DataError(f"reference speed has shape {speed.shape}, expected {rt.shape}")
    still = np.zeros(t.size, dtype=bool)
    if wheel_speed_mps is not None:
        wheel = np.asarray(wheel_speed_mps, dtype=float)
        if wheel.shape != t.shape:
            raise DataError(f"wheel speed has shape {wheel.shape}, expected {t.shape}")
        still = standstill_mask(t, wheel, cfg.standstill_min_s)
    # standstill sums of the CAN samples up to each reference time
    w_g = 1.0 / cfg.gyro_sigma_radps**2
    upto = np.searchsorted(t, rt, side="right") - 1
    cum_g, cum_gr = (np.concatenate([[0.0], np.cumsum(np.where(still, x, 0.0))]) for x in (w_g, w_g * rate))
    info = _Information(cum_g[upto + 1], cum_gr[upto + 1], 1.0 / cfg.bias_prior_sigma_radps**2)

    d = wrap_angle(ref - gyro_heading_at(t, rate, rt))
    cand = np.isfinite(d) & np.isfinite(speed) & (speed >= cfg.min_speed_mps)
    d[cand] = np.unwrap(d[cand])
    masks = screen_candidates(
        rt, d, speed, cfg.min_speed_mps, cfg.window_s, cfg.min_window_samples, cfg.max_variation_rad
    )
    weight = np.where(np.isfinite(speed), speed / cfg.heading_sigma_mps, 0.0) ** 2
    tau = rt - rt[0]

    def aligned(accepted: np.ndarray) -> np.ndarray:
        e = np.zeros_like(d)
        if accepted.any():
            a = accepted
            e[a] = _align_stretches(rt[a], d[a], weight[a], info.G[a], info.GR[a], info.prior, cfg.window_s)
        return e

    def innovation(accepted: np.ndarray) -> np.ndarray:
        sums, own = _line_sums(tau, aligned(accepted), weight, accepted)
        before = tuple(s - o for s, o in zip(sums, own, strict=True))
        h0, b, sigma = _bias_solve(before, info.G, info.GR, info.prior)
        enough = (before[-1] >= cfg.innovation_min_samples) & (sigma <= cfg.max_sigma_radps)
        return np.where(enough, wrap_angle(d - (h0 - b * tau)), np.nan)

    scr = gate_innovations(masks, innovation, cfg.max_innovation_rad, cfg.innovation_passes)
    acc = scr.accepted
    e = aligned(acc)
    sums, _ = _line_sums(tau, e, weight, acc)
    h0, b, sigma = _bias_solve(sums, info.G, info.GR, info.prior)
    if not sigma[-1] <= cfg.max_sigma_radps:
        raise scr.no_reference(
            f"gyro-bias fit: the bias stays uncertain ({np.degrees(sigma[-1]):.3f} deg/s > "
            f"{np.degrees(cfg.max_sigma_radps):.3f}) with {int(still.sum())} standstill samples",
            cfg.min_speed_mps,
        )
    known = sigma <= cfg.max_sigma_radps
    t_anchor = float(rt[acc][0]) if acc.any() else float("nan")
    res = (e - (h0[-1] - b[-1] * tau))[acc]
    h_anchor = h0[-1] - b[-1] * (t_anchor - rt[0])
    return GyroBiasFit(
        bias_radps=float(b[-1]),
        sigma_radps=float(sigma[-1]),
        heading0_rad=float(wrap_angle(h_anchor + gyro_heading_at(t, rate, [t_anchor])[0])),
        t_anchor_s=t_anchor,
        residual_rms_rad=float(np.sqrt(np.average(res**2, weights=weight[acc]))) if acc.any() else np.nan,
        screening=scr,
        n_standstill=int(still[: upto[-1] + 1].sum()),
        t_s=rt,
        bias_online=np.where(known, b, np.nan),
        sigma_online=np.where(known, sigma, np.nan),
        n_used_online=sums[-1].astype(int),
    )
