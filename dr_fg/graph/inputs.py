"""What the joint graph reads: GNSS epochs, the CAN stream (integrated between node times) and the camera.

Node times are GNSS epochs and camera keyframes. CAN samples between two nodes enter the factors only
through integrals: the wheel distance, the summed yaw rate times dt and the distance travelled (which
tells a standstill). The integrals are trapezoidal over the CAN samples and linear between them
(:func:`dr_fg.vo.pipeline.wheel_distance_at`, :func:`dr_fg.staged.dead_reckoning.gyro_heading_at`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dr_fg.errors import DataError
from dr_fg.io.containers import Drive, gaps, time_in_gaps
from dr_fg.products import GnssProducts
from dr_fg.staged.dead_reckoning import gyro_heading_at
from dr_fg.vo.pipeline import FrameSource, wheel_distance_at


@dataclass(frozen=True)
class JointInputs:
    """The measurements of one drive, as the joint graph reads them.

    Attributes
    ----------
    gnss : GNSS products (pseudorange rates, lines of sight, satellite states, C/N0 via ``gnss.obs``).
    can_t_s, wheel_speed_mps, yaw_rate_radps : CAN samples (N,) as the car reports them, s, m/s, rad/s.
    lever_arm_body_m : (3,) antenna position in the body frame, m.
    p0_enu_m : (3,) start position (the first GNSS fix or the origin), m, ENU.
    camera : camera frames with calibration, or None (no landmarks).
    """

    gnss: GnssProducts
    can_t_s: np.ndarray
    wheel_speed_mps: np.ndarray
    yaw_rate_radps: np.ndarray
    lever_arm_body_m: np.ndarray
    p0_enu_m: np.ndarray
    camera: FrameSource | None = None

    @classmethod
    def from_drive(cls, drive: Drive, gnss: GnssProducts, *, p0_enu_m, camera: bool = True) -> JointInputs:
        """The measurements of a loaded drive (its camera only when ``camera`` and present)."""
        return cls(
            gnss=gnss,
            can_t_s=drive.can.t_s,
            wheel_speed_mps=drive.can.wheel_speed_mps,
            yaw_rate_radps=drive.can.yaw_rate_radps,
            lever_arm_body_m=np.asarray(drive.antenna_lever_arm_m, dtype=float),
            p0_enu_m=np.asarray(p0_enu_m, dtype=float),
            camera=drive.camera if camera else None,
        )


@dataclass(frozen=True)
class CanIntegrals:
    """CAN integrals from the first CAN sample to given times (all (M,) for M query times).

    Attributes
    ----------
    t_s : query times, s.
    distance_m : signed wheel distance, m (unscaled).
    travel_m : unsigned wheel distance, m (zero growth = the wheels stand still).
    yaw_rad : integrated measured yaw rate, rad (bias not removed).
    wheel_speed_mps, yaw_rate_radps : the CAN speed and rate at the query times (linear interpolation).
    unobserved_s : time spent in the CAN log's gaps (:func:`dr_fg.io.containers.gaps`) up to each query
        time, s: over a gap the integrals above only interpolate.
    in_gap : whether each query time lies strictly inside a gap.
    """

    t_s: np.ndarray
    distance_m: np.ndarray
    travel_m: np.ndarray
    yaw_rad: np.ndarray
    wheel_speed_mps: np.ndarray
    yaw_rate_radps: np.ndarray
    unobserved_s: np.ndarray
    in_gap: np.ndarray

    @classmethod
    def at(cls, inputs: JointInputs, t_s: np.ndarray) -> CanIntegrals:
        """Integrals at ``t_s`` (inside the CAN span; raises DataError otherwise)."""
        t = np.asarray(t_s, dtype=float)
        ct, v, w = inputs.can_t_s, inputs.wheel_speed_mps, inputs.yaw_rate_radps
        outside = np.flatnonzero((t < ct[0]) | (t > ct[-1]))
        if outside.size:
            raise DataError("time outside the CAN span", epoch=float(t[outside[0]]))
        g = gaps(ct)
        inside = (t[:, None] > g[None, :, 0]) & (t[:, None] < g[None, :, 1])
        return cls(
            t_s=t,
            distance_m=wheel_distance_at(t, ct, v),
            travel_m=wheel_distance_at(t, ct, np.abs(v)),
            yaw_rad=gyro_heading_at(ct, w, t),
            wheel_speed_mps=np.interp(t, ct, v),
            yaw_rate_radps=np.interp(t, ct, w),
            unobserved_s=time_in_gaps(g, t),
            in_gap=inside.any(axis=1),
        )
