"""Gyro propagation factor: the yaw change between two poses equals the bias-corrected integrated gyro.

With ``R_enu_body = Rz(yaw) Ry(pitch) Rx(roll)`` (yaw from east, counter-clockwise) the residual is, in
radians (3 rows)::

    e = [ wrap(yaw_j - yaw_i - ((1 + G) dpsi_ij - B dt_ij)),
          pitch_j - pitch_i,
          wrap(roll_j - roll_i) ]

with ``dpsi_ij`` the integrated measured yaw rate (rad), ``B`` the gyro yaw-rate bias (rad/s) and ``G``
the gyro's scale-factor correction (unitless; ``G = 0`` when the factor has no scale key). Rows 1
and 2 hold roll and pitch change loosely, as the noise model sets. Jacobians are in gtsam's tangent
spaces: Pose3 ``[omega, v]`` with ``R <- R Exp(omega)``; they are singular at pitch = +-90 deg, which a
road vehicle does not reach.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gtsam
import numpy as np

from factors import _checks

_TWO_PI = 2.0 * math.pi


def _wrap(a: float) -> float:
    return (a + math.pi) % _TWO_PI - math.pi


def _euler_zyx(R: np.ndarray) -> tuple[float, ...]:
    """Yaw, pitch, roll (rad) of ``R`` and the non-constant entries of their body-rate Jacobian.

    The derivative of (yaw, pitch, roll) w.r.t. a body-frame rotation omega is
    ``[[0, a, b], [0, c, -d], [1, f, g]]`` with, for ``sr, cr, tp`` the sine and cosine of roll and the
    tangent of pitch: ``(a, b) = (sr, cr) / cos(pitch)``, ``(c, d) = (cr, sr)``, ``(f, g) = tp (sr, cr)``.
    ``R`` may be (3, 3) or a homogeneous (4, 4) pose matrix; only its rotation block is read.
    """
    row0, row1, row2 = R.tolist()[:3]
    r00, r10, r20, r21, r22 = row0[0], row1[0], row2[0], row2[1], row2[2]
    c2 = r00 * r00 + r10 * r10  # cos(pitch)^2; r21 = cp sr, r22 = cp cr
    c = math.sqrt(c2)
    s = -r20  # sin(pitch)
    a, b = r21 / c2, r22 / c2
    return math.atan2(r10, r00), math.atan2(s, c), math.atan2(r21, r22), a, b, r22 / c, r21 / c, s * a, s * b


@dataclass(frozen=True, eq=False)
class GyroMeasurement:
    """Integrated yaw rate between two nodes.

    Attributes
    ----------
    delta_yaw_rad
        Integrated measured yaw rate from node i to node j, rad.
    dt_s
        Time from node i to node j, s (> 0).
    J_bias
        The bias Jacobian (3, 1), ``[dt, 0, 0]^T``.
    J_scale
        The scale-correction Jacobian (3, 1), ``[-dpsi, 0, 0]^T``.
    """

    delta_yaw_rad: float
    dt_s: float
    J_bias: np.ndarray
    J_scale: np.ndarray


def measurement(delta_yaw_rad: float, dt_s: float) -> GyroMeasurement:
    """Validate an integrated yaw change (rad) over ``dt_s`` (s) and precompute its constant Jacobian.

    Raises
    ------
    ValueError
        On NaN/inf or ``dt_s <= 0``.
    """
    dpsi = _checks.finite_scalar("delta_yaw_rad", delta_yaw_rad)
    dt = _checks.positive_interval("dt_s", dt_s)
    return GyroMeasurement(
        delta_yaw_rad=dpsi,
        dt_s=dt,
        J_bias=_checks.read_only(np.array([[dt], [0.0], [0.0]])),
        J_scale=_checks.read_only(np.array([[-dpsi], [0.0], [0.0]])),
    )


def residual(
    meas: GyroMeasurement,
    R_i: np.ndarray,
    R_j: np.ndarray,
    bias_radps: float,
    jacobians: bool = True,
    scale_correction: float = 0.0,
):
    """Yaw, pitch and roll change from pose i to pose j minus the gyro's, with Jacobians.

    Parameters
    ----------
    meas
        From :func:`measurement`.
    R_i, R_j
        Attitudes ``R_enu_body`` (3, 3) of the two poses (or their (4, 4) pose matrices).
    bias_radps
        Gyro yaw-rate bias B, rad/s.
    jacobians
        When False only the residual is computed and the Jacobians are returned as None.
    scale_correction
        Gyro scale-factor correction G (unitless); its Jacobian is ``meas.J_scale``.

    Returns
    -------
    e : (3,) residual [yaw, pitch, roll], rad.
    J_i, J_j : (3, 6) w.r.t. the Pose3 tangents ``[omega, v]`` of poses i and j.
    J_bias : (3, 1) w.r.t. B (a shared read-only array).
    """
    yaw_i, pitch_i, roll_i, a_i, b_i, c_i, d_i, f_i, g_i = _euler_zyx(R_i)
    yaw_j, pitch_j, roll_j, a_j, b_j, c_j, d_j, f_j, g_j = _euler_zyx(R_j)
    e = np.array(
        [
            _wrap(yaw_j - yaw_i - (1.0 + scale_correction) * meas.delta_yaw_rad + bias_radps * meas.dt_s),
            pitch_j - pitch_i,
            _wrap(roll_j - roll_i),
        ]
    )
    if not jacobians:
        return e, None, None, None
    J_i = np.array(
        [
            [0.0, -a_i, -b_i, 0.0, 0.0, 0.0],
            [0.0, -c_i, d_i, 0.0, 0.0, 0.0],
            [-1.0, -f_i, -g_i, 0.0, 0.0, 0.0],
        ]
    )
    J_j = np.array(
        [
            [0.0, a_j, b_j, 0.0, 0.0, 0.0],
            [0.0, c_j, -d_j, 0.0, 0.0, 0.0],
            [1.0, f_j, g_j, 0.0, 0.0, 0.0],
        ]
    )
    return e, J_i, J_j, meas.J_bias


def gyro_propagation_factor(
    pose_i: int,
    pose_j: int,
    bias_i: int,
    delta_yaw_rad: float,
    dt_s: float,
    noise,
    scale_i: int | None = None,
) -> gtsam.CustomFactor:
    """Gyro propagation factor (3 rows, rad) on ``(X_i, X_j, B_i)``, or ``(X_i, X_j, B_i, G_i)``.

    Parameters
    ----------
    pose_i, pose_j
        Keys of the two Pose3 (``R_enu_body``, p_enu) nodes.
    bias_i
        Key of the gyro yaw-rate bias (a double, rad/s).
    delta_yaw_rad
        Integrated measured yaw rate from i to j, rad.
    dt_s
        Time from i to j, s.
    noise
        Any 3-dimensional gtsam noise model (rows: yaw, pitch, roll), robust ones included.
    scale_i
        Key of the gyro scale-factor correction G (a double, unitless), or None for G = 0.

    Raises
    ------
    ValueError
        On NaN/inf, ``dt_s <= 0``, bad keys or a noise model of the wrong dimension.
    """
    named = [("pose_i", pose_i), ("pose_j", pose_j), ("bias_i", bias_i)]
    if scale_i is not None:
        named.append(("scale_i", scale_i))
    keys = _checks.keys(*named)
    meas = measurement(delta_yaw_rad, dt_s)
    noise = _checks.noise_model(noise, 3)
    ki, kj, kb = keys[:3]
    kg = keys[3] if scale_i is not None else None

    def error(_factor, values, H):
        T_i = values.atPose3(ki).matrix()
        T_j = values.atPose3(kj).matrix()
        g = 0.0 if kg is None else values.atDouble(kg)
        e, J_i, J_j, J_b = residual(meas, T_i, T_j, values.atDouble(kb), H is not None, g)
        if H is not None:
            H[0], H[1], H[2] = J_i, J_j, J_b
            if kg is not None:
                H[3] = meas.J_scale
        return e

    return gtsam.CustomFactor(noise, keys, error)
