"""Vehicle CAN: wheel speed and gyro yaw rate as a production car reports them.

Wheel speed carries a scale error (tyre radius, 1-4 % per drive), white noise and the CAN speed
resolution; it reads exactly zero at a standstill. The yaw-rate gyro carries a bias of 0.1-0.6 deg/s that
drifts as a slow random walk, white noise and the CAN resolution, and a scale-factor error when one is
asked for (none by default; automotive yaw-rate sensors are often ~1 % off).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dr_fg.io.containers import CanLog
from dr_fg.sim.motion import Motion

STANDSTILL_MPS = 0.01
"""Below this true speed the wheel pulses stop and the reported speed is exactly zero."""


@dataclass(frozen=True)
class CanParams:
    """CAN sensor errors.

    Attributes
    ----------
    period_s : CAN sample period, s.
    wheel_scale_error_range : (min, max) magnitude of the wheel-speed scale error (fraction), random sign.
    wheel_noise_mps : white noise of the wheel speed, m/s.
    wheel_quantum_kmh : CAN wheel-speed resolution, km/h.
    gyro_bias_range_degps : (min, max) magnitude of the initial gyro bias, deg/s, random sign.
    gyro_bias_walk_degps_per_sqrt_s : random-walk intensity of the bias, deg/s/sqrt(s).
    gyro_noise_degps : white noise of the gyro rate, deg/s.
    gyro_quantum_degps : CAN yaw-rate resolution, deg/s.
    gyro_scale_error : scale-factor error of the gyro (fraction): it reports (1 + e) times the true rate.
    latency_s : the CAN stamps run this late (bus and logger delay): the truth at t is stamped t + latency.
    """

    period_s: float = 0.012
    wheel_scale_error_range: tuple[float, float] = (0.01, 0.04)
    wheel_noise_mps: float = 0.02
    wheel_quantum_kmh: float = 0.01
    gyro_bias_range_degps: tuple[float, float] = (0.1, 0.6)
    gyro_bias_walk_degps_per_sqrt_s: float = 0.002
    gyro_noise_degps: float = 0.05
    gyro_quantum_degps: float = 0.01
    gyro_scale_error: float = 0.0
    latency_s: float = 0.0


@dataclass(frozen=True)
class CanTruth:
    """What the CAN stream hides.

    Attributes
    ----------
    wheel_scale : reported speed / true speed (1 + scale error).
    gyro_bias_radps : (N,) gyro bias at each CAN sample, rad/s.
    speed_mps : (N,) true forward speed, m/s.
    yaw_rate_radps : (N,) true angular rate about body z, rad/s.
    """

    wheel_scale: float
    gyro_bias_radps: np.ndarray
    speed_mps: np.ndarray
    yaw_rate_radps: np.ndarray


def can_times(duration_s: float, period_s: float) -> np.ndarray:
    """CAN sample times (s since the start) covering ``[0, duration_s]``."""
    return np.arange(int(np.floor(duration_s / period_s + 1e-9)) + 1) * period_s


def simulate_can(
    t0_gps_s: float, motion: Motion, params: CanParams, rng: np.random.Generator
) -> tuple[CanLog, CanTruth]:
    """Wheel speed and gyro yaw rate at the CAN period.

    Parameters
    ----------
    t0_gps_s
        GPS time of the start of the motion, s.
    motion
        Truth motion.
    params
        Sensor errors.
    rng
        Random generator.

    Returns
    -------
    (CanLog with GPS times, CanTruth)
    """
    t = can_times(motion.duration_s, params.period_s)
    truth = motion.interpolate(t)
    speed, rate = truth["speed_mps"], truth["gyro_z_radps"]
    scale = 1.0 + rng.choice([-1.0, 1.0]) * rng.uniform(*params.wheel_scale_error_range)
    quantum_mps = params.wheel_quantum_kmh / 3.6
    wheel = scale * speed + params.wheel_noise_mps * rng.standard_normal(t.size)
    wheel = np.where(np.abs(speed) < STANDSTILL_MPS, 0.0, np.round(wheel / quantum_mps) * quantum_mps)

    bias0 = rng.choice([-1.0, 1.0]) * rng.uniform(*params.gyro_bias_range_degps)
    walk = params.gyro_bias_walk_degps_per_sqrt_s * np.sqrt(params.period_s)
    bias_deg = bias0 + np.concatenate([[0.0], np.cumsum(walk * rng.standard_normal(t.size - 1))])
    gyro_deg = (1.0 + params.gyro_scale_error) * np.degrees(rate) + bias_deg
    gyro_deg = gyro_deg + params.gyro_noise_degps * rng.standard_normal(t.size)
    gyro_deg = np.round(gyro_deg / params.gyro_quantum_degps) * params.gyro_quantum_degps
    log = CanLog(
        t_s=t0_gps_s + params.latency_s + t, wheel_speed_mps=wheel, yaw_rate_radps=np.radians(gyro_deg)
    )
    return log, CanTruth(
        wheel_scale=float(scale), gyro_bias_radps=np.radians(bias_deg), speed_mps=speed, yaw_rate_radps=rate
    )
