"""The joint graph's state layout and the factors of one node.

Keys (gtsam ``symbol_shorthand``). Node k: ``X(k)`` Pose3 (``R_enu_body``, p_enu, m) and ``D(k)`` the
receiver clock drift ``c dtr_dot`` (m/s). The slowly varying states are held per segment m of
``segment_s`` (the nodes inside share them, with a random walk from one segment to the next):
``S(m)`` wheel scale, ``B(m)`` gyro yaw-rate bias (rad/s), ``A(m)`` drift slope (m/s^2), ``G(m)`` gyro
scale-factor correction (the turn is ``(1 + G) dpsi - B dt``). Landmarks are
``L(track id)`` (Point3, ENU, m), and the camera mounting ``E(0)`` (Pose3 ``T_body_camera``), both
added by :mod:`dr_fg.graph.landmarks`. Nodes sit at GNSS epochs and camera keyframes, at their own times.

Factors between consecutive nodes i -> j (interval dt, wheel distance d, gyro yaw change dpsi), with the
segment states of node i: the wheel-speed factor along the arc's chord (:mod:`dr_fg.graph.chord`),
:func:`factors.gyro_propagation_factor`, :func:`factors.clock_drift_factor` and, where the wheels stand
still, a ``BetweenFactorPose3`` holding the pose instead of the wheel factor (the gyro factor then
measures the bias). A new segment adds random walks on S, B, A and G
(``BetweenFactorDouble``). A GNSS node adds the stacked :func:`factors.doppler_epoch_factor` with a
per-satellite robust noise model. The first node has priors on every state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gtsam
import numpy as np
from gtsam.symbol_shorthand import A, B, D, G, S, X

import factors
from dr_fg.graph.chord import chord_wheel_factor
from dr_fg.graph.config import JointConfig
from dr_fg.graph.doppler import DopplerRows
from dr_fg.graph.inputs import JointInputs


def node_keys(k: int) -> tuple[int, int]:
    """Keys ``(X, D)`` of node ``k``."""
    return X(k), D(k)


def segment_keys(m: int) -> tuple[int, int, int, int]:
    """Keys ``(S, B, A, G)`` of segment ``m``."""
    return S(m), B(m), A(m), G(m)


@dataclass(frozen=True)
class NodeState:
    """One node's state as numbers: attitude ``R_enu_body`` (3, 3), position ``p_enu_m`` (3,), clock
    drift (m/s), and its segment's wheel scale, gyro bias (rad/s), drift slope (m/s^2) and gyro scale
    correction."""

    R_enu_body: np.ndarray
    p_enu_m: np.ndarray
    drift_mps: float
    scale: float
    bias_radps: float
    slope_mps2: float
    gyro_scale: float = 0.0

    @classmethod
    def from_values(cls, values, k: int, m: int) -> NodeState:
        """Read node ``k`` of segment ``m`` from anything with ``atPose3`` / ``atDouble`` (a Values)."""
        kx, kd = node_keys(k)
        ks, kb, ka, kg = segment_keys(m)
        T = values.atPose3(kx).matrix()
        return cls(
            T[:3, :3].copy(),
            T[:3, 3].copy(),
            values.atDouble(kd),
            values.atDouble(ks),
            values.atDouble(kb),
            values.atDouble(ka),
            values.atDouble(kg),
        )

    def insert_into(self, values: gtsam.Values, k: int, m: int | None) -> None:
        """Insert this state as node ``k``, and as segment ``m`` unless ``m`` is None."""
        kx, kd = node_keys(k)
        # Keyword arguments pick the overload at once (pybind11 otherwise tries every type first).
        values.insert(kx, pose3=gtsam.Pose3(gtsam.Rot3(self.R_enu_body), self.p_enu_m))
        values.insert(kd, c=self.drift_mps)
        if m is not None:
            ks, kb, ka, kg = segment_keys(m)
            values.insert(ks, c=self.scale)
            values.insert(kb, c=self.bias_radps)
            values.insert(ka, c=self.slope_mps2)
            values.insert(kg, c=self.gyro_scale)

    def predict(self, dt_s: float, distance_m: float, delta_yaw_rad: float) -> NodeState:
        """Dead-reckon to the next node: yaw by the corrected gyro, position along the chord."""
        turn = (1.0 + self.gyro_scale) * delta_yaw_rad - self.bias_radps * dt_s
        c, s = math.cos(turn), math.sin(turn)
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        half = 0.5 * turn
        step = self.scale * distance_m * (math.sin(half) / half if abs(half) > 1e-9 else 1.0)
        direction = np.array([math.cos(half), math.sin(half), 0.0])
        return NodeState(
            self.R_enu_body @ Rz,
            self.p_enu_m + self.R_enu_body @ (step * direction),
            self.drift_mps + self.slope_mps2 * dt_s,
            self.scale,
            self.bias_radps,
            self.slope_mps2,
            self.gyro_scale,
        )


@dataclass(frozen=True)
class DopplerFactorRecord:
    """A stacked Doppler factor and where its rows come from: node, segment, GNSS epoch and satellite
    columns."""

    node: int
    segment: int
    epoch: int
    columns: np.ndarray
    factor: factors.DopplerRangeRateFactor


class FactorBuilder:
    """Makes the factors of the joint graph from the measurements and the configuration."""

    def __init__(self, inputs: JointInputs, rows: DopplerRows, config: JointConfig) -> None:
        self.inputs = inputs
        self.rows = rows
        self.config = config
        d = config.doppler
        est = gtsam.noiseModel.mEstimator
        self._kernel = (est.Cauchy if d.kernel == "cauchy" else est.Huber).Create(d.kernel_k)
        # Robust weight below which a measurement counts as rejected.
        self.rejection_weight = float(self._kernel.weight(d.rejection_sigma))
        m = config.motion
        r, t = m.standstill_rotation_sigma_rad, m.standstill_translation_sigma_m
        self._standstill = gtsam.noiseModel.Diagonal.Sigmas(np.array([r, r, r, t, t, t]))
        self._identity = gtsam.Pose3()

    # ----------------------------------------------------------------- priors

    def priors(self, k: int, m: int, state: NodeState) -> list:
        """Priors on the first node and segment at ``state``: position, a loose heading, level attitude,
        S ~ 1, B ~ 0, D, A ~ 0, G ~ 0."""
        p = self.config.prior
        kx, kd = node_keys(k)
        ks, kb, ka, kg = segment_keys(m)
        rp = math.radians(p.roll_pitch_sigma_deg)
        pose_sigmas = np.array([rp, rp, math.radians(p.heading_sigma_deg), *([p.position_sigma_m] * 3)])
        pose = gtsam.Pose3(gtsam.Rot3(state.R_enu_body), state.p_enu_m)
        sigma = gtsam.noiseModel.Isotropic.Sigma
        return [
            gtsam.PriorFactorPose3(kx, pose, gtsam.noiseModel.Diagonal.Sigmas(pose_sigmas)),
            gtsam.PriorFactorDouble(ks, 1.0, sigma(1, p.scale_sigma)),
            gtsam.PriorFactorDouble(kb, 0.0, sigma(1, p.bias_sigma_radps)),
            gtsam.PriorFactorDouble(kd, state.drift_mps, sigma(1, p.drift_sigma_mps)),
            gtsam.PriorFactorDouble(ka, 0.0, sigma(1, p.slope_sigma_mps2)),
            gtsam.PriorFactorDouble(kg, 0.0, sigma(1, p.gyro_scale_sigma)),
        ]

    # ----------------------------------------------------------------- motion

    def motion(
        self,
        i: int,
        j: int,
        m: int,
        dt_s: float,
        distance_m: float,
        travel_m: float,
        dpsi_rad: float,
        unobserved_s: float = 0.0,
    ) -> list:
        """Factors from node i (of segment m) to node j over ``dt_s`` (> 0) with wheel distance
        ``distance_m`` (signed), unsigned travel ``travel_m`` and gyro yaw change ``dpsi_rad``, of which
        ``unobserved_s`` seconds lie in gaps of the CAN log (interpolated, so held loosely, never as a
        standstill)."""
        mc = self.config.motion
        xi, di = node_keys(i)
        xj, dj = node_keys(j)
        sm, bm, am, gm = segment_keys(m)
        diag = gtsam.noiseModel.Diagonal.Sigmas
        root = math.sqrt(dt_s)
        forward = mc.wheel_forward_sigma_m + mc.wheel_forward_ratio * abs(distance_m)
        lateral = mc.wheel_lateral_sigma_m
        yaw = math.hypot(mc.gyro_yaw_sigma_floor_rad, mc.gyro_yaw_sigma_rad_per_sqrt_s * root)
        if unobserved_s > 0.0:
            turn = mc.gap_yaw_rate_sigma_radps * unobserved_s
            yaw = math.hypot(yaw, turn)
            forward = math.hypot(forward, mc.gap_speed_sigma_mps * unobserved_s)
            lateral = math.hypot(lateral, 0.5 * turn * abs(distance_m))
        wheel_noise = diag(np.array([forward, lateral, mc.wheel_vertical_sigma_m]))
        rp = mc.roll_pitch_sigma_rad_per_sqrt_s * root
        clock_noise = gtsam.noiseModel.Isotropic.Sigma(1, mc.drift_noise_mps_per_sqrt_s * root)
        clock = factors.clock_drift_factor(di, dj, am, dt_s, clock_noise)
        gyro_noise = diag(np.array([yaw, rp, rp]))
        gyro = factors.gyro_propagation_factor(xi, xj, bm, dpsi_rad, dt_s, gyro_noise, scale_i=gm)
        if mc.standstill and travel_m <= 0.0 and unobserved_s == 0.0:
            # The car cannot turn without rolling: the pose holds, so the gyro factor measures the bias.
            return [clock, gyro, gtsam.BetweenFactorPose3(xi, xj, self._identity, self._standstill)]
        return [clock, gyro, chord_wheel_factor(xi, xj, sm, distance_m, dpsi_rad, wheel_noise)]

    def segment_walk(self, m0: int, m1: int, dt_s: float) -> list:
        """Random walks on S, B, A and G from segment m0 to segment m1, ``dt_s`` apart."""
        mc = self.config.motion
        iso = gtsam.noiseModel.Isotropic.Sigma
        root = math.sqrt(dt_s)
        walks = (
            mc.scale_walk_per_sqrt_s,
            mc.bias_walk_radps_per_sqrt_s,
            mc.slope_walk_mps2_per_sqrt_s,
            mc.gyro_scale_walk_per_sqrt_s,
        )
        return [
            gtsam.BetweenFactorDouble(k0, k1, 0.0, iso(1, w * root))
            for k0, k1, w in zip(segment_keys(m0), segment_keys(m1), walks, strict=True)
        ]

    # ---------------------------------------------------------------- doppler

    def doppler(self, k: int, m: int, epoch: int, wheel_speed_mps: float, yaw_rate_radps: float):
        """The stacked Doppler factor of GNSS ``epoch`` on node ``k`` of segment ``m``, or None without
        usable satellites."""
        cols = np.flatnonzero(self.rows.usable[epoch])
        if cols.size == 0:
            return None
        g = self.inputs.gnss
        noise = gtsam.noiseModel.Robust.Create(
            self._kernel, gtsam.noiseModel.Diagonal.Sigmas(self.rows.sigma_mps[epoch, cols])
        )
        kx, kd = node_keys(k)
        factor = factors.doppler_epoch_factor(
            kx,
            segment_keys(m)[0],
            kd,
            g.prr_mps[epoch, cols],
            g.los_ecef[epoch, cols],
            g.sat.vel_ecef_mps[epoch, cols],
            g.sat_clock_drift_mps[epoch, cols],
            wheel_speed_mps,
            g.R_ecef_enu,
            noise,
            lever_arm_body_m=self.inputs.lever_arm_body_m,
            omega_body_radps=np.array([0.0, 0.0, yaw_rate_radps]),
        )
        return DopplerFactorRecord(k, m, epoch, cols, factor)
