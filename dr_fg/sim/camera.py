"""The forward camera: intrinsics, mounting, frame times, per-frame poses and exposure.

A pinhole camera without distortion, 1280 x 960 pixels at ``camera_scale`` 1 with a 50 deg horizontal
field of view (fx = fy = 640 / tan 25 deg), looking along the body x axis from 1.8 m ahead of and 1.3 m
above the body origin, at 15 frames per second. The exposure gain wanders slowly (a mean-reverting
random walk in log gain) as an auto-exposure would. The written calibration is exact unless
``focal_error`` asks for a focal length that is off, as a real calibration's is by 0.1-1 %.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from dr_fg.errors import ConfigError
from dr_fg.frames import rot_zyx
from dr_fg.io.containers import CameraCalibration
from dr_fg.sim.motion import Motion

BASE_WIDTH = 1280
BASE_HEIGHT = 960
T_BODY_CAMERA = (
    (0.0, 0.0, 1.0, 1.8),
    (-1.0, 0.0, 0.0, 0.0),
    (0.0, -1.0, 0.0, 1.3),
    (0.0, 0.0, 0.0, 1.0),
)
"""Camera-to-body transform: optical axis (camera z) along body x, camera x to the right (body -y)."""


@dataclass(frozen=True)
class CameraParams:
    """Camera parameters.

    Attributes
    ----------
    period_s : frame period, s.
    hfov_deg : horizontal field of view at every scale.
    T_body_camera : 4 x 4 camera-to-body transform (rows).
    gain_walk_per_frame : standard deviation of the per-frame step of the log exposure gain.
    gain_reversion_per_frame : fraction of the log gain pulled back towards 0 every frame.
    gain_range : (min, max) exposure gain.
    focal_error : calibration error of the focal length: the intrinsics written to ``dataset.toml``
        have ``fx, fy`` = (1 + focal_error) times those the frames are rendered with (0: exact).
    processes : rendering processes.
    """

    period_s: float = 1.0 / 15.0
    hfov_deg: float = 50.0
    T_body_camera: tuple[tuple[float, ...], ...] = T_BODY_CAMERA
    gain_walk_per_frame: float = 0.01
    gain_reversion_per_frame: float = 0.02
    gain_range: tuple[float, float] = (0.8, 1.25)
    focal_error: float = 0.0
    processes: int = 2


def calibration(params: CameraParams, scale: float) -> CameraCalibration:
    """Intrinsics at ``scale`` times the 1280 x 960 base resolution (focal length scaled alike).

    Raises
    ------
    ConfigError
        A scale that leaves fewer than 32 pixels across, or more than 4 times the base.
    """
    if not (np.isfinite(scale) and 32 <= BASE_WIDTH * scale and scale <= 4.0):
        raise ConfigError(f"camera_scale must be between {32 / BASE_WIDTH:.3f} and 4, got {scale!r}")
    width, height = int(round(BASE_WIDTH * scale)), int(round(BASE_HEIGHT * scale))
    f = 0.5 * width / np.tan(np.radians(0.5 * params.hfov_deg))
    return CameraCalibration(
        width=width,
        height=height,
        fx=float(f),
        fy=float(f),
        cx=0.5 * width,
        cy=0.5 * height,
        distortion=np.zeros(5),
        T_body_camera=np.array(params.T_body_camera),
    )


def as_calibrated(params: CameraParams, rendered: CameraCalibration) -> CameraCalibration:
    """The intrinsics a calibration of the ``rendered`` camera reports: the focal length off by
    ``params.focal_error``, the rest exact."""
    f = 1.0 + params.focal_error
    return dataclasses.replace(rendered, fx=rendered.fx * f, fy=rendered.fy * f)


def frame_times(duration_s: float, params: CameraParams) -> np.ndarray:
    """Frame times (s since the start of the drive) covering ``[0, duration_s]``."""
    return np.arange(int(np.floor(duration_s / params.period_s + 1e-9)) + 1) * params.period_s


def camera_poses(motion: Motion, t_s: np.ndarray, T_body_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera poses at times ``t_s`` in the buildings' frame (ENU with the ground under the vehicle at
    u = 0).

    Returns
    -------
    R_enu_camera (N, 3, 3) and p_enu_camera_m (N, 3).
    """
    m = motion.interpolate(t_s)
    R_body = rot_zyx(m["yaw_rad"], m["pitch_rad"], m["roll_rad"])
    T = np.asarray(T_body_camera, dtype=float)
    p_body = m["p_enu_m"] * np.array([1.0, 1.0, 0.0])
    return R_body @ T[:3, :3], p_body + R_body @ T[:3, 3]


def exposure_gains(n_frames: int, params: CameraParams, rng: np.random.Generator) -> np.ndarray:
    """(N,) exposure gains: a mean-reverting random walk of the log gain, clipped to ``gain_range``."""
    steps = params.gain_walk_per_frame * rng.standard_normal(n_frames)
    lo, hi = np.log(params.gain_range[0]), np.log(params.gain_range[1])
    x = np.empty(n_frames)
    acc = 0.0
    for k in range(n_frames):
        acc = float(np.clip((1.0 - params.gain_reversion_per_frame) * acc + steps[k], lo, hi))
        x[k] = acc
    return np.exp(x)
