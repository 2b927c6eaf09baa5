"""Correction of a relative trajectory's heading by absolute headings (paper 3.6).

The relative trajectory (visual odometry, or wheel + gyro dead reckoning) is cut into consecutive blocks
of ``window_s`` seconds. For block ``j`` with poses ``k = k_j .. k_{j+1} - 1`` and anchor ``a = k_j - 1``
(the last pose of the previous block; the first block's anchor is pose 0 itself):

1. ``delta_j`` is the circular mean of ``wrap(phi_t - theta_t)`` over the accepted absolute headings
   ``phi_t`` whose times fall inside the block, with ``theta_t`` the *uncorrected* relative yaw
   interpolated at ``t``. Where the headings carry a sigma the mean is weighted by ``1 / sigma^2``: a
   TC window left with three satellites after its exclusions has a sigma several times that of the
   windows around it, and is then likely the one a reflected signal biased (on the demo drive at 9 s:
   3 deg off with sigma 0.6 deg, beside windows of sigma 0.17 deg). A block without an
   accepted heading keeps the previous block's ``delta``
   (``initial_offset_rad`` before the first one). The sign makes the corrected yaw agree with ``phi``.
2. Attitudes get the yaw added on the left, ``R~_k = Rz(delta_j) R_k`` (pitch and roll unchanged).
3. Positions are rotated about the anchor: ``x~_k = Rz(delta_j) (x_k - x_a) + x~_a``, i.e. the paper's
   ``x~_t = R~_0 R_0^-1 (x_t - x_0) + x_0`` with ``R~_0 R_0^-1 = Rz(delta_j)`` and the anchor taken
   from the already corrected trajectory, so the blocks join without a jump.

Every step between poses keeps its length, and the corrected trajectory is continuous.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import Field

from dr_fg.errors import DataError
from dr_fg.frames import rot_zyx, wrap_angle
from dr_fg.staged.config import StagedConfig
from dr_fg.trajectory import Trajectory


class CorrectionConfig(StagedConfig):
    """Block length of the heading correction, s (the paper's 30-frame bundle-adjustment window)."""

    window_s: float = Field(2.0, gt=0.0)


@dataclass(frozen=True)
class HeadingFixes:
    """Absolute headings at GNSS epochs.

    Attributes
    ----------
    t_s : (E,) epoch times, s, on the trajectory's time base.
    heading_rad : (E,) ENU yaw (from east, counter-clockwise), rad; NaN where none.
    accepted : (E,) bool, True where the heading may be used.
    sigma_rad : (E,) 1-sigma of each heading, rad, or None when unknown (equal weights).
    """

    t_s: np.ndarray
    heading_rad: np.ndarray
    accepted: np.ndarray
    sigma_rad: np.ndarray | None = None

    def usable(self) -> np.ndarray:
        """(E,) bool: accepted, finite, and with a positive finite sigma where sigmas are given."""
        ok = np.asarray(self.accepted, dtype=bool) & np.isfinite(self.heading_rad)
        if self.sigma_rad is not None:
            with np.errstate(invalid="ignore"):
                ok &= np.isfinite(self.sigma_rad) & (np.asarray(self.sigma_rad) > 0.0)
        return ok

    def weights(self) -> np.ndarray:
        """(E,) weight of each heading in a block's mean: ``1 / sigma^2``, or 1 without sigmas."""
        if self.sigma_rad is None:
            return np.ones(self.t_s.shape)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(self.usable(), 1.0 / np.asarray(self.sigma_rad, dtype=float) ** 2, 0.0)


@dataclass(frozen=True)
class CorrectionResult:
    """The corrected trajectory and, per block, its start time, yaw offset and number of headings used."""

    trajectory: Trajectory
    block_t0_s: np.ndarray  # (B,)
    offset_rad: np.ndarray  # (B,) delta_j applied to the block
    n_fixes: np.ndarray  # (B,) accepted headings inside the block (0: delta carried over)
    n_fixes_outside: int  # accepted headings outside the trajectory's time span (unused)


def block_offsets(
    traj: Trajectory, fixes: HeadingFixes, window_s: float, initial_offset_rad: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Per-pose block index and per-block (start time, offset, number of headings), see the module text.

    Returns
    -------
    block_of_pose (N,) int, block_t0_s (B,), offset_rad (B,), n_fixes (B,), n_fixes_outside.
    """
    t = traj.t_s
    block_of_pose = np.floor((t - t[0]) / window_s).astype(int)
    n_blocks = int(block_of_pose[-1]) + 1
    use = fixes.usable()
    inside = use & (fixes.t_s >= t[0]) & (fixes.t_s <= t[-1])
    tf = fixes.t_s[inside]
    diff = wrap_angle(fixes.heading_rad[inside] - traj.yaw_at(tf)) if tf.size else np.zeros(0)
    block_of_fix = np.minimum(np.floor((tf - t[0]) / window_s).astype(int), n_blocks - 1)
    n_fixes = np.bincount(block_of_fix, minlength=n_blocks)
    w = fixes.weights()[inside]
    mean = np.arctan2(
        np.bincount(block_of_fix, w * np.sin(diff), n_blocks),
        np.bincount(block_of_fix, w * np.cos(diff), n_blocks),
    )
    # carry the last block's offset forward over blocks without a heading
    last = np.maximum.accumulate(np.where(n_fixes > 0, np.arange(n_blocks), -1))
    offset = np.where(last >= 0, mean[np.clip(last, 0, None)], initial_offset_rad)
    block_t0 = t[0] + window_s * np.arange(n_blocks)
    return block_of_pose, block_t0, offset, n_fixes, int(use.sum() - inside.sum())


def correct_heading(
    traj: Trajectory,
    fixes: HeadingFixes,
    *,
    config: CorrectionConfig | None = None,
    initial_offset_rad: float = 0.0,
) -> CorrectionResult:
    """Correct the yaw of a relative trajectory with absolute headings, block by block.

    Parameters
    ----------
    traj : the relative trajectory (ENU-aligned or not: the offsets absorb a constant yaw misalignment).
    fixes : absolute headings on the trajectory's time base.
    config : block length.
    initial_offset_rad : yaw offset applied until the first block with an accepted heading.

    Returns
    -------
    CorrectionResult with a trajectory at the same times as ``traj``.
    """
    cfg = config or CorrectionConfig()
    traj.check()
    for name in ("t_s", "heading_rad", "accepted", "sigma_rad"):
        if getattr(fixes, name) is not None and getattr(fixes, name).shape != fixes.t_s.shape:
            raise DataError(
                f"heading fixes: {name} has shape {getattr(fixes, name).shape}, expected {fixes.t_s.shape}"
            )
    block_of_pose, block_t0, offset, n_fixes, n_out = block_offsets(
        traj, fixes, cfg.window_s, initial_offset_rad
    )
    delta = offset[block_of_pose]
    Rz = rot_zyx(delta, 0.0, 0.0)
    # each step x_k - x_{k-1} is rotated by the delta of pose k's block: the anchor chain of the module text
    steps = np.einsum("nij,nj->ni", Rz[1:], np.diff(traj.p_enu_m, axis=0))
    p0 = traj.p_enu_m[0]  # the first block turns about the first pose
    p = np.vstack([p0, p0 + np.cumsum(steps, axis=0)])
    R = np.einsum("nij,njk->nik", Rz, traj.R_enu_body)
    return CorrectionResult(Trajectory(traj.t_s.copy(), p, R), block_t0, offset, n_fixes, n_out)
