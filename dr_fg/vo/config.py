"""Configuration of the visual odometry: front end (tracking) and back end (sliding-window bundle
adjustment). Every default is stated and explained on its field."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class FrontEndConfig(BaseModel):
    """Corner detection, KLT tracking, outlier rejection and keyframe choice.

    Pixel thresholds are in pixels of the full-resolution image unless the name says otherwise.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    max_corners: int = Field(400, ge=20, description="Corner budget: detection tops the tracks up to this.")
    quality_level: float = Field(0.01, gt=0.0, lt=1.0, description="Shi-Tomasi quality relative to the best.")
    min_corner_distance_px: float = Field(
        12.0,
        gt=0.0,
        description="Minimum spacing between corners, and radius kept clear around a live track.",
    )
    grid_cols: int = Field(8, ge=1, description="Bucketing grid columns: corners spread over the image.")
    grid_rows: int = Field(6, ge=1, description="Bucketing grid rows.")
    track_width_px: int = Field(
        640,
        ge=0,
        description="Tracking runs on the image resized to this width (aspect kept) when the image is "
        "wider, so a 1280x960 frame costs what a 640x480 one does; 0 tracks at full resolution. "
        "Coordinates are always reported at full resolution.",
    )
    redetect_free_ratio: float = Field(
        0.1,
        ge=0.0,
        lt=1.0,
        description="At a keyframe new corners are sought only when more than this share of the corner "
        "budget is free (detection is the dearest step).",
    )
    klt_window_px: int = Field(15, ge=5, description="KLT search window side, at the tracking scale.")
    klt_levels: int = Field(3, ge=0, description="Extra pyramid levels used by KLT.")
    fb_max_error_px: float = Field(
        1.0, gt=0.0, description="Forward-backward check: a track whose round trip misses by more is dropped."
    )
    ransac_threshold_px: float = Field(
        1.0, gt=0.0, description="Essential-matrix RANSAC threshold (Sampson distance, undistorted pixels)."
    )
    ransac_confidence: float = Field(0.999, gt=0.0, lt=1.0, description="RANSAC confidence.")
    min_motion_px: float = Field(
        0.5,
        ge=0.0,
        description="Median flow since the keyframe below this means no measurable motion: the essential "
        "matrix is degenerate there, so RANSAC is skipped and the frame is marked stationary.",
    )
    keyframe_parallax_ratio: float = Field(
        0.01,
        gt=0.0,
        description="A frame becomes a keyframe when the median rotation-compensated flow since the last "
        "keyframe exceeds this fraction of the focal length (0.01 = 14 px at f = 1400 px).",
    )
    keyframe_rotation_deg: float = Field(
        3.0,
        gt=0.0,
        description="... or when the camera turned by more than this since the last keyframe (poses between "
        "keyframes are interpolated, so keyframes must be dense in turns).",
    )
    keyframe_min_tracked_ratio: float = Field(
        0.7, gt=0.0, le=1.0, description="... or when fewer than this share of the keyframe's tracks survive."
    )
    min_tracks: int = Field(
        30, ge=8, description="Fewer inlier tracks than this is a tracking failure: tracks restart afresh."
    )


