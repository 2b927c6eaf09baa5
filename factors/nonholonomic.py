"""Non-holonomic factor: a car does not move sideways, up to a constant crab angle.

Residual, in metres, one row per consecutive pair (i, j = i + 1) of a chain of poses::

    u = (R_i^T + R_j^T) (p_j - p_i) / 2
    e = -sin(c) u_x + cos(c) u_y

``u`` is the chord from pose i to pose j averaged over the two body frames: on a constant-curvature arc
of the body origin the chord lies at +dyaw/2 in frame i and at -dyaw/2 in frame j, so ``u_y = 0`` exactly
(the rear-axle centre, the body origin of the data format, moves on such arcs without sideslip). ``c``
(rad, a double) is the angle at which the body actually travels against the x axis of the pose's body
frame: 0 for a car's own frame, the yaw error of the camera mounting for a body frame that a camera pose
and a slightly wrong ``T_body_camera`` give. Only the lateral row is constrained: a car pitching on its
suspension moves along the road, not along its x axis, and roll does not move ``u_y``.

Jacobians are in gtsam's tangent spaces: Pose3 ``[omega, v]`` with ``R <- R Exp(omega)``,
``p <- p + R v``; the crab angle's tangent is its increment.
"""

from __future__ import annotations

import gtsam
import numpy as np

from factors import _checks


def residual(R_i, p_i, R_j, p_j, crab_rad: float, jacobians: bool = True):
    """Lateral travel (m) between pose pairs, against the direction ``crab_rad`` from body x.

    Parameters
    ----------
    R_i, p_i, R_j, p_j
        Attitudes (m, 3, 3) ``R_enu_body`` and positions (m, 3), m, of the first and second pose of m
        pairs.
    crab_rad
        Travel direction against body x, rad (counter-clockwise about body z), shared by the pairs.
    jacobians
        When False only the residual is computed and the Jacobians are returned as None.

    Returns
    -------
    e : (m,) residuals, m.
    J_i, J_j : (m, 6) w.r.t. the Pose3 tangents ``[omega, v]`` of each pair's first and second pose.
    J_c : (m, 1) w.r.t. the crab angle.
    """
    d = p_j - p_i
    a_i = np.einsum("mki,mk->mi", R_i, d)  # R_i^T d
    a_j = np.einsum("mki,mk->mi", R_j, d)
    u = 0.5 * (a_i + a_j)
    s, c = np.sin(crab_rad), np.cos(crab_rad)
    n = np.array([-s, c, 0.0])
    e = u @ n
    if not jacobians:
        return e, None, None, None
    # d(R^T d)/d omega = skew(a) with a = R^T d, and n . (a x omega) = (n x a) . omega;
    # d d/d v_i = -R_i, d d/d v_j = R_j
    n_in_j = np.einsum("mki,mkl,l->mi", R_j, R_i, n)  # n^T R_i^T R_j
    n_in_i = np.einsum("mki,mkl,l->mi", R_i, R_j, n)  # n^T R_j^T R_i
    J_i = 0.5 * np.concatenate([np.cross(n, a_i), -n - n_in_i], axis=1)
    J_j = 0.5 * np.concatenate([np.cross(n, a_j), n_in_j + n], axis=1)
    J_c = (-c * u[:, 0] - s * u[:, 1])[:, None]
    return e, J_i, J_j, J_c


def nonholonomic_factor(pose_keys, crab: int, noise) -> gtsam.CustomFactor:
    """Non-holonomic factor on a chain of poses ``(X_0, ..., X_n-1, C)``: one row (m) per consecutive
    pair, one Python call per evaluation for the whole chain.

    Parameters
    ----------
    pose_keys
        Keys of n >= 2 Pose3 (``R_enu_body``, p_enu) nodes, in travel order.
    crab
        Key of the crab angle (a double, rad).
    noise
        Any (n - 1)-dimensional gtsam noise model (m), robust ones included; e.g. per pair the
        sideslip allowed times the distance between the poses.

    Raises
    ------
    ValueError
        On fewer than two poses, bad or repeated keys, or a noise model of the wrong dimension.
    """
    pose_keys = list(pose_keys)
    if len(pose_keys) < 2:
        raise ValueError(f"a non-holonomic factor needs at least two poses, got {len(pose_keys)}")
    keys = _checks.keys(*((f"pose_keys[{i}]", k) for i, k in enumerate(pose_keys)), ("crab", crab))
    noise = _checks.noise_model(noise, len(pose_keys) - 1)
    kx, kc = keys[:-1], keys[-1]
    rows = np.arange(len(kx) - 1)

    def error(_factor, values, H):
        poses = [values.atPose3(k) for k in kx]
        R = np.stack([T.rotation().matrix() for T in poses])
        p = np.stack([T.translation() for T in poses])
        e, J_i, J_j, J_c = residual(R[:-1], p[:-1], R[1:], p[1:], values.atDouble(kc), H is not None)
        if H is not None:
            for k in range(len(kx)):
                J = np.zeros((rows.size, 6))
                if k < rows.size:
                    J[k] = J_i[k]
                if k > 0:
                    J[k - 1] = J_j[k - 1]
                H[k] = J
            H[len(kx)] = J_c
        return e

    return gtsam.CustomFactor(noise, keys, error)
