"""The run pipeline: load a drive, compute the shared products, run the methods, evaluate, write.

:meth:`Pipeline.run` reads as the table of contents. Estimators stay pure functions of arrays; this
module only wires the loader, the estimators, the evaluation and the writers together.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from dr_fg import __version__
from dr_fg.antenna import body_motion
from dr_fg.camera_timing import (
    CameraClockLag,
    ImageYaw,
    ImageYawChain,
    camera_clock_lag,
    check_camera_clock,
    image_yaw,
)
from dr_fg.can_timing import CanTimeOffset, can_clock_lag, check_can_clock, estimate_can_time_offset
from dr_fg.can_units import CanUnits, can_unit_ratios, check_can_units
from dr_fg.errors import ConfigError, DataError, DrFgError, EstimationError
from dr_fg.evaluate import availability, evaluate_trajectory, reference_trajectory
from dr_fg.frames import ecef_to_enu, mounting_change
from dr_fg.gnss.velocity import DopplerVelocityConfig
from dr_fg.graph import methods as joint
from dr_fg.graph.config import JointConfig
from dr_fg.io.containers import CanLog, Drive, time_in_gaps
from dr_fg.products import GnssProducts, gnss_products
from dr_fg.receiver_track import dead_reckoned_positions, pseudorange_shift
from dr_fg.staged import methods as staged
from dr_fg.staged.calibration import GyroBiasConfig, WheelScaleConfig, fit_gyro_bias, fit_wheel_scale
from dr_fg.staged.correction import CorrectionConfig, HeadingFixes, removed_crab_rad
from dr_fg.staged.dead_reckoning import calibrated_yaw_rate, dead_reckon, gyro_heading_at
from dr_fg.staged.gyro_bias import standstill_hold
from dr_fg.staged.tc_heading import TcHeadingConfig, TcHeadingResult, tc_heading
from dr_fg.staged.tc_scale import refine_wheel_scale
from dr_fg.trajectory import Trajectory
from dr_fg.vo.config import VoConfig

Progress = Callable[[str, int, int], None]
"""``progress(step, i, n)``: called by long steps; the CLI turns it into progress bars."""


class RunConfig(BaseModel):
    """Everything that determines a run; written beside the results as ``run.toml``."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    methods: tuple[str, ...] = Field(
        ("vo", "vo+gps", "imu+gps-tc", "vo+gps-tc"),
        description="Method names, or ('all',): every method the drive can run (resolved when it is "
        "loaded; without camera images the VO methods are left out, and joint-novo, which is joint then).",
    )
    initial_position: str = Field(
        "gnss",
        pattern="^(gnss|origin)$",
        description="Start position: the first single-point GNSS fix ('gnss') or the dataset origin.",
    )
    elevation_mask_deg: float = Field(10.0, ge=0.0, lt=90.0, description="For the visible-satellite count.")
    calibration_start: str = Field(
        "first-estimate",
        pattern="^(first-estimate|prior)$",
        description="Wheel scale and gyro bias before their first online estimate: that first estimate "
        "('first-estimate', for logs processed after the drive) or the prior scale 1 and bias 0 "
        "('prior', strictly causal). In a canyon the first accepted conventional fix can come tens of "
        "seconds into the drive, and a 3 % scale error over that stretch is metres.",
    )
    # a NaN or infinite offset would turn every stamp it is taken off into NaN
    can_time_offset: Annotated[float, Field(allow_inf_nan=False)] | Literal["estimate"] = Field(
        0.0,
        description="How late can.csv's stamps run against GPS time, s, taken off them before any method "
        "runs; 'estimate': the offset estimated from the yaw rate against the Doppler headings in the "
        "turns (dr_fg.can_timing), taken off where it is significant. Every run reports the estimate.",
    )
    camera_time_offset: Annotated[float, Field(allow_inf_nan=False)] | Literal["estimate"] = Field(
        0.0,
        description="How late camera/frames.csv's stamps run against the CAN log's (GPS) time, s, taken "
        "off them before any method runs; 'estimate': the lag at which the turns the images show match "
        "the gyro's (dr_fg.camera_timing, a front-end pass over the frames before the camera methods), "
        "taken off where it is 10 ms or more. Every camera method checks the frames' clock and stops where "
        "they run a second or more off; metrics.json gives the lag found (camera_clock).",
    )
    receiver_track: Literal["fixes", "dead-reckoning"] = Field(
        "fixes",
        description="Receiver positions for the line of sight: 'fixes', the robust track through the "
        "single-point fixes; 'dead-reckoning', a first imu+gps-tc pass moved onto the fixes by a robust "
        "offset over 600 s windows, then shifted by the pseudoranges (dr_fg.receiver_track), on which "
        "every GNSS product is computed again before the methods run. Beyond the paper, off by default "
        "(README, Methods: the figures).",
    )
    exclude_long_pseudoranges: bool = Field(
        False,
        description="With receiver_track = 'dead-reckoning': leave out of the TC heading and the joint "
        "graph every Doppler whose pseudorange is more than 2 sigma longer than the shifted track and its "
        "epoch's clock give (a reflection only lengthens a range), counted in metrics.json. The "
        "conventional velocity keeps them (its own residual test). Beyond the paper, off by default.",
    )
    velocity: DopplerVelocityConfig = DopplerVelocityConfig()
    wheel_scale: WheelScaleConfig = WheelScaleConfig()
    gyro_bias: GyroBiasConfig = GyroBiasConfig()
    conventional: staged.ConventionalHeadingConfig = staged.ConventionalHeadingConfig()
    tc: TcHeadingConfig = TcHeadingConfig()
    correction: CorrectionConfig = CorrectionConfig()
    vo: VoConfig = VoConfig()
    graph: JointConfig = JointConfig()

    @classmethod
    def build(cls, **values) -> RunConfig:
        """Validate ``values``, turning faults into one-line :class:`ConfigError`."""
        try:
            cfg = cls(**values)
        except ValidationError as exc:
            faults = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())
            raise ConfigError(f"run configuration: {faults}") from None
        if ALL in cfg.methods and cfg.methods != (ALL,):
            raise ConfigError(f"methods: '{ALL}' stands alone, got {', '.join(cfg.methods)}")
        if cfg.exclude_long_pseudoranges and cfg.receiver_track != "dead-reckoning":
            raise ConfigError(
                'exclude_long_pseudoranges needs receiver_track = "dead-reckoning": the fixes\' track is '
                "tens of metres off in a canyon, too far to tell a long pseudorange"
            )
        unknown = [m for m in cfg.methods if m not in METHODS and m != ALL]
        if unknown:
            raise ConfigError(f"unknown method(s) {', '.join(unknown)}; known: {', '.join(METHODS)}")
        return cfg


