"""Custom GTSAM factors of the joint graph and the VO bundle: pure numpy residuals plus thin adapters.

Every factor is a pure function ``<module>.residual(measurement, *states, jacobians=True) -> (e, J...)``
with analytical Jacobians, and a ``gtsam.CustomFactor`` adapter that calls it, filling the Jacobians only
when gtsam asks for them. ``<module>.measurement(...)`` validates the inputs and precomputes the
constants (the non-holonomic factor has no measurement: its residual takes the states alone).
Inputs that are NaN/inf, a time step ``dt <= 0`` or a zero-length line of sight raise ``ValueError``.
Every factory takes any gtsam noise model of the right dimension, robust ones included.

Key types
---------
- pose ``X``: ``gtsam.Pose3`` holding ``R_enu_body = Rz(yaw) Ry(pitch) Rx(roll)`` and ``p_enu`` (m).
- wheel-speed scale ``S`` (unitless), gyro yaw-rate bias ``B`` (rad/s), gyro scale correction ``G``
  (unitless), receiver clock drift ``D = c*dtr_dot`` (m/s), drift slope ``A`` (m/s^2) and crab angle
  ``C`` (rad, the body's travel direction against its x axis): plain
  doubles (``values.insert(key, 1.0)``, ``values.atDouble(key)``).

Jacobians are w.r.t. gtsam's tangent spaces: Pose3 ``[omega, v]`` with ``R <- R Exp(omega)``,
``p <- p + R v`` (the wheel's retract is the exponential map), a double's tangent is its increment.

Factors
-------
``doppler_factor(X, S, D, prr, los_ecef, sat_vel_ecef, sat_clock_drift, wheel_speed, R_ecef_enu, noise,
lever_arm_body_m=None, omega_body_radps=None)``
    One satellite's pseudorange rate, 1 row, m/s::

        e = u . (v_sat - v_rx) + D - c*dts_dot - prr
        v_rx = R_ecef_enu R_enu_body ([S V, 0, 0] + omega_body x lever_arm_body)

    ``u`` is the receiver-to-satellite line of sight in ECEF (normalised), ``V`` the wheel speed (m/s).
``doppler_epoch_factor(X, S, D, prr (n,), los_ecef (n,3), sat_vel_ecef (n,3), sat_clock_drift (n,), ...)``
    The same for all n satellites of an epoch, n rows. A robust noise model acts per satellite (see
    :mod:`factors.robust`), so it equals n single-satellite robust factors in error and linearisation.
    Both return a :class:`factors.doppler.DopplerRangeRateFactor` whose ``robust_weights(values)`` and
    ``whitened_residuals(values)`` give per-satellite weights for counting NLOS rejections.
``wheel_speed_factor(X_i, X_j, S_i, distance_m, noise)``
    3 rows, m: ``e = R_i^T (p_j - p_i) - [S d_ij, 0, 0]``; lateral and vertical rows are the
    non-holonomic constraint.
``gyro_propagation_factor(X_i, X_j, B_i, delta_yaw_rad, dt_s, noise, scale_i=None)``
    3 rows, rad: ``[wrap(yaw_j - yaw_i - ((1 + G) dpsi - B dt)), pitch_j - pitch_i, wrap(roll_j - roll_i)]``
    with the gyro scale-factor correction ``G`` (key ``scale_i``; 0 without it).
``clock_drift_factor(D_i, D_j, A_i, dt_s, noise)``
    1 row, m/s: ``e = D_j - D_i - A_i dt``.
``nonholonomic_factor(pose_keys, C, noise)``
    one row per consecutive pair of a pose chain, m: ``e = [-sin C, cos C, 0] . (R_i^T + R_j^T)(p_j -
    p_i) / 2``, the lateral travel against the crab angle ``C`` (rad; a double); zero on any
    constant-curvature arc of the body origin.

Cost
----
A ``CustomFactor`` is a Python call per evaluation. Called from ``graph.linearize(values)`` on a
Python-owned ``Values`` it receives a reference; called from inside gtsam's optimizers (``ISAM2``,
``LevenbergMarquardtOptimizer``) it receives a copy of the whole ``Values`` on every call, so drive-long
graphs should be solved by a Python loop over ``graph.linearize``. ``scripts/bench_factors.py`` measures
both.

This package depends on gtsam and numpy only.
"""

from factors.clock import clock_drift_factor
from factors.doppler import DopplerRangeRateFactor, doppler_epoch_factor, doppler_factor
from factors.gyro import gyro_propagation_factor
from factors.nonholonomic import nonholonomic_factor
from factors.wheel import wheel_speed_factor

__all__ = [
    "DopplerRangeRateFactor",
    "clock_drift_factor",
    "doppler_epoch_factor",
    "doppler_factor",
    "gyro_propagation_factor",
    "nonholonomic_factor",
    "wheel_speed_factor",
]
