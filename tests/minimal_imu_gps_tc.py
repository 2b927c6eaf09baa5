"""A minimal implementation of ``imu+gps-tc`` written from the paper alone, to check the library's against.

Nothing of :mod:`dr_fg.staged` is used: only the drive's CAN log and the per-epoch GNSS quantities
(:class:`dr_fg.products.GnssProducts`). Deliberately simple. Its calibration comes in two forms: over a
growing history, as the paper and the library calibrate (``calibration="online"``), or as one batch fit
over the whole drive (``"batch"``), an advantage no online method has: every epoch is calibrated with
the references still to come.

1. Calibration (3.3, 3.4): conventional fixes with at least five satellites and 2 m/s; the wheel scale
   by least squares of wheel against Doppler speed, the gyro bias by a straight line fitted to Doppler
   heading minus integrated yaw rate; references more than 3 robust sigmas (at least 0.1 m/s / 1 deg)
   off the fit are dropped and the fit repeated. Online, the fit over the references up to each one is
   in force from it to the next, and the first fit over ten references holds before it.
2. TC heading (3.5): at every epoch, the last 2 s of pseudorange rates with the heading carried by the
   calibrated gyro and a clock drift linear in time, ``prr - u.v_sat + c dts_dot = -V (uE cos th + uN
   sin th) + rho0 - alpha dt``: a grid over the heading (1 deg) with the clock solved linearly, refined
   by Gauss-Newton; the satellite with the largest residual is dropped while the RMS exceeds 0.15 m/s
   and six measurements would remain. Accepted when the RMS is below 0.15 m/s, the heading's sigma
   (that RMS over the Jacobian's norm) at most 1 deg, the window's mean speed at least 2 m/s, and the
   variance of (heading - gyro heading) over the epochs of the last 2 s that passed these (at least 10)
   below (0.5 deg)^2.
3. Correction (3.6): per 2 s block, the mean offset between the accepted TC headings and the dead
   reckoning's yaw turns the block; a block without a heading keeps the last offset.
"""

from __future__ import annotations

import numpy as np

from dr_fg.trajectory import Trajectory

WINDOW_S = 2.0
BLOCK_S = 2.0
MIN_SPEED_MPS = 2.0
MAX_RMS_MPS = 0.15
MAX_SIGMA_RAD = np.radians(1.0)
MIN_SATELLITES = 3
RELIABILITY_S = 2.0
RELIABILITY_EPOCHS = 10
MAX_RELIABILITY_VAR_RAD2 = np.radians(0.5) ** 2
MIN_ONLINE_REFERENCES = 10


class NoTcHeading(ValueError):
    """The minimal implementation accepted no TC heading on the drive: it has nothing to correct with."""


class TooFewReferences(ValueError):
    """Too few conventional fixes pass the minimal implementation's reference test to calibrate with."""


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def _cumtrapz(t, y):
    return np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))])


def _robust_fit(A, y, floor):
    """Least squares of ``A x = y``, refitted without the samples more than 3 robust sigmas (1.4826 x
    the median absolute residual, at least ``floor``) off, five times."""
    keep = np.ones(y.size, dtype=bool)
    for _ in range(5):
        x = np.linalg.lstsq(A[keep], y[keep], rcond=None)[0]
        r = y - A @ x
        keep = np.abs(r) <= max(3.0 * 1.4826 * np.median(np.abs(r[keep])), floor)
    return x


def references(drive, gnss):
    """Times (s), wheel speed (m/s), Doppler speed (m/s) and Doppler heading minus the integrated yaw
    rate (rad, unwrapped) at the conventional fixes used as references."""
    can, v = drive.can, gnss.velocity
    ok = v.valid & (v.n_used >= 5) & (v.speed_mps >= MIN_SPEED_MPS)
    ok &= (v.t_gps_s >= can.t_s[0]) & (v.t_gps_s <= can.t_s[-1])
    t = v.t_gps_s[ok]
    wheel = np.interp(t, can.t_s, can.wheel_speed_mps)
    e = np.unwrap(_wrap(v.heading_rad[ok] - np.interp(t, can.t_s, _cumtrapz(can.t_s, can.yaw_rate_radps))))
    return t, wheel, v.speed_mps[ok], e


