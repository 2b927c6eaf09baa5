"""The staged baselines, as pure functions of arrays: ``vo``, ``vo+gps``, ``imu+gps-tc``, ``vo+gps-tc``.

All times share one base (GPS seconds for a drive). Every method starts from an initial pose given by
the caller: a position and a yaw at the start of its trajectory. :func:`initial_yaw_rad` derives that yaw
from the accepted absolute headings of the first seconds, each carried back to the start by the relative
trajectory's own yaw change; the VO is moved onto the initial pose by a rotation about up and a translation
(:func:`dr_fg.trajectory.align_start`), so its own pitch and roll are kept.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dr_fg.errors import EstimationError
from dr_fg.frames import wrap_angle
from dr_fg.staged.conventional import (  # re-exported: the conventional baseline's fixes
    ConventionalHeadingConfig,
    FixQuality,
    conventional_fixes,
    fix_quality,
    rejection_counts,
    velocity_quality,
)
from dr_fg.staged.correction import CorrectionConfig, CorrectionResult, HeadingFixes, correct_heading
from dr_fg.staged.dead_reckoning import dead_reckon
from dr_fg.staged.tc_heading import TcHeadingResult
from dr_fg.trajectory import Trajectory, align_start  # align_start re-exported

__all__ = [
    "METHOD_NAMES",
    "ConventionalHeadingConfig",
    "FixQuality",
    "MethodResult",
    "align_start",
    "conventional_fixes",
    "fix_quality",
    "imu_gps_tc",
    "initial_yaw_rad",
    "rejection_counts",
    "vo",
    "vo_gps",
    "velocity_quality",
    "vo_gps_tc",
]

METHOD_NAMES = ("vo", "vo+gps", "imu+gps-tc", "vo+gps-tc")
"""The staged methods, as named in the CLI and in metrics."""


@dataclass(frozen=True)
class MethodResult:
    """One method's trajectory and JSON-ready diagnostics; an online method also gives its causal
    (filtered) trajectory: the pose it reported at each epoch, before later data smoothed it."""

    name: str
    trajectory: Trajectory
    diagnostics: dict = field(default_factory=dict)
    filtered: Trajectory | None = None


def initial_yaw_rad(
    traj: Trajectory,
    fixes: HeadingFixes,
    *,
    window_s: float = 5.0,
    crab_rad: float = 0.0,
    consensus_s: float = 30.0,
    consensus_deg: float = 10.0,
) -> float:
    """Yaw at ``traj``'s first pose implied by the accepted headings of its first seconds, rad.

    Each accepted heading ``phi_i`` at ``t_i`` implies the start yaw
    ``phi_i - (yaw(t_i) + crab_rad - yaw(t_0))``, the yaw change taken from ``traj`` itself (unwrapped)
    and ``crab_rad`` the angle of its travel against its attitude
    (:func:`dr_fg.staged.correction.crab_angle_rad`).

    1. Consensus: among the implied yaws of the ``consensus_s`` seconds from the first accepted heading,
       the one with the most others within ``consensus_deg`` (the earliest on a tie) picks the
       consensus; headings outside ``consensus_deg`` of it are not used. A window solved on two
       satellites can pass every test on a mirror solution 125 deg off (simulated seed 7 with
       ``max_sigma_deg = 1.5``: the first four accepted headings); taken as the start, it turned the
       whole trajectory, and the correction's outlier gate then refused every true heading after it.
    2. The result is the circular median of the consensus headings' implied yaws over the ``window_s``
       seconds from the first of them: a small fault in the first heading (a window solved just after
       the canyon hid most satellites) would otherwise tilt the whole start, and a longer span would
       carry the relative trajectory's own yaw drift into the start.

    Raises EstimationError when no accepted heading falls in the trajectory's span.
    """
    use = fixes.usable() & (fixes.t_s >= traj.t_s[0]) & (fixes.t_s <= traj.t_s[-1])
    if not use.any():
        raise EstimationError("no accepted absolute heading inside the trajectory's time span")
    i = np.flatnonzero(use)
    i = i[fixes.t_s[i] <= fixes.t_s[i[0]] + max(consensus_s, window_s)]
    yaw = np.interp(fixes.t_s[i], traj.t_s, traj.yaw_unwrapped_rad)
    implied = fixes.heading_rad[i] - (yaw + crab_rad - traj.yaw_unwrapped_rad[0])
    near = np.abs(wrap_angle(implied[:, None] - implied[None, :])) <= np.radians(consensus_deg)
    agree = near[np.argmax(near.sum(1))]
    t = fixes.t_s[i]
    member = agree & (t <= t[agree][0] + window_s)
    implied = implied[member]
    return float(wrap_angle(implied[0] + np.median(wrap_angle(implied - implied[0]))))


def _corrected(
    name: str, rel: Trajectory, fixes: HeadingFixes, config: CorrectionConfig | None, restarts_t_s=()
) -> MethodResult:
    res: CorrectionResult = correct_heading(rel, fixes, config=config, restarts_t_s=restarts_t_s)
    diagnostics = {
        "n_fixes_used": int(res.n_fixes.sum()),
        "n_fixes_outside": res.n_fixes_outside,
        "crab_deg": float(np.degrees(res.crab_rad)),
        "n_fixes_gated": res.n_fixes_gated,
        "n_blocks": int(res.n_fixes.size),
        "n_blocks_corrected": int(np.count_nonzero(res.n_fixes)),
    }
    if res.walk_rad2ps is not None:  # the smoothed correction: its random walk as a drift in a minute
        diagnostics["offset_walk_deg_per_min"] = float(np.degrees(np.sqrt(60.0 * res.walk_rad2ps)))
        diagnostics["offset_turn_walk_pct"] = float(100.0 * np.sqrt(res.turn_walk))  # of the angle turned
        diagnostics["heading_sigma_scale"] = float(np.sqrt(res.variance_scale))
        diagnostics["n_blocks_outliers"] = res.n_blocks_outliers
    return MethodResult(name, res.trajectory, diagnostics)


def vo(vo_traj: Trajectory, *, p0_enu_m, yaw0_rad: float) -> MethodResult:
    """``vo``: visual odometry alone, moved onto the initial pose."""
    return MethodResult("vo", align_start(vo_traj, p0_enu_m=p0_enu_m, yaw0_rad=yaw0_rad), {})


def vo_gps(
    vo_traj: Trajectory,
    fixes: HeadingFixes,
    *,
    p0_enu_m,
    yaw0_rad: float,
    config: CorrectionConfig | None = None,
) -> MethodResult:
    """``vo+gps``: VO corrected by conventional Doppler headings (``fixes`` from
    :func:`conventional_fixes`)."""
    return _corrected("vo+gps", align_start(vo_traj, p0_enu_m=p0_enu_m, yaw0_rad=yaw0_rad), fixes, config)


def vo_gps_tc(
    vo_traj: Trajectory,
    tc: TcHeadingResult,
    *,
    p0_enu_m,
    yaw0_rad: float,
    config: CorrectionConfig | None = None,
) -> MethodResult:
    """``vo+gps-tc``: VO corrected by the accepted TC headings (the paper's proposed method)."""
    return _corrected(
        "vo+gps-tc", align_start(vo_traj, p0_enu_m=p0_enu_m, yaw0_rad=yaw0_rad), tc.fixes(), config
    )


def imu_gps_tc(
    t_s,
    wheel_speed_mps,
    yaw_rate_radps,
    tc: TcHeadingResult,
    *,
    p0_enu_m,
    yaw0_rad: float,
    scale=1.0,
    bias_radps=0.0,
    gyro_scale_correction=0.0,
    config: CorrectionConfig | None = None,
    restarts_t_s=(),
) -> MethodResult:
    """``imu+gps-tc``: wheel + gyro dead reckoning (CAN rate, calibrated by ``scale``, ``bias_radps`` and
    ``gyro_scale_correction``, scalars or arrays at ``t_s``, see
    :func:`~dr_fg.staged.dead_reckoning.dead_reckon`) corrected by the accepted TC headings.
    ``restarts_t_s``: the ends of the CAN log's gaps, across which the dead-reckoned heading is only
    interpolated (:func:`~dr_fg.staged.correction.correct_heading`)."""
    dr = dead_reckon(
        t_s,
        wheel_speed_mps,
        yaw_rate_radps,
        p0_enu_m=p0_enu_m,
        yaw0_rad=yaw0_rad,
        scale=scale,
        bias_radps=bias_radps,
        gyro_scale_correction=gyro_scale_correction,
    )
    return _corrected("imu+gps-tc", dr, tc.fixes(), config, restarts_t_s)
