"""Truth motion of the vehicle at 5 ms: along a generated route, or along a recorded trajectory.

Along a route, a speed profile is built on arc length: a cruise speed per street, a curve speed limit
``sqrt(a_lat / |kappa|)``, traffic slow-downs, stops at lights before turns, and acceleration and braking
limits (forward and backward passes). It is turned into time exactly (constant acceleration between
profile nodes), smoothed so that the acceleration has no steps, and the arc length is re-integrated from
the smoothed speed. Everything else follows from s(t): position, heading (yaw), yaw rate = curvature x
speed. Pitch and roll are the body's small response to the longitudinal and lateral acceleration.

Attitude is ``R_enu_body = Rz(yaw) Ry(pitch) Rx(roll)`` (REP-103 axes: a positive pitch lowers the nose).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.ndimage import gaussian_filter1d

from dr_fg.errors import ConfigError, DataError
from dr_fg.frames import rot_zyx
from dr_fg.sim.route import Route

TRUTH_PERIOD_S = 0.005
"""Sampling period of the truth motion (the reference rate), s."""
GRAVITY_MPS2 = 9.80665
_PROFILE_STEP_M = 0.25


@dataclass(frozen=True)
class SpeedParams:
    """How the vehicle drives a route (speeds km/h, accelerations m/s^2, times s).

    Attributes
    ----------
    cruise_speed_range_kmh : (min, max) cruise speed, drawn per street.
    lateral_accel_mps2 : largest lateral acceleration in a curve.
    accel_mps2, decel_mps2 : largest acceleration and braking.
    stop_probability : chance of a red light before each turn (at least one stop per drive with a turn).
    stop_before_turn_m : distance of the stop line before the middle of the turn, m.
    stop_duration_range_s : (min, max) time standing at a light.
    slowdown_probability : chance of a traffic slow-down on each street.
    slowdown_speed_range_kmh : (min, max) speed in a slow-down.
    slowdown_length_m : length of a slow-down.
    start_hold_s, end_hold_s : standstill at the start and the end of the drive.
    smoothing_s : standard deviation of the Gaussian smoothing of the speed (no acceleration steps).
    pitch_per_accel_deg : body pitch per m/s^2 of longitudinal acceleration (nose up when accelerating).
    roll_per_lateral_accel_deg : body roll per m/s^2 of lateral acceleration (outwards in a curve).
    """

    cruise_speed_range_kmh: tuple[float, float] = (30.0, 50.0)
    lateral_accel_mps2: float = 2.0
    accel_mps2: float = 1.8
    decel_mps2: float = 2.2
    stop_probability: float = 0.6
    stop_before_turn_m: float = 22.0
    stop_duration_range_s: tuple[float, float] = (6.0, 15.0)
    slowdown_probability: float = 0.3
    slowdown_speed_range_kmh: tuple[float, float] = (5.0, 15.0)
    slowdown_length_m: float = 30.0
    start_hold_s: float = 3.0
    end_hold_s: float = 2.0
    smoothing_s: float = 0.3
    pitch_per_accel_deg: float = 0.15
    roll_per_lateral_accel_deg: float = 0.4

    def check(self) -> None:
        """Raise :class:`~dr_fg.errors.ConfigError` for values out of range."""
        lo, hi = self.cruise_speed_range_kmh
        if not (0 < lo <= hi):
            raise ConfigError(f"cruise_speed_range_kmh must be 0 < min <= max, got {(lo, hi)!r}")
        for name in ("lateral_accel_mps2", "accel_mps2", "decel_mps2", "smoothing_s"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class Motion:
    """Vehicle truth at a fixed period, times relative to the start of the drive.

    Attributes
    ----------
    t_s : (N,) time since the start, s (``k * TRUTH_PERIOD_S``).
    p_enu_m : (N, 3) body origin (rear-axle centre on the ground), ENU m.
    v_enu_mps : (N, 3) its velocity, ENU m/s (the time derivative of ``p_enu_m``).
    yaw_rad, pitch_rad, roll_rad : (N,) attitude, ``R_enu_body = Rz(yaw) Ry(pitch) Rx(roll)``; yaw is
        continuous (not wrapped).
    speed_mps : (N,) velocity along the body x axis (what a perfect wheel sensor reports), m/s.
    yaw_rate_radps : (N,) d yaw / dt, rad/s.
    gyro_z_radps : (N,) angular rate about the body z axis (what a perfect gyro reports), rad/s.
    """

    t_s: np.ndarray
    p_enu_m: np.ndarray
    v_enu_mps: np.ndarray
    yaw_rad: np.ndarray
    pitch_rad: np.ndarray
    roll_rad: np.ndarray
    speed_mps: np.ndarray
    yaw_rate_radps: np.ndarray
    gyro_z_radps: np.ndarray

    @property
    def R_enu_body(self) -> np.ndarray:
        """(N, 3, 3) body-to-ENU rotations."""
        return rot_zyx(self.yaw_rad, self.pitch_rad, self.roll_rad)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1])

    def interpolate(self, t_s: np.ndarray) -> dict[str, np.ndarray]:
        """Linear interpolation of every field at times ``t_s`` (within the drive), as a dict of arrays
        named like the attributes (the truth period is short enough for linear interpolation to be
        exact to well below a millimetre)."""
        t = np.asarray(t_s, dtype=float)
        out = {}
        for name in (
            "p_enu_m",
            "v_enu_mps",
            "yaw_rad",
            "pitch_rad",
            "roll_rad",
            "speed_mps",
            "yaw_rate_radps",
            "gyro_z_radps",
        ):
            a = getattr(self, name)
            out[name] = (
                np.column_stack([np.interp(t, self.t_s, a[:, k]) for k in range(a.shape[1])])
                if a.ndim == 2
                else np.interp(t, self.t_s, a)
            )
        return out


def body_z_rate(yaw_rate_radps, pitch_rad, roll_rad, pitch_rate_radps) -> np.ndarray:
    """Angular rate about the body z axis from Z-Y-X Euler angles and rates, rad/s."""
    return yaw_rate_radps * np.cos(pitch_rad) * np.cos(roll_rad) - pitch_rate_radps * np.sin(roll_rad)


def _speed_limits(route: Route, params: SpeedParams, rng: np.random.Generator):
    """Speed limit (m/s) on the profile grid, and the stops as (grid index, dwell s)."""
    n = max(int(np.ceil(route.length_m / _PROFILE_STEP_M)), 2)
    s = np.linspace(0.0, route.length_m, n + 1)
    street_ends = np.concatenate([[0.0], route.turn_s_m, [route.length_m]])
    street = np.clip(np.searchsorted(street_ends, s, side="right") - 1, 0, len(street_ends) - 2)
    cruise = rng.uniform(*params.cruise_speed_range_kmh, size=len(street_ends) - 1) / 3.6
    v_lim = cruise[street]
    kappa = np.abs(route.curvature(s))
    with np.errstate(divide="ignore"):
        v_lim = np.minimum(v_lim, np.sqrt(params.lateral_accel_mps2 / kappa))
    for k in range(len(street_ends) - 1):
        if rng.random() < params.slowdown_probability:
            a, b = street_ends[k], street_ends[k + 1]
            centre = rng.uniform(a + 0.25 * (b - a), b - 0.25 * (b - a))
            zone = np.abs(s - centre) < 0.5 * params.slowdown_length_m
            v_lim[zone] = np.minimum(v_lim[zone], rng.uniform(*params.slowdown_speed_range_kmh) / 3.6)
    stop_s = route.turn_s_m - params.stop_before_turn_m
    chosen = rng.random(stop_s.size) < params.stop_probability
    if stop_s.size and not chosen.any():
        chosen[0] = True
    dwell = rng.uniform(*params.stop_duration_range_s, size=stop_s.size)
    stops = {0: params.start_hold_s, n: params.end_hold_s}
    for s_stop, d in zip(stop_s[chosen], dwell[chosen], strict=True):
        stops[int(np.argmin(np.abs(s - s_stop)))] = float(d)
    for i in stops:
        v_lim[i] = 0.0
    return s, v_lim, stops


def _profile(s: np.ndarray, v_lim: np.ndarray, params: SpeedParams) -> np.ndarray:
    """Fastest speed under ``v_lim`` with the acceleration and braking limits (two sweeps)."""
    ds = np.diff(s)
    v = v_lim.copy()
    for i in range(1, v.size):
        v[i] = min(v[i], np.sqrt(v[i - 1] ** 2 + 2.0 * params.accel_mps2 * ds[i - 1]))
    for i in range(v.size - 2, -1, -1):
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2.0 * params.decel_mps2 * ds[i]))
    return v


def _in_time(s: np.ndarray, v: np.ndarray, stops: dict[int, float], period_s: float):
    """Sample the profile s(v) at a fixed period: arc length and speed (constant acceleration between
    nodes, standing still for the dwell at each stop)."""
    ds = np.diff(s)
    dt = 2.0 * ds / (v[1:] + v[:-1])
    dwell = np.zeros(s.size)
    for i, d in stops.items():
        dwell[i] = d
    depart = np.concatenate([[0.0], np.cumsum(dt + dwell[:-1])]) + dwell  # leaving node i
    arrive = depart - dwell
    t = np.arange(int(np.floor(depart[-1] / period_s)) + 1) * period_s
    i = np.clip(np.searchsorted(arrive, t, side="right") - 1, 0, s.size - 2)
    tau = np.maximum(t - depart[i], 0.0)
    acc = (v[i + 1] ** 2 - v[i] ** 2) / (2.0 * ds[i])
    tau = np.minimum(tau, dt[i])
    return t, s[i] + v[i] * tau + 0.5 * acc * tau**2, v[i] + acc * tau


def drive_route(route: Route, params: SpeedParams, rng: np.random.Generator) -> Motion:
    """Truth motion along ``route`` at :data:`TRUTH_PERIOD_S`.

    Parameters
    ----------
    route
        The course (ENU ground plane).
    params
        Driving behaviour.
    rng
        Random generator (cruise speeds, stops, slow-downs).

    Returns
    -------
    Motion
        From a standstill at the start of the route to a standstill at its end.
    """
    params.check()
    s_grid, v_lim, stops = _speed_limits(route, params, rng)
    v_grid = _profile(s_grid, v_lim, params)
    t, _, v = _in_time(s_grid, v_grid, stops, TRUTH_PERIOD_S)
    v = np.maximum(gaussian_filter1d(v, params.smoothing_s / TRUTH_PERIOD_S, mode="constant"), 0.0)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * TRUTH_PERIOD_S)])
    s = np.minimum(s, route.length_m)
    acc = np.gradient(v, TRUTH_PERIOD_S)

    yaw = route.heading(s)
    kappa = route.curvature(s)
    yaw_rate = kappa * v
    pitch = -np.radians(params.pitch_per_accel_deg) * acc
    roll = np.radians(params.roll_per_lateral_accel_deg) * v * yaw_rate
    p2 = route.position(s)
    p = np.column_stack([p2, np.zeros(t.size)])
    v_enu = np.column_stack([v * np.cos(yaw), v * np.sin(yaw), np.zeros(t.size)])
    return Motion(
        t_s=t,
        p_enu_m=p,
        v_enu_mps=v_enu,
        yaw_rad=yaw,
        pitch_rad=pitch,
        roll_rad=roll,
        speed_mps=v * np.cos(pitch),
        yaw_rate_radps=yaw_rate,
        gyro_z_radps=body_z_rate(yaw_rate, pitch, roll, np.gradient(pitch, TRUTH_PERIOD_S)),
    )


def _smooth(a: np.ndarray, sigma_samples: float) -> np.ndarray:
    """Gaussian smoothing along axis 0 whose ends are padded by point reflection (odd), so that motion
    at constant velocity passes unchanged up to the last sample."""
    if sigma_samples <= 0:
        return a
    pad = int(np.ceil(4 * sigma_samples))
    widths = [(pad, pad)] + [(0, 0)] * (a.ndim - 1)
    padded = np.pad(a, widths, mode="reflect", reflect_type="odd")
    return gaussian_filter1d(padded, sigma_samples, axis=0, mode="nearest")[pad : pad + a.shape[0]]


_NONHOLONOMIC_FIT_SPEED_MPS = 2.0
_ALIKE_COSINE = 0.999


@dataclass(frozen=True)
class RecordedPoint:
    """Where a recorded trajectory's poses sit on the car, as :func:`follow_trajectory` fitted it.

    Attributes
    ----------
    lever_x_m : the recorded point's distance ahead of the point that moves without sideslip (the rear
        axle), along body x, m.
    crab_rad : how far counter-clockwise of the recorded yaw the car travels while going straight (the
        heading was turned by it), rad.
    lateral_rms_mps : RMS of the sideways velocity at the recorded point while moving, m/s.
    residual_rms_mps : RMS of the sideways velocity left at the rear axle while moving, m/s.
    pitch_offset_rad : what the recorded pitch was turned by so that the car travels along body x in the
        vertical too (a reference unit mounted pitched against the car), rad.
    """

    lever_x_m: float
    crab_rad: float
    lateral_rms_mps: float
    residual_rms_mps: float
    pitch_offset_rad: float


def _splined(rel: np.ndarray, p: np.ndarray, angles: np.ndarray, smoothing_samples: float) -> Motion:
    """Truth motion at :data:`TRUTH_PERIOD_S` through the (lightly smoothed) samples."""
    pos = CubicSpline(rel, _smooth(p, smoothing_samples), axis=0)
    ang_spline = CubicSpline(rel, _smooth(angles, smoothing_samples), axis=0)
    tt = np.arange(int(np.floor(rel[-1] / TRUTH_PERIOD_S)) + 1) * TRUTH_PERIOD_S
    pp, v = pos(tt), pos(tt, 1)
    ang, ang_rate = ang_spline(tt), ang_spline(tt, 1)
    yaw, pitch, roll = ang.T
    R = rot_zyx(yaw, pitch, roll)
    return Motion(
        t_s=tt,
        p_enu_m=pp,
        v_enu_mps=v,
        yaw_rad=yaw,
        pitch_rad=pitch,
        roll_rad=roll,
        speed_mps=np.einsum("ni,ni->n", v, R[:, :, 0]),
        yaw_rate_radps=ang_rate[:, 0],
        gyro_z_radps=body_z_rate(ang_rate[:, 0], pitch, roll, ang_rate[:, 1]),
    )


def _alike(a: np.ndarray, b: np.ndarray) -> bool:
    """True when ``b`` is (nearly) a multiple of ``a``: then their least-squares weights are not told apart
    (on a circle the speed and the yaw rate are both constant)."""
    norm = np.linalg.norm(a) * np.linalg.norm(b)
    return norm == 0.0 or abs(float(a @ b)) / norm > _ALIKE_COSINE


def _sideways_mps(m: Motion) -> np.ndarray:
    """Velocity along body y, m/s."""
    return np.einsum("ni,ni->n", m.v_enu_mps, m.R_enu_body[:, :, 1])


def follow_trajectory(
    t_s: np.ndarray,
    p_enu_m: np.ndarray,
    yaw_rad: np.ndarray,
    pitch_rad: np.ndarray,
    roll_rad: np.ndarray,
    *,
    smoothing_samples: float = 1.0,
) -> tuple[Motion, RecordedPoint]:
    """Truth motion of the rear axle at :data:`TRUTH_PERIOD_S` through recorded poses.

    Each channel is smoothed lightly (Gaussian, ``smoothing_samples`` input samples) and then
    interpolated by a cubic spline; velocity and yaw rate are the spline derivatives, so the truth is
    consistent (velocity = d position / dt, yaw rate = d yaw / dt).

    A reference system records its own point (an INS or antenna, often a metre or more ahead of the rear
    axle), and its heading may be turned against the car's travel. The data format's body is the rear
    axle, which moves without sideslip, and the methods rely on that. So the sideways velocity while
    moving is fitted as ``V crab + omega lever_x`` (least squares over speeds above 2 m/s), the heading is
    turned by ``crab`` and the positions are moved back by ``lever_x`` along body x before the
    final spline. What sideways velocity is left (real slip, the reference's noise) stays in the truth.
    The same holds in the vertical: a reference unit mounted pitched against the car records a pitch
    off the car's travel, so the pitch is first turned by the constant that takes the mean velocity
    along body z to zero.
    Where the two cannot be told apart (no speed above 2 m/s, or a constant yaw rate over speed as on a
    circle) the poses are left as recorded, and the :class:`RecordedPoint` says so (zero lever and crab,
    the residual equal to the sideways velocity).

    Parameters
    ----------
    t_s
        (K,) sample times, s, strictly increasing, at least 4 samples.
    p_enu_m
        (K, 3) recorded positions, ENU m.
    yaw_rad, pitch_rad, roll_rad
        (K,) attitude in this project's convention (yaw from east, counter-clockwise; REP-103 pitch).
    smoothing_samples
        Standard deviation of the smoothing, in input samples (0 for none).

    Returns
    -------
    (Motion, RecordedPoint)
        The rear axle's motion, times relative to ``t_s[0]``, up to the last whole period before
        ``t_s[-1]``; and where the recorded point was found on the car.
    """
    t = np.asarray(t_s, dtype=float)
    if t.size < 4:
        raise DataError(f"a trajectory needs at least 4 samples, got {t.size}")
    rel = t - t[0]
    p = np.asarray(p_enu_m, dtype=float)
    angles = np.column_stack([np.unwrap(yaw_rad), pitch_rad, roll_rad])
    recorded = _splined(rel, p, angles, smoothing_samples)
    moving = recorded.speed_mps > _NONHOLONOMIC_FIT_SPEED_MPS
    # turning the pitch by d adds d V to the velocity along body z (d z_body / d pitch = x_body)
    upward = np.einsum("ni,ni->n", recorded.v_enu_mps, recorded.R_enu_body[:, :, 2])
    pitch_offset = (
        -float(np.sum(upward[moving]) / np.sum(recorded.speed_mps[moving])) if moving.any() else 0.0
    )
    if pitch_offset != 0.0:
        angles[:, 1] += pitch_offset
        recorded = _splined(rel, p, angles, smoothing_samples)
    lateral = _sideways_mps(recorded)
    lateral_rms = float(np.sqrt(np.mean(lateral[moving] ** 2))) if moving.any() else 0.0
    A = np.column_stack([recorded.speed_mps[moving], recorded.yaw_rate_radps[moving]])
    if np.count_nonzero(moving) < 2 or _alike(A[:, 0], A[:, 1]):
        return recorded, RecordedPoint(0.0, 0.0, lateral_rms, lateral_rms, pitch_offset)
    (crab, lever_x), *_ = np.linalg.lstsq(A, lateral[moving], rcond=None)
    angles[:, 0] += crab
    forward = rot_zyx(angles[:, 0], angles[:, 1], angles[:, 2])[:, :, 0]
    axle = _splined(rel, p - lever_x * forward, angles, smoothing_samples)
    return axle, RecordedPoint(
        lever_x_m=float(lever_x),
        crab_rad=float(crab),
        lateral_rms_mps=lateral_rms,
        residual_rms_mps=float(np.sqrt(np.mean(_sideways_mps(axle)[moving] ** 2))),
        pitch_offset_rad=pitch_offset,
    )
