"""A Kalman filter for the gyro-bias fit's model with a bias that walks (``[gyro_bias] bias_walk_radps``).

The model of :mod:`dr_fg.staged.gyro_bias`, ``e = ref - H = h0 - b (t - t_0) + k C(t)``, holds the
bias constant over the whole history, so the least squares gives its mean. A real bias wanders: on a
simulated 35-minute drive it walks by 0.12 deg/s, the growing-history fit sits up to 0.09 deg/s off it,
and a minute of canyon without a usable heading turns the dead reckoning by 6 deg. Here the bias is a
random walk, and the state is the heading offset ``phi = e - k C``, the bias ``b`` and (when estimated)
the scale correction ``k``:

- ``d phi / dt = -b + n_g`` with ``n_g`` the gyro's white noise integrated (its density ``arw`` in
  rad/sqrt(s)), ``d b / dt = w`` with ``w`` of density ``walk`` in rad/s/sqrt(s), ``k`` constant;
- a reference heading measures ``phi + k C`` with its weight (1 / sigma^2);
- the standstill samples since the previous reference time measure ``b`` (their information and
  information-weighted rate sum).

With ``walk`` and ``arw`` at zero this is the growing-history least squares itself, solved recursively
(the filtered estimate at a reference time is the fit of everything up to it), which the tests check.
A reference is gated once the fit is well determined (enough references, the bias sigma small), like
the least squares' innovation test, but against the filter's prediction: ``|innovation| <= sqrt(gate^2
+ 9 var(prediction))``. The gate so widens while the state is less known (after a gap), and a bias
that has walked away is not locked out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dr_fg.errors import DataError
from dr_fg.staged.screening import as_series


@dataclass(frozen=True)
class WalkFilter:
    """Per reference time (R,): the filtered state after that time's measurements, its 1-sigmas, and
    which references entered (``accepted``) and with what residual (filtered, rad; NaN if not)."""

    phi_rad: np.ndarray
    bias_radps: np.ndarray
    bias_sigma_radps: np.ndarray
    scale_correction: np.ndarray
    scale_correction_sigma: np.ndarray
    accepted: np.ndarray
    residual_rad: np.ndarray


def filter_bias_walk(
    t_s,
    e_rad,
    weight,
    turned_rad,
    candidates,
    still_info,
    still_info_rate,
    *,
    walk_radps: float,
    arw_rad: float,
    bias_prior_info: float,
    scale_prior_info: float,
    gate_rad: float,
    gate_min_samples: int,
    gate_max_sigma_radps: float,
) -> WalkFilter:
    """Run the filter of the module text over the reference times.

    Parameters
    ----------
    t_s : (R,) reference times, s, increasing.
    e_rad : (R,) reference heading less the integrated raw yaw rate, rad (any 2 pi branch; used where
        ``candidates``).
    weight : (R,) information of each reference heading, 1/rad^2.
    turned_rad : (R,) the scale correction's column ``C``, rad (zeros when it is not estimated).
    candidates : (R,) bool, the references that passed the screening before the innovation test.
    still_info, still_info_rate : (R,) standstill information (1/(rad/s)^2) of the samples since the
        previous reference time, and its product with their mean rate.
    walk_radps : bias random-walk density, rad/s/sqrt(s); ``arw_rad``: the gyro's angle random walk,
        rad/sqrt(s).
    bias_prior_info, scale_prior_info : prior information of ``b`` (zero mean) and of ``k`` (0: ``k``
        is not estimated and stays 0).
    gate_rad, gate_min_samples, gate_max_sigma_radps : the innovation gate, applied once this many
        references have entered and the bias sigma is at most ``gate_max_sigma_radps``.
    """
    series = [np.asarray(a) for a in (e_rad, weight, turned_rad, candidates, still_info, still_info_rate)]
    if any(a.shape != np.shape(t_s) for a in series):
        raise DataError(f"bias-walk filter: every series must have the shape of the times {np.shape(t_s)}")
    t, _ = as_series("bias-walk filter", t_s, series[0])
    cand = series[3].astype(bool)
    bad = cand & ~(
        np.isfinite(series[0]) & np.isfinite(series[1]) & (series[1] > 0.0) & np.isfinite(series[2])
    )
    if bad.any():
        raise DataError(
            "bias-walk filter: a candidate reference needs a finite heading and turned angle, a weight > 0",
            epoch=int(np.argmax(bad)),
        )
    if not (np.all(series[4] >= 0.0) and np.all(np.isfinite(series[5]))):
        raise DataError("bias-walk filter: standstill information must be non-negative and finite")
    if not (walk_radps >= 0.0 and arw_rad >= 0.0 and bias_prior_info > 0.0 and scale_prior_info >= 0.0):
        raise DataError(
            f"bias-walk filter: walk {walk_radps!r} and angle random walk {arw_rad!r} must be >= 0, the "
            f"bias prior information {bias_prior_info!r} > 0 and the scale's {scale_prior_info!r} >= 0"
        )
    n = 3 if scale_prior_info > 0.0 else 2
    x = np.zeros(n)
    P = np.zeros((n, n))  # the heading offset's row stays 0 until its first reference: it is unknown
    P[1, 1] = 1.0 / bias_prior_info
    if n == 3:
        P[2, 2] = 1.0 / scale_prior_info
    out = {k: np.full(t.size, np.nan) for k in ("phi", "b", "sb", "k", "sk", "res")}
    accepted = np.zeros(t.size, dtype=bool)
    n_used = 0
    for i in range(t.size):
        dt = t[i] - t[i - 1] if i else 0.0
        if dt > 0.0:
            F, Q = transition(dt, walk_radps, arw_rad, n)
            x = F @ x
            P = F @ P @ F.T + Q
            if n_used == 0:
                P[0, :] = P[:, 0] = 0.0
        if still_info[i] > 0.0:  # standstill: b measured with information G, mean rate GR / G
            s = P[1, 1] + 1.0 / still_info[i]
            gain = P[:, 1] / s
            x += gain * (still_info_rate[i] / still_info[i] - x[1])
            P -= np.outer(gain, P[1, :])
        if cand[i]:
            h = np.zeros(n)
            h[0] = 1.0
            if n == 3:
                h[2] = turned_rad[i]
            predicted = h @ x
            e = e_rad[i] - 2.0 * np.pi * np.round((e_rad[i] - predicted) / (2.0 * np.pi))
            var = h @ P @ h
            gated = n_used >= gate_min_samples and np.sqrt(P[1, 1]) <= gate_max_sigma_radps
            if n_used == 0:  # the first reference fixes the offset: phi = e - k C, less its noise
                x[0] = e - (x[2] * turned_rad[i] if n == 3 else 0.0)
                P[0, :] = P[:, 0] = -turned_rad[i] * P[2, :] if n == 3 else 0.0
                P[0, 0] = 1.0 / weight[i] + (turned_rad[i] ** 2 * P[2, 2] if n == 3 else 0.0)
                accepted[i], n_used = True, 1
                out["res"][i] = 0.0
            elif not gated or abs(e - predicted) <= np.sqrt(gate_rad**2 + 9.0 * var):
                ph = P @ h
                gain = ph / (var + 1.0 / weight[i])
                x += gain * (e - predicted)
                P -= np.outer(gain, ph)
                accepted[i], n_used = True, n_used + 1
                out["res"][i] = e - h @ x
        P = 0.5 * (P + P.T)
        out["phi"][i], out["b"][i], out["sb"][i] = x[0], x[1], np.sqrt(P[1, 1])
        out["k"][i], out["sk"][i] = (x[2], np.sqrt(P[2, 2])) if n == 3 else (0.0, 0.0)
    return WalkFilter(out["phi"], out["b"], out["sb"], out["k"], out["sk"], accepted, out["res"])


def transition(dt: float, walk_radps: float, arw_rad: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(F, Q) (n, n) over ``dt`` seconds of ``d phi/dt = -b + n_g``, ``d b/dt = w`` (``k`` constant):
    ``Q`` integrates the white noises of densities ``arw_rad`` (rad/sqrt(s)) and ``walk_radps``
    (rad/s/sqrt(s)) through the dynamics exactly."""
    F = np.eye(n)
    F[0, 1] = -dt
    q_b, q_phi = walk_radps**2, arw_rad**2
    Q = np.zeros((n, n))
    Q[0, 0] = q_b * dt**3 / 3.0 + q_phi * dt
    Q[0, 1] = Q[1, 0] = -q_b * dt**2 / 2.0
    Q[1, 1] = q_b * dt
    return F, Q
