"""Arrays out of the joint graph: trajectories, per-node sensor states and the NLOS rejections."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import gtsam
import numpy as np

from dr_fg.graph.builder import DopplerFactorRecord, NodeState, node_keys, segment_keys
from dr_fg.trajectory import Trajectory


@dataclass(frozen=True)
class NodeSeries:
    """Per-node states as arrays (N,): times and the sensor states; ``trajectory`` holds the poses."""

    t_s: np.ndarray
    wheel_scale: np.ndarray
    gyro_bias_radps: np.ndarray
    gyro_scale_correction: np.ndarray
    clock_drift_mps: np.ndarray
    clock_drift_slope_mps2: np.ndarray
    trajectory: Trajectory

    @classmethod
    def from_states(cls, t_s: np.ndarray, states: Sequence[NodeState]) -> NodeSeries:
        """From one :class:`NodeState` per node."""
        col = lambda name: np.array([getattr(s, name) for s in states], dtype=float)  # noqa: E731
        R = np.array([s.R_enu_body for s in states]).reshape(-1, 3, 3)
        p = np.array([s.p_enu_m for s in states]).reshape(-1, 3)
        return cls(
            t_s=np.asarray(t_s, dtype=float),
            wheel_scale=col("scale"),
            gyro_bias_radps=col("bias_radps"),
            gyro_scale_correction=col("gyro_scale"),
            clock_drift_mps=col("drift_mps"),
            clock_drift_slope_mps2=col("slope_mps2"),
            trajectory=Trajectory(np.asarray(t_s, dtype=float), p, R),
        )

    @classmethod
    def from_values(cls, t_s: np.ndarray, segment: np.ndarray, values: gtsam.Values) -> NodeSeries:
        """From a Values holding nodes ``0 .. N-1`` of segments ``segment`` (N,)."""
        states = [NodeState.from_values(values, k, int(m)) for k, m in enumerate(segment.tolist())]
        return cls.from_states(t_s, states)

    def arrays(self) -> dict[str, np.ndarray]:
        """The ``states_<method>.npz`` series."""
        return {
            "t_s": self.t_s,
            "wheel_scale": self.wheel_scale,
            "gyro_bias_radps": self.gyro_bias_radps,
            "gyro_scale_correction": self.gyro_scale_correction,
            "clock_drift_mps": self.clock_drift_mps,
            "clock_drift_slope_mps2": self.clock_drift_slope_mps2,
        }


def rejected_measurements(
    records: Sequence[DopplerFactorRecord], series: NodeSeries, shape: tuple[int, int], threshold: float
) -> np.ndarray:
    """(E, S) bool: measurements whose robust weight at the final states is below ``threshold``."""
    out = np.zeros(shape, dtype=bool)
    tr = series.trajectory
    for rec in records:
        k = rec.node
        kx, kd = node_keys(k)
        ks = segment_keys(rec.segment)[0]
        v = gtsam.Values()
        v.insert(kx, pose3=gtsam.Pose3(gtsam.Rot3(tr.R_enu_body[k]), tr.p_enu_m[k]))
        v.insert(ks, c=float(series.wheel_scale[k]))
        v.insert(kd, c=float(series.clock_drift_mps[k]))
        out[rec.epoch, rec.columns] = rec.factor.robust_weights(v) < threshold
    return out
