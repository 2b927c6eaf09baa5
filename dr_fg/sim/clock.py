"""Receiver clock truth: a TCXO-like bias, drift and drift-slope process.

The drift (s/s) starts at a random value of about 1e-7 (c x drift ~ 30 m/s) and changes with a slope that
itself walks randomly; a little white frequency noise is added to the drift. The bias is the integral of
the drift. A linear drift over a few seconds, as the heading estimator assumes, is then a close but not
exact model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ClockParams:
    """Receiver clock process (SI units: s, s/s, s/s^2).

    Attributes
    ----------
    initial_bias_range_s : (min, max) uniform initial clock bias.
    drift_magnitude_range : (min, max) magnitude of the initial drift, random sign.
    slope_sigma : standard deviation of the initial drift slope, s/s^2.
    slope_random_walk : random-walk intensity of the slope, s/s^2/sqrt(s).
    drift_white_noise : white frequency noise of the drift, s/s/sqrt(s) (a random walk of the drift).
    """

    initial_bias_range_s: tuple[float, float] = (-5e-4, 5e-4)
    drift_magnitude_range: tuple[float, float] = (0.5e-7, 1.5e-7)
    slope_sigma: float = 2e-11
    slope_random_walk: float = 2e-12
    drift_white_noise: float = 1e-11


@dataclass(frozen=True)
class ClockTruth:
    """Receiver clock at the observation epochs.

    Attributes
    ----------
    bias_s : (E,) receiver clock bias (receiver clock minus GPS time), s.
    drift : (E,) its rate, s/s.
    slope : (E,) the drift's rate, s/s^2.
    """

    bias_s: np.ndarray
    drift: np.ndarray
    slope: np.ndarray


def simulate_clock(t_s: np.ndarray, params: ClockParams, rng: np.random.Generator) -> ClockTruth:
    """Integrate the clock process over the epoch times ``t_s`` (s, increasing).

    The slope and the drift are random walks (exact discrete steps between epochs); the bias integrates
    the drift with the slope's quadratic term.

    Parameters
    ----------
    t_s
        (E,) epoch times, s.
    params
        Process parameters.
    rng
        Random generator.

    Returns
    -------
    ClockTruth
    """
    t = np.asarray(t_s, dtype=float)
    dt = np.diff(t)
    slope0 = rng.normal(0.0, params.slope_sigma)
    drift0 = rng.choice([-1.0, 1.0]) * rng.uniform(*params.drift_magnitude_range)
    bias0 = rng.uniform(*params.initial_bias_range_s)
    slope = slope0 + np.concatenate(
        [[0.0], np.cumsum(params.slope_random_walk * np.sqrt(dt) * rng.standard_normal(dt.size))]
    )
    drift_step = slope[:-1] * dt + params.drift_white_noise * np.sqrt(dt) * rng.standard_normal(dt.size)
    drift = drift0 + np.concatenate([[0.0], np.cumsum(drift_step)])
    bias = bias0 + np.concatenate([[0.0], np.cumsum(0.5 * (drift[1:] + drift[:-1]) * dt)])
    return ClockTruth(bias_s=bias, drift=drift, slope=slope)
