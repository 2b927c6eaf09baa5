"""Online gyro yaw-rate bias (paper 3.4) and scale correction: the gyro heading fitted to the Doppler heading.

Model, ``true rate = (1 + k) (measured rate - b)``: a reference heading at time ``t`` is
``h0 + H(t) - b (t - t_0) + k C(t)`` to first order in ``k``, with ``H`` the trapezoid integral of the
measured yaw rate, ``t_0`` the first reference time and ``C`` the angle turned by the bias-corrected
rate. The difference ``e = ref - H = h0 - b (t - t_0) + k C(t)`` is linear in the three unknowns: the
bias is the slope in time and the scale correction ``k`` the slope in turned angle. ``C`` integrates the
rate less the online bias of a first, bias-only pass (causal too): the raw integral would carry the
bias's drift, collinear with time. The paper fits the bias alone, and so does the default
(``scale_prior_sigma = 0``); a yaw-rate sensor's scale error of 1-2 % turns every 90 deg corner into a
heading error of 1-2 deg that no bias explains, and a prior sigma on ``k`` (e.g. 0.02) estimates it.
A Doppler heading's noise is ``heading_sigma_mps / speed`` (a lateral velocity error over the speed),
which weights it.

Three more sources of information enter the same least squares:

- *standstill*: while the wheel speed has read exactly zero for ``standstill_min_s`` the car does not
  turn, so every yaw-rate sample measures the bias itself (sigma ``gyro_sigma_radps``). Stops at lights
  give the bias in seconds even in a street canyon, where Doppler headings are rare and far apart. The
  calibrated rate is also held at zero there (``hold_at_standstill``, :func:`standstill_hold`), so a
  stop never turns the dead-reckoned heading by what is left of the bias;
- a zero-mean prior of sigma ``bias_prior_sigma_radps`` (a MEMS gyro's bias range), which keeps the
  slope sane while the headings span too short a time to fix it;
- a zero-mean prior of sigma ``scale_prior_sigma`` on ``k`` (when estimated), which holds it near 0
  until the car has turned (on a straight ``H`` barely changes and ``k`` is not observed).

The estimate at a reference time uses the accepted headings up to it and the standstill samples up to
it (causal), all alike or, with ``memory_s``, fading with their age (:func:`fading_cumsum`); with
``bias_walk_radps`` the bias is a random walk instead, and a Kalman filter (:mod:`dr_fg.staged.bias_walk`)
takes the place of the least squares. The
online bias is reported once its a-priori 1-sigma is at most ``max_sigma_radps``: from the bias-only
pass until the three-unknown fit reaches that (in a steady turn a bias and a scale error
look alike). The scale correction is reported once, in addition, its own 1-sigma is at most
``max_scale_sigma``. References are screened by :mod:`dr_fg.staged.screening`; ``window_s`` is also
the largest gap across which ``e`` is unwrapped sample to sample, and after a longer gap the next
stretch is put on the 2 pi branch nearest the running fit.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from pydantic import Field, model_validator

from dr_fg.errors import DataError
from dr_fg.frames import wrap_angle
from dr_fg.staged.bias_walk import filter_bias_walk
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
    # The calibrated rate is held at 0 over the standstill samples. On the simulated 19-minute Nagoya
    # drive (377 s of its 1140 standing, the bias up to 0.074 deg/s off its fit) imu+gps-tc 0.522 -> 0.416
    # m per 100 m, heading RMS 1.00 -> 0.58 deg; the 500 m seeds move by 0.001 at most (README).
    hold_at_standstill: bool = True
    # A wheel-speed sensor reads zero below a few tenths of a m/s, so a car that creeps off while
    # steering turns with its wheels at zero: samples whose calibrated rate is beyond this are not held.
    hold_max_rate_radps: float = Field(float(np.radians(0.3)), gt=0.0)
    bias_prior_sigma_radps: float = Field(float(np.radians(1.0)), gt=0.0)
    max_sigma_radps: float = Field(float(np.radians(0.02)), gt=0.0)
    # 0: the paper's bias-only fit. With 0.02 on the simulated demo drive with its yaw rate 1 % / 2 %
    # off in scale, imu+gps-tc 0.094 -> 0.064 / 0.432 -> 0.064 m per 100 m; on seeds 0-9 with an exact
    # gyro 0.162 -> 0.155 mean (with [tc] reliability_gyro_scale_error = 0); on the real smartLoc
    # Berlin drive k = -0.2 % and its dead reckoning 1.56 -> 1.72 m per 100 m (README).
    scale_prior_sigma: float = Field(0.0, ge=0.0)
    max_scale_sigma: float = Field(0.003, gt=0.0)
    # None: the paper's growing history, every reference weighing alike. A memory (s) fades older ones
    # as exp(-age / memory_s), so a bias drifting over a long drive is followed, where the growing
    # history lags it and its innovation gate then turns the later headings away. 120 s: the simulated
    # 19-minute Nagoya drive 0.414 -> 0.355 m per 100 m (bias error RMS 0.030 -> 0.018 deg/s); the ten
    # 500 m seeds unchanged in the mean; the real smartLoc Berlin drive (283 s) 1.533 -> 1.572 (README).
    memory_s: float | None = Field(None, gt=0.0)
    # None: the paper's constant bias. A density (rad/s/sqrt(s)) makes the bias a random walk, fitted
    # by a Kalman filter (dr_fg.staged.bias_walk) that also takes the gyro's own angle random walk
    # (gyro_sigma_radps over the CAN spacing). 1.75e-5 (0.001 deg/s/sqrt(s)): imu+gps-tc on a simulated
    # 35-minute drive 0.534 -> 0.252 m per 100 m, Nagoya 0.414 -> 0.337, the ten 500 m seeds unchanged
    # in the mean; the real smartLoc Berlin drive dead-reckoned 1.533 -> 1.451; ten times that density,
    # 0.379 and 0.938 on the first two (README).
    bias_walk_radps: float | None = Field(None, gt=0.0)

    @model_validator(mode="after")
    def _one_way_to_forget(self):
        if self.memory_s is not None and self.bias_walk_radps is not None:
            raise ValueError("memory_s and bias_walk_radps both forget old references: set one of them")
        return self


@dataclass(frozen=True)
class GyroBiasFit(ScreenedFit):
    """Gyro yaw-rate bias, rad/s, and scale correction (dimensionless), least squares or filtered:
    ``true rate = (1 + scale_correction) * (measured rate - bias)``.

    ``sigma_radps`` and ``scale_correction_sigma`` are their a-priori 1-sigmas (the scale correction is
    0 with sigma 0 when it is not estimated, 0 with sigma NaN and never online when the drive never
    separates it from the bias). ``heading0_rad`` is the fitted heading at ``t_anchor_s`` (the first
    accepted reference time; both NaN when only standstill samples fixed the bias), so the calibrated
    heading is ``heading0_rad`` plus the integral of the calibrated rate from ``t_anchor_s`` (with a
    walking bias, ``heading0_rad`` is the filter's heading there, from that first reference). The online
    arrays are at the reference times ``t_s`` (NaN while not yet known, see the module text; a walking
    bias stays known from the first time its sigma reaches ``max_sigma_radps``, though its sigma grows
    again in a gap); ``n_standstill`` counts the standstill samples used.
    """

    bias_radps: float
    sigma_radps: float
    scale_correction: float
    scale_correction_sigma: float
    heading0_rad: float
    t_anchor_s: float
    residual_rms_rad: float
    screening: Screening
    n_standstill: int
    t_s: np.ndarray
    bias_online: np.ndarray
    sigma_online: np.ndarray
    scale_correction_online: np.ndarray
    n_used_online: np.ndarray

    def bias_at(self, t_s, default: float = 0.0) -> np.ndarray:
        """The online bias in force at times ``t_s``, ``default`` before it is known."""
        return online_at(self.t_s, self.bias_online, t_s, default)

    def scale_correction_at(self, t_s, default: float = 0.0) -> np.ndarray:
        """The online scale correction in force at times ``t_s``, ``default`` before it is known."""
        return online_at(self.t_s, self.scale_correction_online, t_s, default)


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


def standstill_hold(t_s, wheel_speed_mps, rate_radps, config: GyroBiasConfig, gaps_s=None) -> np.ndarray:
    """(N,) bool: where the calibrated yaw rate is held at zero (``config.hold_at_standstill``).

    The :func:`standstill_mask` samples whose calibrated rate ``rate_radps`` (rad/s) is within
    ``config.hold_max_rate_radps`` (beyond it the car is turning, the wheels below their sensor's
    threshold), less the ends of the (K, 2) gaps ``gaps_s`` (s): a stop on both sides of a gap says
    nothing of the time between, so the step across it still turns.
    """
    t = np.asarray(t_s, dtype=float)
    if not config.hold_at_standstill:
        return np.zeros(t.size, dtype=bool)
    still = standstill_mask(t, wheel_speed_mps, config.standstill_min_s)
    still &= np.abs(np.asarray(rate_radps, dtype=float)) <= config.hold_max_rate_radps
    if gaps_s is not None:
        still[np.searchsorted(t, np.asarray(gaps_s, dtype=float).ravel())] = False
    return still


@dataclass(frozen=True)
class _Information:
    """Fixed parts of the normal equations at each reference time: the standstill sums (information
    ``G`` and ``G * mean rate``) of the samples up to it, and the prior information of the bias and of
    the scale correction (0: not estimated)."""

    G: np.ndarray
    GR: np.ndarray
    prior: float
    scale_prior: float

    @property
    def n_unknowns(self) -> int:
        """(h0, b) without the scale correction, (h0, b, k) with it."""
        return 3 if self.scale_prior > 0.0 else 2


def fading_cumsum(a: np.ndarray, t_s: np.ndarray, memory_s: float | None) -> np.ndarray:
    """Inclusive running sums along axis 0 of ``a`` (N, ...) whose terms fade as ``exp(-(t_n - t_i) /
    memory_s)`` (None, an infinite memory: the plain cumulative sum). Computed in blocks of at most 50
    memories, each rescaled from its own start, so the weights never overflow."""
    if memory_s is None:
        return np.cumsum(a, axis=0)
    t = np.asarray(t_s, dtype=float)
    out = np.empty(a.shape, dtype=float)
    shape = (-1,) + (1,) * (a.ndim - 1)
    carry, t_carry, lo = np.zeros(a.shape[1:]), t[0], 0
    while lo < t.size:
        hi = int(np.searchsorted(t, t[lo] + 50.0 * memory_s, side="right"))
        rel = (t[lo:hi] - t[lo]) / memory_s
        inside = np.cumsum(a[lo:hi] * np.exp(rel).reshape(shape), axis=0) * np.exp(-rel).reshape(shape)
        out[lo:hi] = inside + carry * np.exp(-(t[lo:hi] - t_carry) / memory_s).reshape(shape)
        carry, t_carry, lo = out[hi - 1], t[hi - 1], hi
    return out


def _normal_sums(x: np.ndarray, e: np.ndarray, weight: np.ndarray, accepted: np.ndarray, t_s, memory_s):
    """Inclusive running sums (w x x^T, w x e, n) of the weighted model ``e = x . (h0, b, k)`` over the
    accepted samples (the first two fading with ``memory_s``, :func:`fading_cumsum`; the count not), and
    each sample's own share of them."""
    w = np.where(accepted, weight, 0.0)
    xe = np.where(accepted[:, None], x * np.where(accepted, e, 0.0)[:, None], 0.0)
    own = (w[:, None, None] * x[:, :, None] * x[:, None, :], w[:, None] * xe, accepted.astype(float))
    return (
        fading_cumsum(own[0], t_s, memory_s),
        fading_cumsum(own[1], t_s, memory_s),
        np.cumsum(own[2]),
    ), own


def _solve(sums, G, GR, info: _Information):
    """(h0, b, k, sigma of b, sigma of k) of the normal equations with the heading sums, the
    standstill sums and the priors (``h0`` NaN without a heading; ``k`` and its sigma 0 when the scale
    correction is not estimated)."""
    S, r = sums[0].copy(), sums[1].copy()
    S[..., 1, 1] += G + info.prior
    r[..., 1] += GR
    S[..., 2, 2] += info.scale_prior
    has = S[..., 0, 0] > 0
    S[..., 0, 0] = np.where(has, S[..., 0, 0], 1.0)  # no heading yet: h0 is free, fix it at 0
    m = info.n_unknowns
    cov = np.linalg.inv(S[..., :m, :m])
    x = np.einsum("...ij,...j->...i", cov, r[..., :m])
    zero = np.zeros(x.shape[:-1])
    k, sigma_k = (x[..., 2], np.sqrt(cov[..., 2, 2])) if m == 3 else (zero, zero)
    return np.where(has, x[..., 0], np.nan), x[..., 1], k, np.sqrt(cov[..., 1, 1]), sigma_k


def _align_stretches(t, e, w, x, G, GR, info: _Information, max_gap_s: float) -> np.ndarray:
    """Shift each stretch of ``e`` after a gap longer than ``max_gap_s`` by the multiple of 2 pi that
    puts its first sample nearest the running fit (headings before it, standstill and prior up to it)."""
    e = e.copy()
    starts = np.concatenate([[0], np.flatnonzero(np.diff(t) > max_gap_s) + 1, [t.size]])
    for lo, hi in zip(starts[1:-1], starts[2:], strict=True):
        ww, xx = w[:lo], x[:lo]
        sums = (np.einsum("n,ni,nj->ij", ww, xx, xx), np.einsum("n,ni,n->i", ww, xx, e[:lo]))
        h0, b, k, _, _ = _solve(sums, G[lo], GR[lo], info)
        e[lo:hi] -= 2.0 * np.pi * np.round((e[lo] - x[lo] @ np.array([h0, b, k])) / (2.0 * np.pi))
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
    """Fit the gyro yaw-rate bias and scale correction to a reference (Doppler) heading over a growing
    history.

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
    if cfg.scale_prior_sigma == 0.0:
        return _fit(t, rate, rt, ref, speed, still, cfg, None)
    # The scale correction multiplies the bias-corrected rate, so its column is the angle turned by the
    # rate less the bias-only fit's online bias (the raw angle would carry the bias's drift, which is
    # collinear with the time column when the bias is large).
    first = _fit(t, rate, rt, ref, speed, still, cfg, None)
    known = np.flatnonzero(np.isfinite(first.bias_online))
    bias = first.bias_at(t, float(first.bias_online[known[0]]))
    try:
        second = _fit(t, rate, rt, ref, speed, still, cfg, gyro_heading_at(t, rate, rt, bias_radps=bias))
    except DataError:  # the bias and the scale never separate: the drive turns too little or too steadily
        never = np.full(rt.size, np.nan)
        return replace(first, scale_correction_sigma=float("nan"), scale_correction_online=never)
    # Until they separate (a steady turn is both a bias and a scale error), the bias-only pass applies.
    early = ~np.isfinite(second.bias_online)
    return replace(
        second,
        bias_online=np.where(early, first.bias_online, second.bias_online),
        sigma_online=np.where(early, first.sigma_online, second.sigma_online),
    )


@dataclass(frozen=True)
class _Problem:
    """What both estimators of a pass take: the standstill and prior information, the references less
    the integrated raw rate ``d`` (unwrapped over the candidates), the screening masks, the weights, the
    design rows ``(1, -tau, turned)`` and the last CAN sample up to each reference time."""

    info: _Information
    H: np.ndarray
    d: np.ndarray
    masks: tuple[np.ndarray, np.ndarray, np.ndarray]
    weight: np.ndarray
    tau: np.ndarray
    x: np.ndarray
    upto: np.ndarray


def _problem(t, rate, rt, ref, speed, still, cfg: GyroBiasConfig, turned) -> _Problem:
    # standstill sums of the CAN samples up to each reference time
    w_g = 1.0 / cfg.gyro_sigma_radps**2
    upto = np.searchsorted(t, rt, side="right") - 1
    m = cfg.memory_s
    cum_g, cum_gr = (fading_cumsum(np.where(still, x, 0.0), t, m) for x in (np.full(t.size, w_g), w_g * rate))
    at = np.clip(upto, 0, None)
    fade = np.where(upto >= 0, 1.0 if m is None else np.exp(-(rt - t[at]) / m), 0.0)
    info = _Information(
        cum_g[at] * fade,
        cum_gr[at] * fade,
        1.0 / cfg.bias_prior_sigma_radps**2,
        0.0 if turned is None else 1.0 / cfg.scale_prior_sigma**2,
    )

    H = gyro_heading_at(t, rate, rt)
    d = wrap_angle(ref - H)
    cand = np.isfinite(d) & np.isfinite(speed) & (speed >= cfg.min_speed_mps)
    d[cand] = np.unwrap(d[cand])
    masks = screen_candidates(
        rt, d, speed, cfg.min_speed_mps, cfg.window_s, cfg.min_window_samples, cfg.max_variation_rad
    )
    weight = np.where(np.isfinite(speed), speed / cfg.heading_sigma_mps, 0.0) ** 2
    tau = rt - rt[0]
    # e = ref - H = h0 - b tau + k turned: the design row of each reference (turned is 0 where it is
    # not defined, outside the CAN span, where no reference is a candidate)
    col = np.zeros_like(tau) if turned is None else np.nan_to_num(turned)
    x = np.stack([np.ones_like(tau), -tau, col], axis=1)
    return _Problem(info, H, d, masks, weight, tau, x, upto)


def _uncertain(sigma: np.ndarray, scr: Screening, still: np.ndarray, cfg: GyroBiasConfig) -> DataError:
    return scr.no_reference(
        f"gyro-bias fit: the bias stays uncertain ({np.degrees(np.nanmin(sigma)):.3f} deg/s > "
        f"{np.degrees(cfg.max_sigma_radps):.3f}) with {int(still.sum())} standstill samples",
        cfg.min_speed_mps,
    )


def _fit(t, rate, rt, ref, speed, still, cfg: GyroBiasConfig, turned) -> GyroBiasFit:
    """One pass of :func:`fit_gyro_bias` on checked series; ``turned`` (R,) is the scale correction's
    column (the bias-corrected turned angle at the reference times, rad), or None. The least squares,
    or with ``bias_walk_radps`` the filter of :mod:`dr_fg.staged.bias_walk`."""
    prob = _problem(t, rate, rt, ref, speed, still, cfg, turned)
    if cfg.bias_walk_radps is not None:
        return _walk_fit(t, rt, still, prob, cfg)
    info, d, weight, tau, x = prob.info, prob.d, prob.weight, prob.tau, prob.x
    col = x[:, 2]

    def aligned(accepted: np.ndarray) -> np.ndarray:
        e = np.zeros_like(d)
        if accepted.any():
            a = accepted
            e[a] = _align_stretches(rt[a], d[a], weight[a], x[a], info.G[a], info.GR[a], info, cfg.window_s)
        return e

    def innovation(accepted: np.ndarray) -> np.ndarray:
        sums, own = _normal_sums(x, aligned(accepted), weight, accepted, rt, cfg.memory_s)
        before = tuple(s - o for s, o in zip(sums, own, strict=True))
        h0, b, k, sigma, _ = _solve(before, info.G, info.GR, info)
        enough = (before[-1] >= cfg.innovation_min_samples) & (sigma <= cfg.max_sigma_radps)
        return np.where(enough, wrap_angle(d - (h0 - b * tau + k * x[:, 2])), np.nan)

    scr = gate_innovations(prob.masks, innovation, cfg.max_innovation_rad, cfg.innovation_passes)
    acc = scr.accepted
    e = aligned(acc)
    sums, _ = _normal_sums(x, e, weight, acc, rt, cfg.memory_s)
    h0, b, k, sigma, sigma_k = _solve(sums, info.G, info.GR, info)
    if not sigma[-1] <= cfg.max_sigma_radps:
        raise _uncertain(sigma[-1:], scr, still, cfg)
    t_anchor = float(rt[acc][0]) if acc.any() else float("nan")
    h_anchor = h0[-1] - b[-1] * (t_anchor - rt[0]) + k[-1] * np.interp(t_anchor, rt, col)
    H_anchor = gyro_heading_at(t, rate, [t_anchor])[0]
    res = (e - x @ np.array([h0[-1], b[-1], k[-1]]))[acc]
    known = sigma <= cfg.max_sigma_radps
    return _result(rt, b, sigma, k, sigma_k, known, h_anchor + H_anchor, t_anchor, res, scr, still, prob, cfg)


def _walk_fit(t, rt, still, prob: _Problem, cfg: GyroBiasConfig) -> GyroBiasFit:
    """The pass with a walking bias: the filter over the references and the standstill information
    gained since each previous reference time (memory_s is None here, so the sums are plain)."""
    invalid, low, varies = prob.masks
    candidates = ~invalid & ~low & ~varies
    f = filter_bias_walk(
        rt,
        prob.d,
        prob.weight,
        prob.x[:, 2],
        candidates,
        np.diff(prob.info.G, prepend=0.0),
        np.diff(prob.info.GR, prepend=0.0),
        walk_radps=cfg.bias_walk_radps,
        arw_rad=cfg.gyro_sigma_radps * np.sqrt(np.median(np.diff(t))),  # white noise over the CAN spacing
        bias_prior_info=prob.info.prior,
        scale_prior_info=prob.info.scale_prior,
        gate_rad=cfg.max_innovation_rad,
        gate_min_samples=cfg.innovation_min_samples,
        gate_max_sigma_radps=cfg.max_sigma_radps,
    )
    scr = Screening(f.accepted, int(invalid.sum()), int(low.sum()), int(varies.sum()), candidates)
    # Once known, the filtered bias stays the best estimate even where its sigma grows again in a gap.
    known = np.logical_or.accumulate(f.bias_sigma_radps <= cfg.max_sigma_radps)
    if not known[-1]:
        raise _uncertain(f.bias_sigma_radps, scr, still, cfg)
    acc = f.accepted
    anchor = int(np.argmax(acc)) if acc.any() else None
    t_anchor = float(rt[anchor]) if anchor is not None else float("nan")
    h_anchor = (
        f.phi_rad[anchor] + f.scale_correction[anchor] * prob.x[anchor, 2] + prob.H[anchor]
        if anchor is not None
        else float("nan")
    )
    return _result(
        rt,
        f.bias_radps,
        f.bias_sigma_radps,
        f.scale_correction,
        f.scale_correction_sigma,
        known,
        h_anchor,
        t_anchor,
        f.residual_rad[acc],
        scr,
        still,
        prob,
        cfg,
    )


def _result(
    rt, b, sigma, k, sigma_k, known, heading_anchor, t_anchor, res, scr, still, prob, cfg
) -> GyroBiasFit:
    """The fit from its estimates at the reference times (R,), where the bias is reported (``known``)
    and the accepted references' residuals."""
    acc = scr.accepted
    rms = float(np.sqrt(np.average(res**2, weights=prob.weight[acc]))) if acc.any() else np.nan
    return GyroBiasFit(
        bias_radps=float(b[-1]),
        sigma_radps=float(sigma[-1]),
        scale_correction=float(k[-1]),
        scale_correction_sigma=float(sigma_k[-1]),
        heading0_rad=float(wrap_angle(heading_anchor)),
        t_anchor_s=t_anchor,
        residual_rms_rad=rms,
        screening=scr,
        n_standstill=int(still[: prob.upto[-1] + 1].sum()),
        t_s=rt,
        bias_online=np.where(known, b, np.nan),
        sigma_online=np.where(known, sigma, np.nan),
        scale_correction_online=np.where(known & (sigma_k <= cfg.max_scale_sigma), k, np.nan),
        n_used_online=np.cumsum(acc).astype(int),
    )