@dataclass(frozen=True)
class Calibration:
    """Wheel-scale, gyro-bias and gyro scale-correction series at the CAN times, with where they came
    from: ``true speed = wheel_scale * wheel speed``, ``true rate = (1 + gyro_scale_correction) *
    (yaw rate - gyro_bias_radps)``, held at 0 where ``standstill`` (bool) says the car stands."""

    wheel_scale: np.ndarray
    gyro_bias_radps: np.ndarray
    gyro_scale_correction: np.ndarray
    standstill: np.ndarray
    diagnostics: dict


@dataclass
class RunContext:
    """What the methods share: the drive, its GNSS products, calibration, TC heading and VO.

    Expensive parts are computed on first use, so a run of ``imu+gps-tc`` alone never runs the VO.
    """

    drive: Drive
    config: RunConfig
    gnss: GnssProducts
    progress: Progress | None = None
    _cache: dict = field(default_factory=dict)

    @property
    def t_can_s(self) -> np.ndarray:
        return self.drive.can.t_s

    def initial_position_enu_m(self) -> np.ndarray:
        """The start position: the first GNSS fix in ENU, or the origin (zero)."""
        if self.config.initial_position == "origin":
            return np.zeros(3)
        return self.gnss.rx.first_fix_enu_m(self.drive.origin)

    def calibration(self) -> Calibration:
        """The paper's calibration, its wheel scale refined by TC passes where ``[wheel_scale]
        refine_with_tc`` asks for it."""
        if "calibration" not in self._cache:
            cal = calibrate(self.drive, self.gnss, self.config)
            if self.config.wheel_scale.refine_with_tc:
                cal, tc = refined_by_tc(cal, self)
                if tc is not None:  # the last pass ran on the final calibration: the methods' TC heading
                    self._cache["tc"] = tc
            self._cache["calibration"] = cal
        return self._cache["calibration"]

    def calibrated_can(self) -> tuple[np.ndarray, np.ndarray]:
        """Wheel speed (m/s) and yaw rate (rad/s) at the CAN times, corrected by the calibration."""
        return calibrated_can(self.drive.can, self.calibration())

    def tc(self) -> TcHeadingResult:
        if "tc" not in self._cache:
            self._cache["tc"] = run_tc_heading(self, *self.calibrated_can())
        return self._cache["tc"]

    def conventional_fixes(self):
        """Conventional Doppler headings of the body that pass the acceptance tests (the same set
        calibrates), turned from the antenna's course by the calibrated yaw rate."""
        return accepted_conventional(self.drive, self.gnss, self.config, self.calibrated_can()[1])[0]

    def camera_clock(self, image: ImageYaw) -> CameraClockLag:
        """The frames' clock against the CAN's from the images' turns (:func:`camera_clock_lag`, against
        the calibrated yaw rate); raises :class:`DataError`, naming camera/frames.csv, where the frames
        clearly run a second or more off (:func:`check_camera_clock`). The first camera method's is kept
        (the VO and the joint graph track the same frames)."""
        if "camera_clock" not in self._cache:
            lag = camera_clock_lag(image, self.t_can_s, self.calibrated_can()[1])
            check_camera_clock(lag, self.drive.camera.source)
            self._cache["camera_clock"] = lag
        return self._cache["camera_clock"]

    def vo(self):
        if "vo" not in self._cache:
            self._cache["vo"] = run_visual_odometry(self)
        return self._cache["vo"]

    def vo_trajectory(self) -> Trajectory:
        res = self.vo()
        return Trajectory(res.t_s, res.p_enu_m, res.R_enu_body)


def accepted_conventional(drive: Drive, gnss: GnssProducts, config: RunConfig, yaw_rate_radps: np.ndarray):
    """The conventional Doppler fixes as body headings with the run's acceptance applied.

    A fix measures the antenna's velocity; with the yaw rate at the CAN times (rad/s) and the drive's
    lever arm it gives the body origin's speed and heading (:func:`dr_fg.antenna.body_motion`). A fix
    whose antenna speed no forward travel explains counts as invalid.

    Returns
    -------
    ``(HeadingFixes, FixQuality, body speed (E,) m/s, valid (E,) bool)``: the headings are not wrapped
    (the course less the offset), and the acceptance tests judge the antenna's own velocity.
    """
    v = gnss.velocity
    w = np.interp(v.t_gps_s, drive.can.t_s, yaw_rate_radps)
    speed, heading = body_motion(v.speed_mps, v.heading_rad, w, drive.antenna_lever_arm_m)
    valid = v.valid & np.isfinite(speed)
    quality = staged.velocity_quality(v, gnss.R_ecef_enu)
    fixes = staged.conventional_fixes(
        v.t_gps_s, heading, v.speed_mps, valid, config=config.conventional, quality=quality
    )
    return fixes, quality, speed, valid


