"""The GNSS antenna's horizontal motion on a car that travels along its body x axis.

Doppler measures the antenna's velocity, while the staged method's heading and wheel speed belong to the
body origin (the rear-axle centre, where the car does not slip sideways). With the antenna at
``lever_arm_body_m = (l_x, l_y, l_z)`` and the yaw rate ``omega`` (body z), the antenna moves in the
body frame at ``(V - omega l_y, omega l_x)``: its course differs from the body heading by
``beta = atan2(omega l_x, V - omega l_y)``. A roof antenna 1.3 m ahead of the rear axle, in a 0.3 rad/s
turn at 5 m/s, travels 4.5 deg off the body heading (simulated Shinjuku seed 0 with that antenna:
``imu+gps-tc`` 0.327 m per 100 m without this model, 0.078 with it, 0.074 with the antenna over the
axle). Pitch and roll rates are not modelled (a car's are small), so ``l_z`` does not enter.
"""

from __future__ import annotations

import numpy as np

from dr_fg.errors import DataError


def _horizontal_lever(lever_arm_body_m) -> tuple[float, float]:
    lever = np.asarray(lever_arm_body_m, dtype=float)
    if lever.shape != (3,) or not np.isfinite(lever).all():
        raise DataError(
            f"antenna lever arm must be 3 finite numbers (body x, y, z in m), got {lever_arm_body_m!r}"
        )
    return float(lever[0]), float(lever[1])


def antenna_motion(speed_mps, yaw_rate_radps, lever_arm_body_m) -> tuple[np.ndarray, np.ndarray]:
    """The antenna's horizontal speed and course offset for body motion along body x.

    Parameters
    ----------
    speed_mps : (N,) body-origin speed along body x, m/s.
    yaw_rate_radps : (N,) yaw rate about body z (counter-clockwise positive), rad/s.
    lever_arm_body_m : (3,) antenna position in the body frame (x forward, y left, z up), m.

    Returns
    -------
    antenna_speed_mps : (N,) ``|(V - omega l_y, omega l_x)|``, m/s.
    course_offset_rad : (N,) ``beta``: the antenna's course minus the body heading, rad (0 where the
        antenna stands still).
    """
    lx, ly = _horizontal_lever(lever_arm_body_m)
    v = np.asarray(speed_mps, dtype=float)
    w = np.asarray(yaw_rate_radps, dtype=float)
    forward, left = v - w * ly, w * lx
    return np.hypot(forward, left), np.arctan2(left, forward)


def body_motion(antenna_speed_mps, antenna_course_rad, yaw_rate_radps, lever_arm_body_m):
    """The body origin's speed and heading from the antenna's horizontal speed and course (the inverse of
    :func:`antenna_motion` for forward travel).

    Parameters
    ----------
    antenna_speed_mps, antenna_course_rad : (N,) the antenna's horizontal speed (m/s) and direction of
        travel (ENU yaw, rad), e.g. from a Doppler velocity fix.
    yaw_rate_radps : (N,) yaw rate about body z, rad/s.
    lever_arm_body_m : (3,) antenna position in the body frame, m.

    Returns
    -------
    speed_mps : (N,) ``V = omega l_y + sqrt(s^2 - (omega l_x)^2)``, m/s; NaN where the antenna moves
        slower than its turn about the body origin alone (``s < |omega l_x|``: no forward travel explains
        it).
    heading_rad : (N,) the body heading, rad (course less ``beta``; not wrapped), NaN where the speed is.
    """
    lx, ly = _horizontal_lever(lever_arm_body_m)
    s = np.asarray(antenna_speed_mps, dtype=float)
    w = np.asarray(yaw_rate_radps, dtype=float)
    left = w * lx
    with np.errstate(invalid="ignore"):
        forward = np.sqrt(s * s - left * left)
    return forward + w * ly, np.asarray(antenna_course_rad, dtype=float) - np.arctan2(left, forward)
