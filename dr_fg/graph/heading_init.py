"""The initial heading of the joint graph, from the Doppler of the first window with motion.

The heading starts unknown (no reference is read). The window runs from the first epoch until the
vehicle has moved ``moving_time_s`` above ``min_speed_mps`` (at most ``max_window_s`` long). In it the
measured wheel speed ``V`` (scale taken as 1) and the gyro-integrated heading ``H`` tie every epoch's
heading to the heading ``theta`` at the window's end, and the clock drift is linear::

    y_ji = -V_j (u^E_ji cos(theta + H_j - H_end) + u^N_ji sin(theta + H_j - H_end)) + rho + alpha tau_j

(``tau_j = t_j - t_end``, ``y`` from :mod:`dr_fg.graph.doppler`). The cost is multi-modal in ``theta``
and NLOS measurements are gross outliers, so ``theta`` is searched on a grid over the full circle; at
every grid heading ``(rho, alpha)`` is fitted by iteratively reweighted least squares under the Cauchy
loss (started from the median), and the heading with the least Cauchy cost wins, refined on a fine grid.
The heading is then carried back to the first node by the gyro.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dr_fg.errors import EstimationError
from dr_fg.frames import wrap_angle
from dr_fg.graph.config import HeadingInitConfig
from dr_fg.graph.doppler import DopplerRows

_SECOND_MODE_RAD = np.radians(30.0)


@dataclass(frozen=True)
class HeadingInit:
    """The initial guess at the window's end and at the first node.

    Attributes
    ----------
    t_end_s : time of the window's last epoch (the smoother starts there), s.
    heading_end_rad, heading0_rad : heading at the window's end and carried back to the first node, rad.
    drift0_mps, slope_mps2 : clock drift at the first node (m/s) and its slope (m/s^2).
    n_measurements : measurements in the window.
    cost_ratio : Cauchy cost of the best heading over that of the best heading at least 30 deg away
        (near 1: ambiguous).
    """

    t_end_s: float
    heading_end_rad: float
    heading0_rad: float
    drift0_mps: float
    slope_mps2: float
    n_measurements: int
    cost_ratio: float


def window_end(t_s, wheel_speed_mps, config: HeadingInitConfig) -> int:
    """Index of the epoch at which the window from ``t_s[0]`` (s) has moved ``config.moving_time_s``
    above ``config.min_speed_mps`` (``wheel_speed_mps`` at the epochs); EstimationError if it never has."""
    moving = np.asarray(wheel_speed_mps) > config.min_speed_mps
    dt = np.diff(t_s, prepend=t_s[0])
    moved_s = np.cumsum(np.where(moving, dt, 0.0))
    reached = np.flatnonzero(moved_s >= config.moving_time_s)
    if reached.size == 0:
        raise EstimationError(
            f"the vehicle never moves {config.moving_time_s:g} s above {config.min_speed_mps:g} m/s: "
            "the initial heading is not observable"
        )
    return int(reached[0])


def _robust_cost(theta, dH, V, uE, uN, y, sigma, tau, k: float, iterations: int):
    """Cauchy cost (G,) at each grid heading ``theta`` (G,) with (rho, alpha) fitted; also (rho, alpha)."""
    ang = theta[:, None] + dH[None, :]
    r0 = y[None, :] + V[None, :] * (uE[None, :] * np.cos(ang) + uN[None, :] * np.sin(ang))
    rho = np.median(r0, axis=1)
    alpha = np.zeros_like(rho)
    w0 = 1.0 / sigma**2
    for _ in range(iterations):
        z = (r0 - rho[:, None] - alpha[:, None] * tau[None, :]) / sigma[None, :]
        w = w0[None, :] / (1.0 + (z / k) ** 2)
        s0, s1, s2 = w.sum(1), (w * tau).sum(1), (w * tau * tau).sum(1)
        b0, b1 = (w * r0).sum(1), (w * r0 * tau).sum(1)
        det = s0 * s2 - s1 * s1
        ok = det > 1e-12 * np.maximum(s0 * s2, 1e-300)
        rho = np.where(ok, (s2 * b0 - s1 * b1) / np.where(ok, det, 1.0), b0 / s0)
        alpha = np.where(ok, (s0 * b1 - s1 * b0) / np.where(ok, det, 1.0), 0.0)
    z = (r0 - rho[:, None] - alpha[:, None] * tau[None, :]) / sigma[None, :]
    return np.log1p((z / k) ** 2).sum(1), rho, alpha


def initial_heading(
    t_s: np.ndarray,
    rows: DopplerRows,
    los_enu: np.ndarray,
    wheel_speed_mps: np.ndarray,
    gyro_heading_rad: np.ndarray,
    t0_s: float,
    gyro_heading0_rad: float,
    *,
    kernel_k: float,
    config: HeadingInitConfig,
    course_offset_rad: np.ndarray | None = None,
) -> HeadingInit:
    """Grid search for the heading over the first window with motion (see module text).

    Parameters
    ----------
    t_s : (E,) GNSS epoch times, s.
    rows : usable measurements, their sigmas and ``y`` (E, S).
    los_enu : (E, S, 3) unit lines of sight receiver -> satellite, ENU.
    wheel_speed_mps : (E,) measured wheel speed at the epochs, m/s.
    gyro_heading_rad : (E,) integrated measured yaw rate at the epochs, rad.
    t0_s, gyro_heading0_rad : time of the first node and the integrated yaw rate there.
    kernel_k : Cauchy width on whitened residuals.
    config : window and grid settings.
    course_offset_rad : (E,) the antenna's course minus the body heading (:mod:`dr_fg.antenna`), rad;
        with it ``wheel_speed_mps`` is the antenna's speed. None: the antenna moves with the body origin.

    Raises
    ------
    EstimationError
        When the vehicle never moves long enough, or the window holds fewer than 3 measurements.
    """
    end = window_end(t_s, wheel_speed_mps, config)
    win = (t_s <= t_s[end]) & (t_s >= t_s[end] - config.max_window_s)
    use = rows.usable & win[:, None]
    j, i = np.nonzero(use)
    if j.size < 3:
        raise EstimationError(
            f"only {j.size} usable pseudorange rates in the first {t_s[end] - t_s[0]:.1f} s: "
            "the initial heading is not observable"
        )
    beta = np.zeros(t_s.size) if course_offset_rad is None else np.asarray(course_offset_rad, dtype=float)
    args = (
        gyro_heading_rad[j] - gyro_heading_rad[end] + beta[j],
        wheel_speed_mps[j],
        los_enu[j, i, 0],
        los_enu[j, i, 1],
        rows.y_mps[j, i],
        rows.sigma_mps[j, i],
        t_s[j] - t_s[end],
    )
    grid = np.radians(np.arange(-180.0, 180.0, config.grid_step_deg))
    cost, _, _ = _robust_cost(grid, *args, kernel_k, config.irls_iterations)
    best = grid[int(np.argmin(cost))]
    far = np.abs(wrap_angle(grid - best)) >= _SECOND_MODE_RAD
    second = float(cost[far].min()) if far.any() else np.inf
    step = np.radians(config.grid_step_deg)
    fine = best + np.linspace(-step, step, 41)
    fcost, frho, falpha = _robust_cost(fine, *args, kernel_k, config.irls_iterations)
    b = int(np.argmin(fcost))
    theta = float(wrap_angle(fine[b]))
    t_end = float(t_s[end])
    return HeadingInit(
        t_end_s=t_end,
        heading_end_rad=theta,
        heading0_rad=float(wrap_angle(theta - (gyro_heading_rad[end] - gyro_heading0_rad))),
        drift0_mps=float(frho[b] + falpha[b] * (t0_s - t_end)),
        slope_mps2=float(falpha[b]),
        n_measurements=int(j.size),
        cost_ratio=float(fcost[b] / second) if second > 0 else 1.0,
    )