class BundleConfig(BaseModel):
    """Sliding-window bundle adjustment with the wheel-odometry scale."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    window_keyframes: int = Field(30, ge=2, description="Keyframes in the sliding window (the paper's 30).")
    pixel_sigma_px: float = Field(1.0, gt=0.0, description="Reprojection noise, pixels.")
    huber_k: float = Field(1.345, gt=0.0, description="Huber threshold on the whitened reprojection error.")
    wheel_sigma_ratio: float = Field(
        0.002,
        gt=0.0,
        description="Wheel-distance noise as a fraction of the distance between keyframes: the calibrated "
        "wheel scale is good to about 0.1-0.2 %. With 1 % the images set the scale between keyframes and "
        "the VO ran 0.1-0.15 % long against the wheel; 0.2 % lowered vo+gps-tc's error per 100 m on all "
        "five simulated seeds (mean 0.179 -> 0.164 m).",
    )
    wheel_sigma_floor_m: float = Field(0.005, gt=0.0, description="Wheel-distance noise floor, m.")
    nonholonomic: bool = Field(
        True,
        description="Non-holonomic constraint between consecutive keyframes (factors.nonholonomic_factor): "
        "no lateral travel against the crab angle, an unknown of each window (a camera whose mounting "
        "yaw is off gives body poses that travel at that angle). It removes the keyframes' lateral "
        "wander. False: the images alone set the direction of travel; also the setting for a dataset "
        "whose body origin is not on the rear axle (turns then show lever x sin(turn) sideways).",
    )
    nonholonomic_sigma_ratio: float = Field(
        0.005,
        gt=0.0,
        description="Its noise as a fraction of the wheel distance between the keyframes (0.005: 0.3 deg "
        "of sideslip), floored at wheel_sigma_floor_m.",
    )
    crab_walk_deg: float = Field(
        0.05,
        gt=0.0,
        description="The crab angle's prior in each window: its estimate from the previous window with "
        "this sigma, deg (the first window starts from 0).",
    )
    min_keyframe_distance_m: float = Field(
        0.05,
        ge=0.0,
        description="A keyframe needs this wheel distance since the previous one; below it the vehicle is "
        "taken as stationary and the frame is not added (scale would be unobservable).",
    )
    min_landmark_views: int = Field(
        2, ge=2, description="Window keyframes that must see a landmark for it to enter the adjustment."
    )
    min_parallax_deg: float = Field(
        1.0, gt=0.0, description="Smallest ray angle to triangulate a landmark (two views furthest apart)."
    )
    max_reprojection_px: float = Field(
        3.0, gt=0.0, description="Observations whose reprojection error exceeds this are culled."
    )
    min_depth_m: float = Field(0.5, gt=0.0, description="Landmarks closer than this to a camera are culled.")
    max_depth_m: float = Field(
        500.0, gt=0.0, description="Landmarks further than this are culled (they carry no translation)."
    )
    pnp_min_points: int = Field(
        15, ge=6, description="Landmarks needed to initialise a new keyframe by PnP; below, 2-D/2-D is used."
    )
    prior_distance_ratio: float = Field(
        0.1,
        gt=0.0,
        description="Motion prior (dr_fg.vo.motion_prior): a new pose (PnP, two-view or bundle-adjusted) "
        "whose displacement from its keyframe misses the wheel displacement (the wheel distance along "
        "the mean body x axis) by more than this fraction of the distance is rejected and counted.",
    )
    prior_distance_floor_m: float = Field(
        0.1, gt=0.0, description="... or by more than this, m, whichever is larger (stops, short steps)."
    )
    prior_turn_deg_per_m: float = Field(
        12.0,
        gt=0.0,
        description="... and a pose that turned by more than this per metre of wheel distance (a car's "
        "tightest turning circle, ~4.8 m radius) plus prior_rotation_floor_deg is rejected too.",
    )
    prior_rotation_floor_deg: float = Field(
        3.0, gt=0.0, description="Rotation allowed without travel (pitch and roll, estimation noise), deg."
    )
    elimination: Literal["schur", "colamd"] = Field(
        "schur",
        description="Linear solver of each LM step: 'schur' eliminates landmarks first, then poses "
        "(sequential Cholesky; measured faster on VO windows), 'colamd' is gtsam's default ordering with "
        "multifrontal Cholesky.",
    )
    lm_max_iterations: int = Field(
        1,
        ge=1,
        description="Levenberg-Marquardt iterations per window. The window slides by one keyframe, so "
        "every keyframe is adjusted again in each of the next window_keyframes windows: one iteration "
        "per window was measured as accurate as six (scripts/bench_vo.py --drive) at a third of the cost.",
    )
    lm_relative_tolerance: float = Field(1e-5, gt=0.0, description="LM relative error decrease to stop.")


class VoConfig(BaseModel):
    """Visual odometry configuration (front end + back end)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    frontend: FrontEndConfig = FrontEndConfig()
    bundle: BundleConfig = BundleConfig()