def fits_to(t, wheel, speed, e):
    """(wheel scale, gyro bias rad/s) fitted to the references given."""
    (scale,) = _robust_fit(wheel[:, None], speed, 0.1)
    h0, minus_b = _robust_fit(np.column_stack([np.ones(t.size), t - t[0]]), e, np.radians(1.0))
    return float(scale), float(-minus_b)


def calibrate(drive, gnss):
    """(wheel scale, gyro bias rad/s), batch fits against the conventional Doppler fixes."""
    refs = references(drive, gnss)
    if refs[0].size < 2:
        raise TooFewReferences(f"{refs[0].size} references, fewer than the 2 a batch fit needs")
    return fits_to(*refs)


def calibrate_online(drive, gnss):
    """(wheel scale (N,), gyro bias (N,) rad/s) at the CAN times, each fitted to the references up to
    then; before the first fit over ``MIN_ONLINE_REFERENCES`` references, that fit."""
    t, wheel, speed, e = references(drive, gnss)
    n = t.size
    if n < MIN_ONLINE_REFERENCES:
        raise TooFewReferences(f"{n} references, fewer than the {MIN_ONLINE_REFERENCES} an online fit needs")
    first = MIN_ONLINE_REFERENCES - 1  # the fit after the tenth reference also holds before it
    fits = np.array(
        [fits_to(t[: k + 1], wheel[: k + 1], speed[: k + 1], e[: k + 1]) for k in range(first, n)]
    )
    k = np.clip(np.searchsorted(t, drive.can.t_s, side="right") - 1, first, n - 1) - first
    return fits[k, 0], fits[k, 1]


def _solve_window(y, a, c, dt, grid):
    """Heading and residuals of ``y = cos(theta) a + sin(theta) c + rho0 - alpha dt``: the grid, then
    Gauss-Newton, with the clock projected out."""
    C = np.column_stack([np.ones(dt.size), -dt])
    P = np.eye(dt.size) - C @ np.linalg.pinv(C)
    py, pa, pc = P @ y, P @ a, P @ c
    costs = np.sum((py[None] - np.cos(grid)[:, None] * pa - np.sin(grid)[:, None] * pc) ** 2, axis=1)
    theta = grid[int(np.argmin(costs))]
    for _ in range(5):
        r = py - np.cos(theta) * pa - np.sin(theta) * pc
        J = -np.sin(theta) * pa + np.cos(theta) * pc
        theta += float(J @ r / (J @ J))
    r = py - np.cos(theta) * pa - np.sin(theta) * pc
    J = -np.sin(theta) * pa + np.cos(theta) * pc
    return theta, r, float(np.sqrt(np.mean(r**2)) / np.sqrt(J @ J))


