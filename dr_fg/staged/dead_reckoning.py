"""Wheel + gyro dead reckoning in the horizontal plane of the local ENU frame, at the CAN rate.

The car's wheel speed ``v`` and gyro yaw rate ``w`` (counter-clockwise about up) are corrected as
``v_true = scale * v`` and ``w_true = w - bias`` and integrated by the trapezoid rule for the heading
and the midpoint heading for the position::

    yaw[k+1] = yaw[k] + (w[k] + w[k+1]) / 2 * dt
    p[k+1]   = p[k] + (v[k] + v[k+1]) / 2 * dt * (cos ym, sin ym),   ym = (yaw[k] + yaw[k+1]) / 2

Roll and pitch are zero; the up coordinate stays at the initial one.
"""

from __future__ import annotations

import numpy as np

from dr_fg.checks import as_float64, as_times
from dr_fg.errors import DataError
from dr_fg.trajectory import Trajectory


def _check_series(t_s, values: dict[str, np.ndarray]) -> np.ndarray:
    """The CAN times as float64 (:func:`~dr_fg.checks.as_times`); DataError unless every series has
    their shape and is finite."""
    t_s = as_times("CAN times", t_s, min_size=2)
    for name, v in values.items():
        if v.shape != t_s.shape:
            raise DataError(f"{name} has shape {v.shape}, expected {t_s.shape}")
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise DataError(f"{name} is not finite", epoch=int(bad[0]))
    return t_s


def integrate_yaw_rate(t_s, yaw_rate_radps) -> np.ndarray:
    """Heading change (N,) since ``t_s[0]``, radians, by the trapezoid rule over the samples.

    Parameters
    ----------
    t_s : (N,) strictly increasing sample times, s.
    yaw_rate_radps : (N,) yaw rate about ENU up (counter-clockwise), rad/s.
    """
    w = np.asarray(yaw_rate_radps, dtype=float)
    t = _check_series(t_s, {"yaw_rate_radps": w})
    return np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t))])


def calibrated_yaw_rate(
    yaw_rate_radps, bias_radps=0.0, gyro_scale_correction=0.0, *, standstill=None
) -> np.ndarray:
    """The true yaw rate ``(1 + gyro_scale_correction) * (yaw_rate_radps - bias_radps)``, rad/s (each a
    scalar or an array of one shape), and exactly 0 where ``standstill`` (bool, None: nowhere) says the
    car stands: a standing car does not turn, and what the gyro reads there is its bias less the
    estimate, which would turn the heading for as long as the car stands."""
    k = np.asarray(gyro_scale_correction, dtype=float)
    rate = (1.0 + k) * (np.asarray(yaw_rate_radps, dtype=float) - np.asarray(bias_radps, dtype=float))
    return rate if standstill is None else np.where(standstill, 0.0, rate)


def gyro_heading_at(
    t_s, yaw_rate_radps, t_query_s, *, bias_radps=0.0, gyro_scale_correction=0.0
) -> np.ndarray:
    """Gyro-integrated heading (M,) at ``t_query_s`` (M,), radians, zero at ``t_s[0]``.

    The rate is calibrated to ``(1 + gyro_scale_correction) * (yaw_rate_radps - bias_radps)`` (each
    scalar or (N,) at ``t_s``) before integration; the heading is linear between samples. Query times
    outside ``[t_s[0], t_s[-1]]`` give NaN.
    """
    heading = integrate_yaw_rate(t_s, calibrated_yaw_rate(yaw_rate_radps, bias_radps, gyro_scale_correction))
    t = np.asarray(t_s, dtype=float)  # exact: integrate_yaw_rate has refused a narrower float
    tq = as_float64("query times", t_query_s)
    out = np.interp(tq, t, heading)
    return np.where((tq >= t[0]) & (tq <= t[-1]), out, np.nan)


def dead_reckon(
    t_s,
    wheel_speed_mps,
    yaw_rate_radps,
    *,
    p0_enu_m,
    yaw0_rad: float,
    scale=1.0,
    bias_radps=0.0,
    gyro_scale_correction=0.0,
    standstill=None,
) -> Trajectory:
    """Integrate wheel speed and yaw rate from an initial pose at ``t_s[0]``.

    Parameters
    ----------
    t_s : (N,) CAN sample times, s, strictly increasing.
    wheel_speed_mps : (N,) forward speed as the car reports it, m/s.
    yaw_rate_radps : (N,) gyro yaw rate about up, counter-clockwise, rad/s, as the sensor reports it.
    p0_enu_m : (2,) or (3,) initial position in ENU, m (a missing up component is 0).
    yaw0_rad : initial yaw (body x from east, counter-clockwise), rad.
    scale : wheel-speed scale, scalar or (N,) at ``t_s``; the true speed is ``scale * wheel_speed_mps``.
    bias_radps, gyro_scale_correction : gyro bias (rad/s) and scale correction, scalars or (N,); the true
        rate is ``(1 + gyro_scale_correction) * (yaw_rate_radps - bias_radps)``.
    standstill : (N,) bool where the car stands (the heading is held there), or None.

    Returns
    -------
    Trajectory at ``t_s`` with zero roll and pitch.
    """
    v = np.asarray(wheel_speed_mps, dtype=float) * np.asarray(scale, dtype=float)
    w = calibrated_yaw_rate(yaw_rate_radps, bias_radps, gyro_scale_correction, standstill=standstill)
    t = _check_series(t_s, {"wheel_speed_mps * scale": v, "calibrated yaw rate": w})
    p0 = np.asarray(p0_enu_m, dtype=float).ravel()
    if p0.size not in (2, 3) or not np.isfinite(p0).all() or not np.isfinite(yaw0_rad):
        raise DataError(f"initial pose must be a finite 2-D or 3-D position and a yaw, got {p0}, {yaw0_rad}")
    dt = np.diff(t)
    yaw = yaw0_rad + np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * dt)])
    yaw_mid = 0.5 * (yaw[1:] + yaw[:-1])
    step = 0.5 * (v[1:] + v[:-1]) * dt
    p = np.zeros((t.size, 3))
    p[:, 0] = p0[0] + np.concatenate([[0.0], np.cumsum(step * np.cos(yaw_mid))])
    p[:, 1] = p0[1] + np.concatenate([[0.0], np.cumsum(step * np.sin(yaw_mid))])
    p[:, 2] = p0[2] if p0.size == 3 else 0.0
    return Trajectory.from_yaw(t, p, yaw)