def _finite(x: float):
    """JSON-ready: None for NaN or inf."""
    return float(x) if np.isfinite(x) else None


def reference_series(fixes: HeadingFixes, body_speed_mps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body speed (m/s) and heading (rad) of the usable conventional fixes at every epoch, NaN elsewhere:
    the references of the calibration and of the CAN checks."""
    use = fixes.usable()
    return np.where(use, body_speed_mps, np.nan), np.where(use, fixes.heading_rad, np.nan)


def can_checks(drive: Drive, gnss: GnssProducts, config: RunConfig) -> tuple[CanUnits, CanTimeOffset]:
    """The CAN log as written against the conventional Doppler fixes: its clock (raises DataError, naming
    can.csv, where its stamps run seconds off GPS time beyond a numeric ``can_time_offset``,
    :func:`dr_fg.can_timing.check_can_clock`), its units and signs against the accepted fixes
    (:mod:`dr_fg.can_units`; raises for a negated or deg/s yaw rate or a km/h wheel speed) and how late
    its stamps run (:func:`dr_fg.can_timing.estimate_can_time_offset`)."""
    can = drive.can
    where = str(can.source) if can.source is not None else "can.csv"
    v = gnss.velocity
    offset = 0.0 if config.can_time_offset == "estimate" else float(config.can_time_offset)
    doppler_speed = np.where(v.valid, v.speed_mps, np.nan)
    check_can_clock(can_clock_lag(can.t_s - offset, can.wheel_speed_mps, v.t_gps_s, doppler_speed), where)
    fixes, _, body_speed, _ = accepted_conventional(drive, gnss, config, can.yaw_rate_radps)
    speed, heading = reference_series(fixes, body_speed)
    units = can_unit_ratios(can.t_s, can.wheel_speed_mps, can.yaw_rate_radps, fixes.t_s, speed, heading)
    check_can_units(units, where)
    return units, estimate_can_time_offset(can.t_s, can.yaw_rate_radps, fixes.t_s, heading)


def applied_can_time_offset(timing: CanTimeOffset, config: RunConfig) -> float:
    """The offset taken off the CAN stamps, s: the configured one, or with 'estimate' the estimate where
    it is significant (else 0)."""
    if config.can_time_offset != "estimate":
        return float(config.can_time_offset)
    return timing.offset_s if timing.significant() else 0.0


def uses_camera(drive: Drive, config: RunConfig) -> bool:
    """Whether a run of ``config.methods`` on ``drive`` reads its camera images."""
    joint = ("joint", "joint-batch") if config.graph.camera.enabled else ()
    return drive.camera is not None and bool({*CAMERA_METHODS, *joint} & set(config.methods))


def estimated_camera_offset(ctx: RunContext) -> tuple[float, dict]:
    """``camera_time_offset = 'estimate'``: the lag of the frame stamps at which the turns the images
    show match the calibrated gyro's (:func:`dr_fg.camera_timing.camera_clock_lag` over a front-end
    pass, :func:`dr_fg.camera_timing.image_yaw`), to take off where it is significant
    (:meth:`~dr_fg.camera_timing.CameraClockLag.significant`, else 0), and the estimate, JSON-ready.
    A lag of a second or more is a clock in another time system, not a latency: it stops the run as
    the check does."""
    report = None if ctx.progress is None else (lambda i, n: ctx.progress("camera clock", i, n))
    lag = ctx.camera_clock(image_yaw(ctx.drive.camera, ctx.config.vo.frontend, report))
    return (lag.lag_s if lag.significant() else 0.0), lag.as_dict()


def can_shifted(drive: Drive, offset_s: float) -> Drive:
    """The drive with ``offset_s`` taken off its CAN stamps (the drive itself where it is 0)."""
    if offset_s == 0.0:
        return drive
    return replace(drive, can=replace(drive.can, t_s=drive.can.t_s - offset_s))


def frames_shifted(drive: Drive, camera_s: float) -> tuple[Drive, int]:
    """The drive with ``camera_s`` taken off its frame stamps, and how many frames that moved out of
    the CAN log's span, which are left out (a latency taken off moves the first or last frames of a
    log stamped from the same start past its ends). Frames outside it before stay, for the VO's
    check to name."""
    if camera_s == 0.0 or drive.camera is None:
        return drive, 0
    cam, t_can = drive.camera, drive.can.t_s
    t = cam.t_s - camera_s
    inside_before = (cam.t_s >= t_can[0]) & (cam.t_s <= t_can[-1])
    keep = ~inside_before | ((t >= t_can[0]) & (t <= t_can[-1]))
    files = tuple(f for f, k in zip(cam.files, keep, strict=True) if k)
    shifted = replace(cam, t_s=t[keep], files=files)
    return replace(drive, camera=shifted), int(np.count_nonzero(~keep))


def can_gap_metrics(drive: Drive) -> dict:
    """The ``can_gaps`` entry of metrics.json: the CAN log's gaps (:meth:`CanLog.gaps`), across which
    every method interpolates the wheel speed and yaw rate."""
    gaps = drive.can.gaps()
    width = gaps[:, 1] - gaps[:, 0]
    longest = int(np.argmax(width)) if width.size else None
    return {
        "threshold_s": drive.can.gap_threshold_s(),
        "count": int(width.size),
        "total_s": float(width.sum()),
        "longest_s": None if longest is None else float(width[longest]),
        "longest_start_t_s": None if longest is None else float(gaps[longest, 0]),
    }


def can_units_metrics(units: CanUnits) -> dict:
    """The ``can_units`` entry of metrics.json: the medians of the Doppler-to-CAN ratios and their counts."""
    return {
        "yaw_ratio": _finite(units.yaw_ratio),
        "yaw_pairs": int(units.yaw_ratios.size),
        "speed_ratio": _finite(units.speed_ratio),
        "speed_samples": int(units.speed_ratios.size),
    }


def can_timing_metrics(timing: CanTimeOffset, applied_s: float, can: CanLog) -> dict:
    """The ``can_timing`` entry of metrics.json (JSON-ready: no NaN or inf), with the lever-arm error
    that would look the same (:meth:`CanTimeOffset.lever_x_equivalent_m`)."""
    return {
        "estimated_offset_s": _finite(timing.offset_s),
        "estimated_sigma_s": _finite(timing.sigma_s),
        "significant": timing.significant(),
        "lever_x_equivalent_m": _finite(timing.lever_x_equivalent_m(can.t_s, can.wheel_speed_mps)),
        "turns": [
            {"t_s": float(t), "offset_s": float(d), "sigma_s": float(s)}
            for t, d, s in zip(timing.turn_t_s, timing.turn_offset_s, timing.turn_sigma_s, strict=True)
        ],
        "references_used": timing.n_used,
        "references_rejected": timing.n_rejected,
        "turns_skipped": timing.n_turns_skipped,
        "applied_offset_s": applied_s,
    }


def calibrate(drive: Drive, gnss: GnssProducts, config: RunConfig) -> Calibration:
    """Online wheel-scale and gyro-bias fits against the conventional Doppler speed and heading
    (paper 3.3, 3.4), evaluated at the CAN times. Only fixes that pass the conventional acceptance
    (redundancy, vertical speed, heading sigma) are references; the gyro bias also takes the stops
    (zero wheel speed). Before the first estimate, ``config.calibration_start`` applies. Where the
    references do not suffice, the scale stays 1 and the bias 0, and the diagnostics say so."""
    v, can = gnss.velocity, drive.can
    # The gyro bias is not known yet, so the lever arm's course offset takes the raw rate: a 0.6 deg/s
    # bias with the antenna 1.3 m ahead turns the references by 0.16 deg at 5 m/s (0.4 at 2 m/s).
    fixes, quality, body_speed, valid = accepted_conventional(drive, gnss, config, can.yaw_rate_radps)
    speed, heading = reference_series(fixes, body_speed)
    diagnostics: dict = {
        "reference_rejected": staged.rejection_counts(
            v.speed_mps, valid, config=config.conventional, quality=quality
        )
    }
    try:
        scale_fit = fit_wheel_scale(can.t_s, can.wheel_speed_mps, v.t_gps_s, speed, config=config.wheel_scale)
        min_n = config.wheel_scale.innovation_min_samples
        start = _start_value(config, scale_fit.scale_in_force, scale_fit.n_used_online, min_n, 1.0)
        scale = scale_fit.scale_at(can.t_s, start)
        diagnostics["wheel_scale"] = float(scale_fit.scale)
        diagnostics["wheel_scale_samples"] = scale_fit.n_used
        diagnostics["wheel_scale_rejected"] = scale_fit.n_rejected
        late = scale_fit.screening.late_innovation_rejections()
        diagnostics["wheel_scale_late_rejected"], diagnostics["wheel_scale_late_candidates"] = late
    except DataError as err:
        scale = np.ones_like(can.t_s)
        diagnostics["wheel_scale"] = f"not calibrated: {err}"
    try:
        bias_fit = fit_gyro_bias(
            can.t_s,
            can.yaw_rate_radps,
            v.t_gps_s,
            heading,
            ref_speed_mps=speed,
            wheel_speed_mps=can.wheel_speed_mps,
            config=config.gyro_bias,
        )
        min_n = config.gyro_bias.innovation_min_samples
        start = _start_value(config, bias_fit.bias_online, bias_fit.n_used_online, min_n, 0.0)
        bias = bias_fit.bias_at(can.t_s, start)
        k_start = _start_value(config, bias_fit.scale_correction_online, bias_fit.n_used_online, min_n, 0.0)
        gyro_scale = bias_fit.scale_correction_at(can.t_s, k_start)
        diagnostics["gyro_bias_radps"] = float(bias_fit.bias_radps)
        diagnostics["gyro_bias_sigma_radps"] = float(bias_fit.sigma_radps)
        diagnostics["gyro_scale_correction"] = float(gyro_scale[-1])
        diagnostics["gyro_scale_correction_sigma"] = float(bias_fit.scale_correction_sigma)
        diagnostics["gyro_bias_samples"] = bias_fit.n_used
        diagnostics["gyro_bias_standstill_samples"] = bias_fit.n_standstill
        diagnostics["gyro_bias_rejected"] = bias_fit.n_rejected
        late = bias_fit.screening.late_innovation_rejections()
        diagnostics["gyro_bias_late_rejected"], diagnostics["gyro_bias_late_candidates"] = late
    except DataError as err:
        bias, gyro_scale = np.zeros_like(can.t_s), np.zeros_like(can.t_s)
        diagnostics["gyro_bias_radps"] = f"not calibrated: {err}"
    rate = calibrated_yaw_rate(can.yaw_rate_radps, bias, gyro_scale)
    still = standstill_hold(can.t_s, can.wheel_speed_mps, rate, config.gyro_bias, can.gaps())
    diagnostics["standstill_held_s"] = float(np.sum(np.diff(can.t_s)[still[1:] & still[:-1]]))
    return Calibration(scale, bias, gyro_scale, still, diagnostics)


def _start_value(
    config: RunConfig, online: np.ndarray, n_used: np.ndarray, min_samples: int, prior: float
) -> float:
    """The calibration value before the first online estimate (``RunConfig.calibration_start``).

    With 'first-estimate' it is the first online estimate over at least ``min_samples`` accepted
    references (the fit's innovation test starts there), or the last one when none has that many: the
    estimate from the very first reference alone is whatever error that one sample had (simulated seed
    5: one Doppler speed 9 % off held the scale 9 % off for the first 21 s, 9.5 m in the first 100 m).
    """
    known = np.flatnonzero(np.isfinite(online))
    if config.calibration_start == "prior" or known.size == 0:
        return prior
    enough = known[n_used[known] >= min_samples]
    return float(online[enough[0] if enough.size else known[-1]])


def calibrated_can(can: CanLog, cal: Calibration) -> tuple[np.ndarray, np.ndarray]:
    """Wheel speed (m/s) and yaw rate (rad/s) at the CAN times, corrected by ``cal``."""
    return (
        can.wheel_speed_mps * cal.wheel_scale,
        calibrated_yaw_rate(
            can.yaw_rate_radps, cal.gyro_bias_radps, cal.gyro_scale_correction, standstill=cal.standstill
        ),
    )


def refined_by_tc(cal: Calibration, ctx: RunContext) -> tuple[Calibration, TcHeadingResult | None]:
    """``cal`` with its wheel scale refined by the accepted windows of ``[wheel_scale] tc_passes`` TC
    passes, each made with the scale the one before gave (:func:`dr_fg.staged.tc_scale.refine_wheel_scale`;
    a pass with too few windows ends them). The diagnostics keep the paper's final scale and give the
    refined one, the windows of its last pass and the passes made. Also returns the TC heading of a pass
    that refined nothing (it ran on the returned calibration, so the methods can take it), else None."""
    found = {"wheel_scale_tc": None, "wheel_scale_tc_windows": 0, "wheel_scale_tc_in_force_s": None}
    found["wheel_scale_tc_passes"] = 0
    unchanged = None
    for done in range(1, ctx.config.wheel_scale.tc_passes + 1):
        tc = run_tc_heading(ctx, *calibrated_can(ctx.drive.can, cal))
        ref = refine_wheel_scale(
            ctx.t_can_s,
            cal.wheel_scale,
            tc.t_gps_s,
            tc.speed_scale_error,
            tc.accepted,
            min_windows=ctx.config.wheel_scale.tc_min_windows,
        )
        if not np.isfinite(ref.final):
            found["wheel_scale_tc_windows"] = found["wheel_scale_tc_windows"] or ref.n_windows
            unchanged = tc
            break
        found = {
            "wheel_scale_tc": ref.final,
            "wheel_scale_tc_windows": ref.n_windows,
            "wheel_scale_tc_in_force_s": _finite(ref.t_in_force_s - ctx.t_can_s[0]),
            "wheel_scale_tc_passes": done,
        }
        cal = replace(cal, wheel_scale=ref.wheel_scale)
    return replace(cal, diagnostics=cal.diagnostics | found), unchanged


def run_tc_heading(ctx: RunContext, wheel: np.ndarray, yaw_rate: np.ndarray) -> TcHeadingResult:
    """The time-series TC heading (paper 3.5) at every GNSS epoch, from the calibrated wheel speed (m/s)
    and yaw rate (rad/s) at the CAN times."""
    g, can = ctx.gnss, ctx.drive.can
    speed = np.interp(g.t_gps_s, can.t_s, wheel)
    heading = gyro_heading_at(can.t_s, yaw_rate, g.t_gps_s)
    return tc_heading(
        g.t_gps_s,
        g.prr_mps,
        g.los_enu,
        g.los_dot_sat_vel_mps,
        g.sat_clock_drift_mps,
        speed,
        heading,
        g.obs.cn0_dbhz,
        g.el_rad,
        yaw_rate_radps=np.interp(g.t_gps_s, can.t_s, yaw_rate),
        lever_arm_body_m=ctx.drive.antenna_lever_arm_m,
        can_gap_s=time_in_gaps(can.gaps(), g.t_gps_s),
        config=ctx.config.tc,
    )


def tc_cn0_metrics(tc: TcHeadingResult, deficit_db: float) -> dict:
    """With ``[tc] nlos_cn0_deficit_db``: the signals the TC heading left out as too weak for their
    elevation, of those it could use, the last C/N0 template they were judged by and when the first came
    into force (s from the first GNSS epoch)."""
    n_out = int(tc.n_cn0_excluded.sum())
    n_all = n_out + int(tc.n_sats_epoch.sum())
    return {
        "deficit_db": deficit_db,
        "in_force_s": tc.cn0_in_force_s - float(tc.t_gps_s[0]),
        "n_signals_excluded": n_out,
        "n_signals": n_all,
        "template_el_deg": tc.cn0_template.el_deg.tolist(),
        "template_cn0_dbhz": tc.cn0_template.cn0_dbhz.tolist(),
    }


def run_visual_odometry(ctx: RunContext):
    """The monocular VO over the drive's camera, scaled by the calibrated wheel speed."""
    from dr_fg.vo.pipeline import run_vo

    if ctx.drive.camera is None:
        raise ConfigError(f"{ctx.drive.path}: the VO methods need camera/ images, and this drive has none")
    wheel, _ = ctx.calibrated_can()
    report = None if ctx.progress is None else (lambda i, n: ctx.progress("visual odometry", i, n))
    res = run_vo(ctx.drive.camera, ctx.drive.can.t_s, wheel, config=ctx.config.vo, progress=report)
    chain = ImageYawChain(ctx.drive.camera.calibration.T_body_camera[:3, :3])
    for tracks in res.tracks:
        chain.add(tracks)
    ctx.camera_clock(chain.result())  # the frames' clock, before anything is made of their poses
    return res


def _start_yaw(ctx: RunContext, rel: Trajectory, fixes) -> float:
    crab = removed_crab_rad(rel, ctx.config.correction)
    return staged.initial_yaw_rad(rel, fixes, crab_rad=crab)


def vo_statistics(ctx: RunContext) -> dict:
    """The VO's scalar tracking and back-end statistics (:func:`dr_fg.vo.pipeline.run_vo`), JSON-ready
    (NaN as None), and the camera mounting it found (:func:`dr_fg.frames.mounting_change`: the drive's
    ``T_body_camera`` turned by minus its crab angle)."""
    res = ctx.vo()
    out = {}
    for key, value in res.stats.items():
        if np.ndim(value) == 0:
            value = value.item() if isinstance(value, np.generic) else value
            out[key] = None if isinstance(value, float) and not np.isfinite(value) else value
    calibrated = np.asarray(ctx.drive.camera.calibration.T_body_camera, dtype=float)
    out.update(mounting_change(calibrated, res.T_body_camera))
    return out


def _method_vo(ctx: RunContext) -> staged.MethodResult:
    rel = ctx.vo_trajectory()
    yaw0 = _start_yaw(ctx, rel, ctx.tc().fixes())
    res = staged.vo(rel, p0_enu_m=ctx.initial_position_enu_m(), yaw0_rad=yaw0)
    return replace(res, diagnostics=vo_statistics(ctx))


def _method_vo_gps(ctx: RunContext) -> staged.MethodResult:
    rel, fixes = ctx.vo_trajectory(), ctx.conventional_fixes()
    return staged.vo_gps(
        rel,
        fixes,
        p0_enu_m=ctx.initial_position_enu_m(),
        yaw0_rad=_start_yaw(ctx, rel, fixes),
        config=ctx.config.correction,
    )


def _method_vo_gps_tc(ctx: RunContext) -> staged.MethodResult:
    rel, tc = ctx.vo_trajectory(), ctx.tc()
    return staged.vo_gps_tc(
        rel,
        tc,
        p0_enu_m=ctx.initial_position_enu_m(),
        yaw0_rad=_start_yaw(ctx, rel, tc.fixes()),
        config=ctx.config.correction,
    )


def _method_imu_gps_tc(ctx: RunContext) -> staged.MethodResult:
    t, tc = ctx.t_can_s, ctx.tc()
    wheel, yaw_rate = ctx.calibrated_can()
    # The dead reckoning's own heading change carries the first TC heading back to the start.
    rel = dead_reckon(t, wheel, yaw_rate, p0_enu_m=np.zeros(3), yaw0_rad=0.0)
    return staged.imu_gps_tc(
        t,
        wheel,
        yaw_rate,
        tc,
        p0_enu_m=ctx.initial_position_enu_m(),
        yaw0_rad=_start_yaw(ctx, rel, tc.fixes()),
        config=ctx.config.correction,
        restarts_t_s=ctx.drive.can.gaps()[:, 1],
    )


ALL = "all"
"""The method name that stands for every method the drive can run."""

CAMERA_METHODS = ("vo", "vo+gps", "vo+gps-tc")
"""Methods that need the drive's camera images (the joint methods run without them)."""


def dead_reckoned_products(drive: Drive, gnss: GnssProducts, config: RunConfig) -> tuple[GnssProducts, dict]:
    """The GNSS products computed again on a receiver track from a first ``imu+gps-tc`` pass
    (:mod:`dr_fg.receiver_track`: moved onto the fixes, then shifted by the pseudoranges), and what it
    did, JSON-ready. A drive whose first pass finds no heading, or whose receiver is static, keeps
    ``gnss``; the dict says why."""
    if gnss.rx.fix_ecef_m is None:
        return gnss, {"source": "fixes", "reason": "a static receiver (the file's APPROX POSITION)"}
    try:
        first = _method_imu_gps_tc(RunContext(drive, config, gnss)).trajectory
    except EstimationError as err:
        return gnss, {"source": "fixes", "reason": f"the first imu+gps-tc pass failed: {err}"}
    on_fixes, offset = dead_reckoned_positions(
        gnss.rx, gnss.t_gps_s, first, drive.origin, drive.antenna_lever_arm_m
    )
    report = {
        "source": "dead-reckoning",
        "offset_enu_m": _median_list(offset.offset_enu_m),
        "offset_spread_m": _spread(offset.offset_enu_m),
        "n_fixes": offset.n_fixes,
        "n_fixes_used": offset.n_used,
        "fix_distance_median_m": offset.median_distance_m,
    }
    try:
        rx, shift = pseudorange_shift(on_fixes, drive.gnss, drive.ephemerides, drive.origin)
    except DataError as err:
        rx, shift = on_fixes, None
        report["pseudorange_shift"] = {"reason": str(err)}
    else:
        report["pseudorange_shift"] = {
            "shift_enu_m": _median_list(shift.shift_enu_m),
            "shift_spread_m": _spread(shift.shift_enu_m),
            "n_pseudoranges": shift.n_pseudoranges,
            "n_inliers": shift.n_inliers,
            "n_windows": shift.n_windows,
            "n_windows_solved": shift.n_windows_solved,
        }
    moved = gnss_products(drive.gnss, drive.ephemerides, drive.origin, velocity_config=config.velocity, rx=rx)
    if config.exclude_long_pseudoranges and shift is None:
        report["long_pseudoranges"] = {"reason": "no pseudorange shift to judge them by"}
    elif config.exclude_long_pseudoranges:
        moved, report["long_pseudoranges"] = _without_long_pseudoranges(moved, shift.longer)
    before = np.linalg.norm(gnss.rx.pos_ecef_m - rx.pos_ecef_m, axis=1)
    report["change_median_m"] = float(np.median(before))
    report["change_max_m"] = float(before.max())
    return moved, report


def _without_long_pseudoranges(gnss: GnssProducts, longer: np.ndarray) -> tuple[GnssProducts, dict]:
    """``gnss`` with the Dopplers (``prr_mps``, which the TC heading and the joint graph read) of the
    signals whose pseudoranges are ``longer`` removed, and how many, JSON-ready."""
    measured = np.isfinite(gnss.prr_mps)
    out = longer & measured
    kept = replace(gnss, prr_mps=np.where(out, np.nan, gnss.prr_mps), long_pseudorange=out)
    return kept, {"n_dopplers_excluded": int(out.sum()), "n_dopplers": int(measured.sum())}


def _median_list(v: np.ndarray) -> list[float]:
    """The per-axis median of (N, 3) vectors, as a list."""
    return [float(c) for c in np.median(v, axis=0)]


def _spread(v: np.ndarray) -> float:
    """How far (N, 3) vectors stray from their per-axis median at most, m."""
    return float(np.linalg.norm(v - np.median(v, axis=0), axis=1).max())


def resolve_methods(requested: tuple[str, ...], drive: Drive) -> tuple[tuple[str, ...], dict[str, str]]:
    """The methods to run on ``drive`` and, for ``('all',)``, those left out with the reason.

    Named methods are returned as given (a VO method on a drive without images then fails with its
    own error); ``('all',)`` is every method the drive can run.
    """
    if requested != (ALL,):
        return requested, {}
    if drive.camera is not None:
        return tuple(METHODS), {}
    skipped = {m: "the drive has no camera images" for m in CAMERA_METHODS}
    skipped["joint-novo"] = "without camera images it is joint"
    return tuple(m for m in METHODS if m not in skipped), skipped


METHODS: dict[str, Callable[[RunContext], staged.MethodResult]] = {
    "vo": _method_vo,
    "vo+gps": _method_vo_gps,
    "imu+gps-tc": _method_imu_gps_tc,
    "vo+gps-tc": _method_vo_gps_tc,
    "joint": joint.method_joint,
    "joint-batch": joint.method_joint_batch,
    "joint-novo": joint.method_joint_novo,
}
"""Every method by its CLI name."""


@dataclass(frozen=True)
class RunOutput:
    """What a run produced: the folder, each method's result, the metrics and the timings (s)."""

    out_dir: Path
    results: dict[str, staged.MethodResult]
    metrics: dict
    timings_s: dict[str, float]


class Pipeline:
    """Load → GNSS products → methods → evaluation → results folder."""

    def __init__(self, drive_path: str | Path, config: RunConfig, progress: Progress | None = None) -> None:
        self.drive_path = Path(drive_path)
        self.config = config
        self.progress = progress
        self.timings_s: dict[str, float] = {}

    def run(self, out_root: str | Path) -> RunOutput:
        from dr_fg.io import load_drive, make_run_dir

        drive = self._timed("load", lambda: load_drive(self.drive_path))
        ctx, results, metrics = self.estimate(drive)
        out_dir = make_run_dir(out_root)
        self._write(out_dir, ctx, results, metrics)
        return RunOutput(out_dir, results, metrics, dict(self.timings_s))

    def estimate(self, drive: Drive) -> tuple[RunContext, dict[str, staged.MethodResult], dict]:
        """GNSS products, CAN checks, the configured methods (``all`` resolved against the drive, which
        leaves ``self.config`` naming the methods run) and their evaluation on a loaded drive, with no
        file I/O: the run's context, each method's result and the metrics ``metrics.json`` holds.
        A drive built by hand is checked as the loader checks one (:meth:`Drive.check`)."""
        drive.check()
        gnss = self._timed(
            "gnss",
            lambda: gnss_products(
                drive.gnss, drive.ephemerides, drive.origin, velocity_config=self.config.velocity
            ),
        )
        methods, skipped = resolve_methods(self.config.methods, drive)
        # from here on the config is the one run: run.toml names the methods that ran
        self.config = self.config.model_copy(update={"methods": methods})
        units, timing = self._timed("can checks", lambda: can_checks(drive, gnss, self.config))
        applied = applied_can_time_offset(timing, self.config)
        logged_can, drive = drive.can, can_shifted(drive, applied)
        track = None
        if self.config.receiver_track == "dead-reckoning":
            gnss, track = self._timed(
                "receiver track", lambda: dead_reckoned_products(drive, gnss, self.config)
            )
        camera_s, camera_estimate = self.config.camera_time_offset, None
        if camera_s == "estimate":
            camera_s = 0.0
            if uses_camera(drive, self.config):
                camera_s, camera_estimate = self._timed(
                    "camera clock",
                    lambda: estimated_camera_offset(RunContext(drive, self.config, gnss, self.progress)),
                )
        drive, n_frames_left_out = frames_shifted(drive, camera_s)
        ctx = RunContext(drive, self.config, gnss, self.progress)
        results = {m: self._timed(m, lambda m=m: METHODS[m](ctx)) for m in methods}
        metrics = self._evaluate(ctx, results)
        if track is not None:
            metrics["receiver_track"] = track
        metrics["skipped_methods"] = skipped
        metrics["can_timing"] = can_timing_metrics(timing, applied, logged_can)
        if "camera_clock" in ctx._cache:
            metrics["camera_clock"] = {
                **ctx._cache["camera_clock"].as_dict(),
                "applied_offset_s": camera_s,
                "n_frames_left_out": n_frames_left_out,
                "estimate": camera_estimate,
            }
        metrics["can_gaps"] = can_gap_metrics(drive)
        metrics["gnss_records_not_read"] = dict(drive.gnss.records_not_read)
        metrics["doppler_fit"] = gnss.doppler_fit.as_dict()
        metrics["can_units"] = can_units_metrics(units)
        return ctx, results, metrics

    def _timed(self, name: str, fn):
        t0 = time.perf_counter()
        try:
            return fn()
        finally:
            self.timings_s[name] = time.perf_counter() - t0

    def _evaluate(self, ctx: RunContext, results: dict[str, staged.MethodResult]) -> dict:
        drive = ctx.drive
        metrics: dict = {
            "drive": {"name": drive.name, "path": str(drive.path.resolve())},
            "methods": {},
            "diagnostics": {m: r.diagnostics for m, r in results.items()},
        }
        if "calibration" in ctx._cache:
            metrics["calibration"] = ctx.calibration().diagnostics
        n_visible = ctx.gnss.n_visible(self.config.elevation_mask_deg)
        metrics["availability"] = {"conventional": availability(ctx.conventional_fixes().usable(), n_visible)}
        if "tc" in ctx._cache:
            metrics["availability"]["tc"] = availability(ctx.tc().accepted, n_visible)
            metrics["tc_reasons"] = ctx.tc().reason_counts()
            if ctx.tc().cn0_template is not None:
                metrics["tc_cn0"] = tc_cn0_metrics(ctx.tc(), self.config.tc.nlos_cn0_deficit_db)
        if drive.reference is None:
            return metrics
        ref = reference_trajectory(drive.reference)
        metrics["drive"]["reference_path_length_m"] = float(ref.path_length_m)
        for name, res in results.items():
            try:
                metrics["methods"][name] = evaluate_trajectory(res.trajectory, ref)
                if res.filtered is not None:
                    metrics["methods"][name]["filtered"] = evaluate_trajectory(res.filtered, ref)
            except DrFgError as err:
                metrics["methods"][name] = {"error": str(err)}
        return metrics

    def _write(self, out_dir: Path, ctx: RunContext, results, metrics) -> None:
        from dr_fg.io.results import write_json, write_run_arrays, write_toml, write_tum

        for name, res in results.items():
            tr = res.trajectory
            write_tum(out_dir / f"trajectory_{name}.tum", tr.t_s, tr.p_enu_m, tr.R_enu_body)
            if res.filtered is not None:
                f = res.filtered
                write_tum(out_dir / f"trajectory_{name}-filtered.tum", f.t_s, f.p_enu_m, f.R_enu_body)
        write_json(out_dir / "metrics.json", metrics)
        write_toml(
            out_dir / "run.toml",
            {
                "dr_fg_version": __version__,
                "drive": {"path": str(ctx.drive.path.resolve()), "name": ctx.drive.name},
                "timings_s": self.timings_s,
                "config": self.config.model_dump(mode="json"),
            },
        )
        write_run_arrays(out_dir, run_arrays(ctx))


def run_arrays(ctx: RunContext) -> dict[str, dict[str, np.ndarray]]:
    """The per-epoch series a results folder keeps for plots and the viewer: file stem -> arrays."""
    g, v, conv = ctx.gnss, ctx.gnss.velocity, ctx.conventional_fixes()
    gnss = {
        "t_gps_s": g.t_gps_s,
        "prn": g.obs.prn,
        "el_rad": g.el_rad,
        "az_rad": g.az_rad,
        "n_visible": g.n_visible(ctx.config.elevation_mask_deg),
        "conv_used": v.used & v.valid[:, None],
        "conv_excluded": v.excluded,
        "conv_valid": conv.usable(),
        "conv_heading_rad": conv.heading_rad,
        "rx_enu_m": ecef_to_enu(g.rx.pos_ecef_m, ctx.drive.origin),
        "rx_source": g.rx.source,
    }
    if g.long_pseudorange is not None:
        gnss["long_pseudorange"] = g.long_pseudorange
    out = {"gnss": gnss}
    if "tc" in ctx._cache:
        tc = ctx.tc()
        gnss.update(
            tc_accepted=tc.accepted,
            tc_heading_rad=tc.heading_rad,
            tc_sigma_rad=tc.sigma_rad,
            tc_reason=tc.reason,
            tc_speed_scale_error=tc.speed_scale_error,
            tc_used=tc.used,
            tc_excluded=tc.excluded,
        )
        if tc.cn0_template is not None:
            gnss["tc_cn0_excluded"] = tc.cn0_excluded
    if "calibration" in ctx._cache:
        cal = ctx.calibration()
        out["states_calibration"] = {
            "t_s": ctx.t_can_s,
            "wheel_scale": cal.wheel_scale,
            "gyro_bias_radps": cal.gyro_bias_radps,
            "gyro_scale_correction": cal.gyro_scale_correction,
        }
    if "vo" in ctx._cache:
        res = ctx.vo()
        tracks = res.tracks
        out["vo_tracks"] = {
            "frame_t_s": res.t_s,
            "frame_index": np.repeat(np.arange(len(tracks)), [len(tr.ids) for tr in tracks]),
            "track_id": np.concatenate([np.zeros(0, int), *(tr.ids for tr in tracks)]),
            "uv_px": np.concatenate([np.zeros((0, 2)), *(tr.px for tr in tracks)]),
            "inlier": np.concatenate([np.zeros(0, bool), *(tr.inlier for tr in tracks)]),
        }
    joint_arrays = ctx._cache.get(joint.ARRAYS_KEY, {})
    for name, arrays in joint_arrays.items():
        out[f"states_{name}"] = arrays["states"]
    first = next((m for m in joint.METHOD_NAMES if m in joint_arrays), None)
    if first is not None:
        gnss["joint_rejected"] = joint_arrays[first]["rejected"]
    return out