def tc_headings(drive, gnss, scale, bias):
    """(E,) TC heading (NaN where not accepted), ENU from east, rad; ``scale`` and ``bias`` (rad/s) one
    value each or one per CAN time."""
    can, g = drive.can, gnss
    t = g.t_gps_s
    speed = np.interp(t, can.t_s, scale * can.wheel_speed_mps)
    H = np.interp(t, can.t_s, _cumtrapz(can.t_s, can.yaw_rate_radps - bias))
    y_all = g.prr_mps - g.los_dot_sat_vel_mps + g.sat_clock_drift_mps
    usable = np.isfinite(y_all) & (g.el_rad >= np.radians(10.0))
    out = np.full(t.size, np.nan)
    passed = []  # (epoch, heading - gyro heading) of windows that passed the residual test
    grid = np.radians(np.arange(0.0, 360.0, 1.0))
    for k in range(t.size):
        win = np.flatnonzero((t > t[k] - WINDOW_S) & (t <= t[k]))
        if speed[win].mean() < MIN_SPEED_MPS:
            continue
        j, s = np.nonzero(usable[win])
        if j.size < 3:
            continue
        ep = win[j]
        # the heading at a window epoch is theta - back: expand cos / sin of the difference
        V, back = speed[ep], H[k] - H[ep]
        uE, uN = g.los_enu[ep, s, 0], g.los_enu[ep, s, 1]
        a = -V * (uE * np.cos(back) - uN * np.sin(back))
        c = -V * (uE * np.sin(back) + uN * np.cos(back))
        y, dt = y_all[ep, s], t[k] - t[ep]
        while True:
            theta, r, sigma = _solve_window(y, a, c, dt, grid)
            rms = np.sqrt(np.mean(r**2))
            sats = np.unique(s)
            if rms <= MAX_RMS_MPS:
                break
            worst = sats[np.argmax([np.abs(r[s == q]).max() for q in sats])]
            keep = s != worst
            if keep.sum() < 6:
                break
            y, a, c, dt, s = y[keep], a[keep], c[keep], dt[keep], s[keep]
        if rms > MAX_RMS_MPS or sigma > MAX_SIGMA_RAD or np.unique(s).size < MIN_SATELLITES:
            continue
        passed.append((k, _wrap(theta - H[k])))
        recent = [d for (i, d) in passed if t[k] - t[i] <= RELIABILITY_S]
        if len(recent) < RELIABILITY_EPOCHS:
            continue
        dev = _wrap(np.array(recent) - recent[-1])
        if np.var(dev) <= MAX_RELIABILITY_VAR_RAD2:
            out[k] = _wrap(theta)
    return out


def corrected_dead_reckoning(drive, gnss, scale, bias, heading, p0_enu_m):
    """Wheel + gyro dead reckoning whose yaw each 2 s block turns by the mean TC offset."""
    can = drive.can
    t = can.t_s
    yaw = _cumtrapz(t, can.yaw_rate_radps - bias)
    tg = gnss.t_gps_s
    have = np.isfinite(heading) & (tg >= t[0]) & (tg <= t[-1])
    offset_at_fix = _wrap(heading[have] - np.interp(tg[have], t, yaw))
    block = np.floor((t - t[0]) / BLOCK_S).astype(int)
    fix_block = np.floor((tg[have] - t[0]) / BLOCK_S).astype(int)
    offsets = np.full(block.max() + 1, np.nan)
    for b in np.unique(fix_block):
        offsets[b] = np.angle(np.mean(np.exp(1j * offset_at_fix[fix_block == b])))
    if not np.isfinite(offsets).any():
        raise NoTcHeading("the minimal implementation accepted no TC heading on this drive")
    first = np.flatnonzero(np.isfinite(offsets))[0]
    offsets[:first] = offsets[first]
    for b in range(1, offsets.size):  # a block without a heading keeps the last offset
        if not np.isfinite(offsets[b]):
            offsets[b] = offsets[b - 1]
    yaw = yaw + offsets[block]
    v = scale * can.wheel_speed_mps
    step = 0.5 * (v[1:] + v[:-1]) * np.diff(t)
    mid = np.angle(np.exp(1j * yaw[1:]) + np.exp(1j * yaw[:-1]))
    p = np.zeros((t.size, 3))
    p[:, :2] = np.asarray(p0_enu_m, dtype=float)[:2]
    p[1:, 0] += np.cumsum(step * np.cos(mid))
    p[1:, 1] += np.cumsum(step * np.sin(mid))
    return Trajectory.from_yaw(t, p, _wrap(yaw))


def minimal_imu_gps_tc(drive, gnss, p0_enu_m, calibration: str = "online") -> tuple[Trajectory, np.ndarray]:
    """The trajectory at the CAN times and the (E,) accepted TC headings (NaN elsewhere), calibrated
    ``"online"`` (over a growing history) or ``"batch"`` (over the whole drive)."""
    if calibration not in ("online", "batch"):
        raise ValueError(f"calibration must be 'online' or 'batch', got {calibration!r}")
    scale, bias = (calibrate_online if calibration == "online" else calibrate)(drive, gnss)
    heading = tc_headings(drive, gnss, scale, bias)
    return corrected_dead_reckoning(drive, gnss, scale, bias, heading, p0_enu_m), heading
