"""A trajectory of body poses in the drive's local ENU frame, as arrays.

Every estimator of dr-fg returns one, every metric reads one, and a TUM file holds exactly one.
Attitude is ``R_enu_body = Rz(yaw) Ry(pitch) Rx(roll)`` (see :mod:`dr_fg.frames`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from dr_fg.checks import check_time
from dr_fg.errors import DataError
from dr_fg.frames import rot_zyx, yaw_pitch_roll

_ORTHONORMAL_TOL = 1e-6


@dataclass(frozen=True)
class Trajectory:
    """Body poses at increasing times.

    Attributes
    ----------
    t_s : (N,) times, s (GPS seconds for a drive; any common time base for a comparison).
    p_enu_m : (N, 3) body origin in the local ENU frame, m.
    R_enu_body : (N, 3, 3) body-to-ENU rotations.
    """

    t_s: np.ndarray
    p_enu_m: np.ndarray
    R_enu_body: np.ndarray

    @classmethod
    def from_yaw(cls, t_s, p_enu_m, yaw_rad, pitch_rad=0.0, roll_rad=0.0) -> Trajectory:
        """Build from positions (N, 2) or (N, 3) (a missing up component is 0) and yaw (N,), radians.

        Pitch and roll (scalars or (N,)) default to a level body.
        """
        t = np.asarray(t_s, dtype=float)
        p = np.asarray(p_enu_m, dtype=float)
        if p.ndim == 2 and p.shape[1] == 2:
            p = np.column_stack([p, np.zeros(len(p))])
        yaw = np.asarray(yaw_rad, dtype=float)
        R = rot_zyx(yaw, np.broadcast_to(pitch_rad, yaw.shape), np.broadcast_to(roll_rad, yaw.shape))
        return cls(t, p, R)

    def check(self) -> None:
        """Raise :class:`DataError` unless shapes agree, values are finite, times strictly increase and
        every rotation is orthonormal with determinant +1."""
        check_time(self.t_s, None, "trajectory times", first_row=None)
        n = self.t_s.shape[0]
        if self.p_enu_m.shape != (n, 3) or self.R_enu_body.shape != (n, 3, 3):
            raise DataError(
                f"trajectory shapes disagree: t {self.t_s.shape}, p {self.p_enu_m.shape}, "
                f"R {self.R_enu_body.shape}"
            )
        finite = np.isfinite(self.p_enu_m).all(1) & np.isfinite(self.R_enu_body).all((1, 2))
        if not finite.all():
            raise DataError("trajectory pose is not finite", epoch=int(np.flatnonzero(~finite)[0]))
        RtR = np.einsum("nji,njk->nik", self.R_enu_body, self.R_enu_body)
        ortho_err = np.abs(RtR - np.eye(3)).max((1, 2))
        det = np.linalg.det(self.R_enu_body)
        bad = np.flatnonzero((ortho_err > _ORTHONORMAL_TOL) | (det < 0))
        if bad.size:
            raise DataError("trajectory attitude is not a rotation matrix", epoch=int(bad[0]))

    def __len__(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def yaw_rad(self) -> np.ndarray:
        """(N,) yaw of the body x axis from east, counter-clockwise positive, wrapped to [-pi, pi]."""
        return yaw_pitch_roll(self.R_enu_body)[0]

    @property
    def yaw_unwrapped_rad(self) -> np.ndarray:
        """(N,) yaw, unwrapped along the trajectory (continuous; starts in [-pi, pi])."""
        return np.unwrap(self.yaw_rad)

    @property
    def path_length_m(self) -> float:
        """Horizontal (east-north) path length, m."""
        return float(np.linalg.norm(np.diff(self.p_enu_m[:, :2], axis=0), axis=1).sum())

    def _require_inside(self, t_s: np.ndarray) -> None:
        outside = (t_s < self.t_s[0]) | (t_s > self.t_s[-1])
        if outside.any():
            i = int(np.flatnonzero(outside)[0])
            raise DataError(
                f"time {float(t_s[i])!r} is outside the trajectory's span "
                f"[{float(self.t_s[0])!r}, {float(self.t_s[-1])!r}]",
                epoch=i,
            )

    def position_at(self, t_s) -> np.ndarray:
        """Positions (M, 3) at times ``t_s`` (M,), linear between poses; times must lie in the span."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        self._require_inside(t)
        return np.column_stack([np.interp(t, self.t_s, self.p_enu_m[:, k]) for k in range(3)])

    def yaw_at(self, t_s) -> np.ndarray:
        """Yaw (M,) at times ``t_s``, linear in the unwrapped yaw, result wrapped to [-pi, pi)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        self._require_inside(t)
        yaw = np.interp(t, self.t_s, self.yaw_unwrapped_rad)
        return (yaw + np.pi) % (2.0 * np.pi) - np.pi

    def interpolate(self, t_s) -> Trajectory:
        """The trajectory at times ``t_s`` (strictly increasing, inside the span): positions linear,
        attitude by spherical linear interpolation (which keeps yaw linear for a level body)."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        p = self.position_at(t)
        if len(self) == 1:
            R = np.repeat(self.R_enu_body, t.size, axis=0)
        else:
            R = Slerp(self.t_s, Rotation.from_matrix(self.R_enu_body))(t).as_matrix()
        return Trajectory(t, p, R)

    def crop(self, t_min_s: float, t_max_s: float) -> Trajectory:
        """The poses with ``t_min_s <= t <= t_max_s``."""
        keep = (self.t_s >= t_min_s) & (self.t_s <= t_max_s)
        return Trajectory(self.t_s[keep], self.p_enu_m[keep], self.R_enu_body[keep])


def align_start(traj: Trajectory, *, p0_enu_m, yaw0_rad: float) -> Trajectory:
    """Move ``traj`` rigidly so its first pose is at ``p0_enu_m`` (3,) with yaw ``yaw0_rad``: rotation
    about up by ``yaw0 - yaw_0`` about the first position, then translation."""
    traj.check()
    p0 = np.asarray(p0_enu_m, dtype=float).ravel()
    if p0.shape != (3,) or not np.isfinite(p0).all() or not np.isfinite(yaw0_rad):
        raise DataError(f"initial pose must be a finite 3-D position and a yaw, got {p0}, {yaw0_rad}")
    Rz = rot_zyx(yaw0_rad - traj.yaw_rad[0], 0.0, 0.0)
    p = (traj.p_enu_m - traj.p_enu_m[0]) @ Rz.T + p0
    return Trajectory(traj.t_s.copy(), p, np.einsum("ij,njk->nik", Rz, traj.R_enu_body))
