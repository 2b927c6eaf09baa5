"""Configuration of the joint factor graph: noise models, priors, the online smoother and the batch.

Every default is stated and explained on its field. Sigmas are one standard deviation in the unit the
name carries; ``..._per_sqrt_s`` sigmas are random-walk intensities (sigma over an interval dt is
``intensity * sqrt(dt)``).
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


class DopplerConfig(_Frozen):
    """Stacked pseudorange-rate factor of each GNSS epoch and its robust weighting."""

    elevation_mask_deg: float = Field(10.0, ge=-90.0, lt=90.0, description="Lower satellites are not used.")
    min_cn0_dbhz: float = Field(20.0, description="Weaker signals are not used.")
    sigma_floor_mps: float = Field(0.05, gt=0.0, description="Noise floor of a pseudorange rate, m/s.")
    cn0_coeff_m2hz_ps2: float = Field(
        10.0, ge=0.0, description="C/N0 term of the variance: ``coeff * 10^(-cn0/10)`` (m/s)^2."
    )
    sigma_speed_mps: float = Field(
        0.05,
        ge=0.0,
        description="Wheel-speed error seen along the horizontal line of sight: ``(s cos el)^2``.",
    )
    kernel: Literal["cauchy", "huber"] = Field(
        "cauchy",
        description="M-estimator acting on each satellite's whitened residual. Cauchy down-weights NLOS "
        "errors of many sigmas almost to nothing; Huber keeps a linear pull.",
    )
    kernel_k: float = Field(
        0.5,
        gt=0.0,
        description="Kernel width on the whitened residual. Narrow: in a street canyon most NLOS "
        "pseudorange rates are off by a few tenths of a m/s, which a width of several sigma would let "
        "bias the heading (measured on simulated Shinjuku drives: k = 0.5 halves the error per 100 m "
        "of k = 2).",
    )
    rejection_sigma: float = Field(
        3.0,
        gt=0.0,
        description="A measurement counts as rejected (NLOS) when its robust weight at the final states is "
        "below the kernel's weight at this whitened residual.",
    )


class MotionConfig(_Frozen):
    """Wheel-speed, gyro-propagation, standstill and random-walk factors between consecutive nodes."""

    wheel_forward_sigma_m: float = Field(0.002, gt=0.0, description="Wheel distance noise floor, m.")
    wheel_forward_ratio: float = Field(
        0.002, ge=0.0, description="Wheel distance noise as a fraction of the distance between nodes."
    )
    wheel_lateral_sigma_m: float = Field(
        0.01, gt=0.0, description="Non-holonomic constraint: lateral body displacement between nodes, m."
    )
    wheel_vertical_sigma_m: float = Field(0.01, gt=0.0, description="... and vertical body displacement, m.")
    gyro_yaw_sigma_rad_per_sqrt_s: float = Field(
        3e-4, gt=0.0, description="Integrated yaw-rate noise (angle random walk), rad/sqrt(s)."
    )
    gyro_yaw_sigma_floor_rad: float = Field(
        2e-4, gt=0.0, description="Yaw-change noise floor (CAN resolution, sample timing), rad."
    )
    roll_pitch_sigma_rad_per_sqrt_s: float = Field(
        0.005, gt=0.0, description="Roll and pitch change between nodes, held loosely, rad/sqrt(s)."
    )
    standstill: bool = Field(
        True,
        description="Where the wheels stand still between two nodes, the pose is held between them (instead "
        "of the wheel factor), so the gyro factor measures the gyro's own bias.",
    )
    gap_yaw_rate_sigma_radps: float = Field(
        0.3,
        gt=0.0,
        description="Over a gap in the CAN log the wheel and gyro factors only interpolate; their yaw "
        "change gets this much sigma per second of gap (a car's turn rate), rad/s, and the lateral "
        "displacement half of it times the distance.",
    )
    gap_speed_sigma_mps: float = Field(
        1.0, gt=0.0, description="... and the wheel distance this much per second of gap, m/s."
    )
    standstill_rotation_sigma_rad: float = Field(2e-4, gt=0.0, description="Standstill attitude change.")
    standstill_translation_sigma_m: float = Field(1e-3, gt=0.0, description="Standstill position change.")
    segment_s: float = Field(
        1.0,
        gt=0.0,
        description="The slowly varying states (wheel scale, gyro bias and scale, drift slope) are one "
        "state per segment of this length, shared by the nodes in it, with a random walk between "
        "segments. Per-node random walks at 20 Hz would be stiffer than iSAM2's Cholesky factorisation "
        "tolerates next to the loose priors.",
    )
    scale_walk_per_sqrt_s: float = Field(1e-4, gt=0.0, description="Wheel-scale random walk, 1/sqrt(s).")
    bias_walk_radps_per_sqrt_s: float = Field(
        5e-5, gt=0.0, description="Gyro-bias random walk, rad/s/sqrt(s)."
    )
    gyro_scale_walk_per_sqrt_s: float = Field(
        1e-5, gt=0.0, description="Gyro scale-correction random walk, 1/sqrt(s)."
    )
    drift_noise_mps_per_sqrt_s: float = Field(
        0.01, gt=0.0, description="Clock-drift process noise about the linear model, m/s/sqrt(s)."
    )
    slope_walk_mps2_per_sqrt_s: float = Field(
        0.002, gt=0.0, description="Clock drift-slope random walk, m/s^2/sqrt(s)."
    )


class PriorConfig(_Frozen):
    """Priors on the first node: the initial position, a loose heading, a level body, S ~ 1, B ~ 0."""

    position_sigma_m: float = Field(
        1.0,
        gt=0.0,
        description="Around the first GNSS fix, m. Nothing else observes the absolute position, so this "
        "only weights the gauge; a loose value next to the tight motion factors would make Cholesky "
        "report the window indeterminate.",
    )
    heading_sigma_deg: float = Field(10.0, gt=0.0, description="Around the initial heading guess.")
    roll_pitch_sigma_deg: float = Field(2.0, gt=0.0, description="Around a level body.")
    scale_sigma: float = Field(0.05, gt=0.0, description="Wheel scale around 1.")
    bias_sigma_radps: float = Field(0.01, gt=0.0, description="Gyro bias around 0, rad/s.")
    gyro_scale_sigma: float = Field(
        0.02,
        gt=0.0,
        description="Gyro scale-factor correction around 0 (automotive yaw-rate sensors are within a "
        "few per cent). Only turns observe it; on a straight drive it stays at its prior.",
    )
    drift_sigma_mps: float = Field(5.0, gt=0.0, description="Clock drift around the initial estimate, m/s.")
    slope_sigma_mps2: float = Field(0.05, gt=0.0, description="Drift slope around 0, m/s^2.")


class HeadingInitConfig(_Frozen):
    """The initial heading: a robust grid search over the first window with motion (no reference read)."""

    moving_time_s: float = Field(
        6.0, gt=0.0, description="The window ends once the vehicle has moved this long above min_speed."
    )
    max_window_s: float = Field(20.0, gt=0.0, description="Oldest epochs beyond this span are left out.")
    min_speed_mps: float = Field(2.0, ge=0.0, description="Epochs below this speed count as not moving.")
    grid_step_deg: float = Field(1.0, gt=0.0, le=10.0, description="Heading grid over the full circle.")
    irls_iterations: int = Field(6, ge=1, description="Reweighting steps of the clock fit per grid heading.")
    after_gaps: bool = Field(
        True,
        description="After each CAN gap of at least after_gap_min_s, the first node's initial value takes "
        "the heading the same search finds in the window after the gap. Across a gap the gyro only "
        "interpolates; through a turn the propagated heading can be tens of degrees off, and the robust "
        "Doppler factors would then reject the measurements that could correct it.",
    )
    after_gap_min_s: float = Field(1.0, gt=0.0, description="The shortest gap after which it does so, s.")


class CameraConfig(_Frozen):
    """Landmarks: projection factors on keyframe poses, their initialisation and culling."""

    enabled: bool = Field(True, description="Use the camera (False gives the joint graph without VO).")
    pixel_sigma_px: float = Field(
        2.0,
        gt=0.0,
        description="Reprojection noise, pixels. The tracker's errors are near 0.3 px but correlated along "
        "a track, so the independent-noise model is inflated (2 px measured better than 1 px on simulated "
        "drives).",
    )
    huber_k: float = Field(1.345, gt=0.0, description="Huber threshold on the whitened reprojection error.")
    min_observations: int = Field(
        3, ge=2, description="Keyframes that must see a track before it becomes a landmark."
    )
    min_parallax_deg: float = Field(
        1.0, gt=0.0, description="Smallest ray angle between the first and last observation to triangulate."
    )
    max_reprojection_px: float = Field(
        3.0, gt=0.0, description="Triangulations and new observations reprojecting worse are culled."
    )
    gate_reprojection_px: float = Field(
        6.0,
        gt=0.0,
        description="A new observation of a landmark is added only if the landmark reprojects within "
        "this at the keyframe's predicted pose (dead-reckoned, so looser than max_reprojection_px).",
    )
    min_depth_m: float = Field(1.0, gt=0.0, description="Landmarks closer to a camera are culled, m.")
    max_depth_m: float = Field(200.0, gt=0.0, description="Landmarks further away are culled, m.")
    range_prior_ratio: float = Field(
        0.5,
        gt=0.0,
        description="A weak prior on each landmark's range from the keyframe that created it, with this "
        "sigma relative to the range: a landmark seen with little parallax is barely observed along its "
        "ray, and the prior keeps that direction from making the smoother's Cholesky factorisation "
        "indeterminate. Being relative to a pose it anchors nothing in the world frame.",
    )
    max_landmarks_per_keyframe: int = Field(
        120, ge=1, description="New landmarks per keyframe at most (the best observed tracks first)."
    )
    estimate_extrinsic: bool = Field(
        True,
        description="Estimate the body-to-camera mounting (one Pose3 state shared by every observation, "
        "with a prior at the dataset's T_body_camera) instead of holding it fixed. The wheel factors hold "
        "the travel along body x, so with the mounting held fixed a camera mounted 1 deg off in yaw "
        "pulls the trajectory sideways (demo drive's images: joint 0.716 m per 100 m against 0.059).",
    )
    extrinsic_rotation_sigma_deg: float = Field(
        2.0,
        gt=0.0,
        description="Prior sigma of the mounting's rotation about each axis, deg. Its yaw is observed "
        "against the wheel factors' travel along body x and its pitch against the Doppler's vertical "
        "velocity (a 1 deg pitch error was found); its roll only the prior holds (it wandered by up to "
        "0.3 deg on exactly mounted cameras, with no effect on the horizontal error).",
    )
    extrinsic_translation_sigma_m: float = Field(
        0.02,
        gt=0.0,
        description="Prior sigma of the mounting's lever arm, m per axis (barely observable from a "
        "forward camera: the prior holds it near the dataset's value).",
    )
    estimate_focal_length: bool = Field(
        False,
        description="Estimate the camera's focal length (one Cal3_S2 state K(0) shared by every "
        "observation, with a prior at dataset.toml's: fx and fy scaled together, the aspect ratio, skew "
        "and principal point held by a tight prior). "
        "A focal length off by e scales every turn the landmarks see by about 1 / (1 + e), against the "
        "gyro's turn. Needs estimate_extrinsic.",
    )
    focal_length_sigma_ratio: float = Field(
        0.02,
        gt=0.0,
        lt=0.5,
        description="Prior sigma of the focal length's scale (fx and fy together), relative.",
    )

    @model_validator(mode="after")
    def _focal_needs_mounting(self) -> CameraConfig:
        if self.estimate_focal_length and not self.estimate_extrinsic:
            raise ValueError("estimate_focal_length needs estimate_extrinsic (one factor takes both states)")
        return self


class SmootherConfig(_Frozen):
    """The online fixed-lag smoother (iSAM2)."""

    lag_s: float = Field(4.0, gt=0.0, description="States older than this are marginalised, s.")
    marginalize_every_s: float = Field(
        1.0,
        gt=0.0,
        description="States leave the window in batches this often (timestamps are rounded down to it): "
        "each marginalisation re-eliminates most of the window, so doing it once per batch instead of at "
        "every epoch keeps the updates in between cheap. The window holds between lag_s and "
        "lag_s + marginalize_every_s.",
    )
    relinearize_rotation_rad: float = Field(
        0.005,
        gt=0.0,
        description="iSAM2 relinearises a pose whose attitude moved more than this since its linearisation "
        "(the Doppler, wheel and gyro factors are nonlinear in the attitude).",
    )
    relinearize_position_m: float = Field(
        0.5, gt=0.0, description="... or whose position moved more (the factors are linear in position)."
    )
    relinearize_scale: float = Field(0.005, gt=0.0, description="... a wheel scale that moved more.")
    relinearize_drift_mps: float = Field(
        0.05, gt=0.0, description="... a clock drift that moved more (the robust weights depend on it)."
    )
    relinearize_landmark_m: float = Field(
        0.5,
        gt=0.0,
        description="... a landmark that moved more (the projection factors of a landmark tens of "
        "metres away barely change with it).",
    )
    relinearize_intrinsics_px: float = Field(
        0.5,
        gt=0.0,
        description="... or camera intrinsics (estimate_focal_length) that moved more, px (0.07 % of "
        "fx = 686 px).",
    )
    relinearize_skip: int = Field(
        10,
        ge=1,
        description="iSAM2 checks relinearisation every this many updates (0.5 s at 20 Hz). Measured on "
        "the demo drive with landmarks: 10 instead of 1 cuts the median update from 14.6 to 5.5 ms at "
        "the same error per 100 m (0.052 m).",
    )
    factorization: Literal["QR", "CHOLESKY"] = Field(
        "CHOLESKY",
        description="iSAM2's dense factorisation of each clique. Cholesky is several times faster with "
        "landmarks; it squares the condition number, and where it reports an indeterminate system the "
        "smoother is rebuilt from its current window with QR (which works on the whitened Jacobians) "
        "and goes on with QR (counted in n_factorization_fallbacks).",
    )


class BatchConfig(_Frozen):
    """The offline Levenberg-Marquardt over the whole drive."""

    max_iterations: int = Field(30, ge=1, description="Outer iterations at most.")
    relative_tolerance: float = Field(
        1e-4,
        gt=0.0,
        description="Stop when an iteration lowers the cost by less, relatively. After the first steps the "
        "robust Doppler weights make the cost creep down by ~1e-5 per iteration: on a 6 km drive 1e-6 ran "
        "all 30 iterations (246 s) for 0.1 % of cost and 0.001 m per 100 m, 1e-4 stopped after 3 (26 s).",
    )
    absolute_tolerance: float = Field(
        2.0,
        ge=0.0,
        description="... or by less than this, in cost units (half the whitened squared error). A step "
        "that lowers chi^2 by less than 4 moves the states by well under two standard deviations of one "
        "degree of freedom; unlike the relative test it does not depend on the drive's length (on a "
        "simulated 1 km drive a fourth iteration otherwise followed a third that lowered the cost by 1.8 "
        "of 3949).",
    )
    lambda_initial: float = Field(1e-5, gt=0.0, description="Initial damping.")
    lambda_factor: float = Field(10.0, gt=1.0, description="Damping is multiplied / divided by this.")
    lambda_max: float = Field(1e8, gt=0.0, description="Give up an iteration's trials beyond this damping.")
    ordering: Literal["colamd", "metis"] = Field("colamd", description="Fill-reducing elimination ordering.")


class JointConfig(_Frozen):
    """The joint factor graph (``RunConfig.graph``)."""

    doppler: DopplerConfig = DopplerConfig()
    motion: MotionConfig = MotionConfig()
    prior: PriorConfig = PriorConfig()
    heading_init: HeadingInitConfig = HeadingInitConfig()
    camera: CameraConfig = CameraConfig()
    smoother: SmootherConfig = SmootherConfig()
    batch: BatchConfig = BatchConfig()
    merge_tolerance_s: float = Field(
        1e-3, gt=0.0, description="A keyframe this close to a GNSS epoch shares that epoch's node, s."
    )
    frontend_queue: int = Field(
        8,
        ge=0,
        description="Camera frames the visual front end may run ahead of the smoother, in a process of its "
        "own, so that image decoding and tracking overlap the graph updates on a second core "
        "(dr_fg.vo.ahead). 0 runs the front end in line. The results are the same either way: the front "
        "end never reads the smoother's estimates.",
    )
