"""Correction of a relative trajectory's heading by absolute headings (paper 3.6).

The relative trajectory (visual odometry, or wheel + gyro dead reckoning) is cut into consecutive blocks
of ``window_s`` seconds from its first pose, and afresh from each *restart* (below), so that no block
holds headings from both sides of one. For block ``j`` with poses ``k = k_j .. k_{j+1} - 1`` and
anchor ``a = k_j - 1`` (the last pose of the previous block; the first block's anchor is pose 0):

1. ``delta_j`` is the circular mean of ``wrap(phi_t - theta_t)`` over the accepted absolute headings
   ``phi_t`` whose times fall inside the block, with ``theta_t`` the *uncorrected* relative yaw
   interpolated at ``t`` plus the trajectory's crab angle (:func:`crab_angle_rad`; a Doppler heading
   is a direction of travel, and a VO whose camera yaw is misaligned travels at that angle to its
   attitude). A heading whose ``wrap(phi_t - theta_t)`` differs from the last block's ``delta`` by
   more than the outlier gate (``CorrectionConfig.outlier_gate_deg``, widening with the time since
   that block) is not used, and counted (``gate_outliers``). Where the headings carry a sigma the mean
   is weighted by ``1 / sigma^2``: a TC window left with three satellites after its exclusions has a
   sigma several times that of the windows around it, and is then likely the one a reflected signal
   biased (on the demo drive at 9 s: 3 deg off with sigma 0.6 deg, beside windows of sigma 0.17 deg).
   A block without a used heading keeps the previous block's ``delta`` (``initial_offset_rad``
   before the first one). The sign makes the corrected yaw agree with ``phi``. After a *restart* (a
   time from which the relative trajectory's heading no longer follows from before it: the end of a
   gap in the CAN log, for dead reckoning) the last ``delta`` is not known to hold: the gate is off
   until the next used heading, and the blocks from the restart up to it take that heading's block
   ``delta``, as the start takes the first one's. The step that ends at the restart (across the gap)
   is turned by the mean of the two ``delta`` either side: a dead reckoning's heading error grows
   across the gap, and its step there runs along the mean of the headings at its ends.
2. Attitudes get the yaw added on the left, ``R~_k = Rz(delta_j) R_k`` (pitch and roll unchanged).
3. Positions are rotated about the anchor: ``x~_k = Rz(delta_j) (x_k - x_a) + x~_a``, i.e. the paper's
   ``x~_t = R~_0 R_0^-1 (x_t - x_0) + x_0`` with ``R~_0 R_0^-1 = Rz(delta_j)`` and the anchor taken
   from the already corrected trajectory, so the blocks join without a jump.

Every step between poses keeps its length, and the corrected trajectory is continuous.

Beyond the paper, ``CorrectionConfig.offset = "smoothed"`` takes the block offsets of step 1 as noisy
measurements of a random-walk offset (:mod:`dr_fg.staged.offset_smoother`), whose intensity the
headings themselves give by maximum likelihood; each pose then turns by the smoothed offset
interpolated at its time, within the stretch between restarts it lies in.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydantic import Field

from dr_fg.errors import ConfigError, DataError
from dr_fg.frames import rot_zyx, wrap_angle
from dr_fg.staged.config import StagedConfig
from dr_fg.staged.offset_smoother import fit_noise, smooth_offsets
from dr_fg.trajectory import Trajectory


class CorrectionConfig(StagedConfig):
    """Heading correction: block length, s (the paper's 30-frame bundle-adjustment window), and whether
    the relative trajectory's crab angle is removed first."""

    window_s: float = Field(2.0, gt=0.0)
    remove_crab: bool = Field(
        True,
        description="Compare the absolute headings (directions of travel, from Doppler) with the "
        "relative trajectory's attitude yaw plus its crab angle (crab_angle_rad: how its own travel "
        "runs against its attitude; ~0 for a car, the camera's yaw misalignment for a VO that does not "
        "remove it itself). Without it the correction turns a misalignment into cross-track drift: with "
        "the demo drive's camera mounting 1 deg off, vo+gps-tc is 0.089 m per 100 m with it and 0.107 "
        "without, although the VO's non-holonomic constraint already takes up most of the angle.",
    )
    gate_outliers: bool = Field(
        True,
        description="Skip (and count) a heading further than outlier_gate_deg from the relative heading "
        "plus the last offset: a reflected conventional fix can pass every acceptance test 60-130 deg "
        "off with a sigma below 1 deg (simulated seed 3), and alone it turns a whole block. False: "
        "every accepted heading is used (the paper).",
    )
    outlier_gate_deg: float = Field(10.0, gt=0.0, description="The outlier gate, deg.")
    outlier_gate_growth_degps: float = Field(
        0.5,
        ge=0.0,
        description="The gate widens by this per second since the last block with a used heading, so a "
        "relative trajectory that drifted through an outage is caught up with.",
    )
    offset: Literal["block", "smoothed"] = Field(
        "block",
        description="'block': each block turns by its own headings' mean offset (the paper). "
        "'smoothed': the block offsets smoothed as a random walk (dr_fg.staged.offset_smoother), so a "
        "relative trajectory that drifts little averages the absolute headings' noise over many blocks.",
    )
    offset_walk_rad2ps: float | None = Field(
        None,
        gt=0.0,
        description="The random walk's intensity for 'smoothed', rad^2/s, with the headings' sigmas as "
        "stated and no turn term; None: the intensity, the turn term and the sigmas' scale under which "
        "the block offsets are most likely.",
    )


def crab_angle_rad(
    traj: Trajectory, *, chord_m: float = 5.0, min_speed_mps: float = 2.0, max_turn_deg: float = 3.0
) -> float:
    """Median angle (rad) of a relative trajectory's travel against its attitude.

    For every pose, the chord to the first pose ``chord_m`` of path further is compared with the mean
    yaw of its two ends, over chords driven at ``min_speed_mps`` or faster that turn by less than
    ``max_turn_deg``: a visual odometry's position noise dominates shorter or slower chords, and a
    changing curvature biases turning ones. 0.0 when fewer than 20 chords qualify. It is one angle for
    the whole trajectory given (a camera's misalignment is fixed); an online user would estimate it over
    the history so far.
    """
    xy = traj.p_enu_m[:, :2]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    j = np.searchsorted(s, s + chord_m)
    i = np.flatnonzero(j < s.size)
    j = j[i]
    yaw = traj.yaw_unwrapped_rad
    ok = (traj.t_s[j] - traj.t_s[i] <= chord_m / min_speed_mps) & (
        np.abs(yaw[j] - yaw[i]) < np.radians(max_turn_deg)
    )
    if ok.sum() < 20:
        return 0.0
    i, j = i[ok], j[ok]
    d = xy[j] - xy[i]
    return float(np.median(wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - 0.5 * (yaw[i] + yaw[j]))))


def removed_crab_rad(traj: Trajectory, config: CorrectionConfig) -> float:
    """The crab angle the correction removes from ``traj``: :func:`crab_angle_rad`, or 0 when
    ``config.remove_crab`` is off. The start yaw of a corrected method must use the same angle."""
    return crab_angle_rad(traj) if config.remove_crab else 0.0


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
    n_fixes: np.ndarray  # (B,) headings used in the block (0: delta carried over)
    n_fixes_outside: int  # accepted headings outside the trajectory's time span (unused)
    crab_rad: float = 0.0  # the relative trajectory's crab angle that was removed (crab_angle_rad)
    n_fixes_gated: int = 0  # accepted headings outside the outlier gate (unused)
    walk_rad2ps: float | None = None  # the random walk's intensity of a smoothed correction, rad^2/s
    turn_walk: float | None = None  # its variance per squared angle turned
    variance_scale: float | None = None  # and the scale of its headings' variances
    n_blocks_outliers: int = 0  # blocks whose offset the smoothed correction left out as an outlier


def _restarts_inside(t_s: np.ndarray, restarts_t_s) -> np.ndarray:
    """The restart times (sorted) after the first pose and up to the last, s."""
    restarts = np.sort(np.asarray(restarts_t_s, dtype=float).ravel())
    return restarts[(restarts > t_s[0]) & (restarts <= t_s[-1])]


@dataclass(frozen=True)
class Blocks:
    """The blocks of a correction: which block each pose is in, and per block its start time, stretch
    (the restarts before it), offset, number of headings used, their weighted mean time and the
    variance of one of them (``1 / mean weight``; both NaN without a used heading). The fixes outside
    the trajectory's span and outside the outlier gate are counted."""

    of_pose: np.ndarray  # (N,) int
    t0_s: np.ndarray  # (B,)
    stretch: np.ndarray  # (B,) int
    offset_rad: np.ndarray  # (B,)
    n_fixes: np.ndarray  # (B,) int
    t_fix_s: np.ndarray  # (B,)
    fix_var_rad2: np.ndarray  # (B,)
    n_fixes_outside: int
    n_fixes_gated: int


def block_offsets(
    traj: Trajectory,
    fixes: HeadingFixes,
    window_s: float,
    initial_offset_rad: float = 0.0,
    crab_rad: float = 0.0,
    gate_deg: float | None = None,
    gate_growth_degps: float = 0.0,
    restarts_t_s=(),
) -> Blocks:
    """The blocks of the module text's step 1; the relative heading compared with the fixes is the yaw
    plus ``crab_rad``. With ``gate_deg``, a heading whose offset differs from the last block's by more
    than ``gate_deg + gate_growth_degps * (seconds since that block)`` is not used. ``restarts_t_s``:
    the restarts of the module text, s."""
    t = traj.t_s
    restarts = _restarts_inside(t, restarts_t_s)
    # each stretch between restarts has its own blocks, so that none mixes headings from either side
    stretch_t0 = np.concatenate([[t[0]], restarts])
    length = np.append(restarts, t[-1]) - stretch_t0
    n_in = np.maximum(np.ceil(length / window_s), 1).astype(int)
    n_in[-1] = int(np.floor(length[-1] / window_s)) + 1  # the last pose opens a block of its own
    first = np.concatenate([[0], np.cumsum(n_in)[:-1]])

    def block_of(x: np.ndarray) -> np.ndarray:
        k = np.searchsorted(restarts, x, side="right")
        return first[k] + np.minimum(np.floor((x - stretch_t0[k]) / window_s).astype(int), n_in[k] - 1)

    block_of_pose = block_of(t)
    n_blocks = int(n_in.sum())
    block_t0 = np.concatenate([s + window_s * np.arange(n) for s, n in zip(stretch_t0, n_in, strict=True)])
    stretch = np.repeat(np.arange(n_in.size), n_in)
    use = fixes.usable()
    inside = use & (fixes.t_s >= t[0]) & (fixes.t_s <= t[-1])
    tf = fixes.t_s[inside]
    diff = wrap_angle(fixes.heading_rad[inside] - traj.yaw_at(tf) - crab_rad) if tf.size else np.zeros(0)
    block_of_fix = block_of(tf)
    w = fixes.weights()[inside]
    offset = np.empty(n_blocks)
    n_fixes = np.zeros(n_blocks, dtype=int)
    t_fix, var = np.full(n_blocks, np.nan), np.full(n_blocks, np.nan)
    n_gated = 0
    by_block = np.argsort(block_of_fix, kind="stable")
    starts = np.searchsorted(block_of_fix[by_block], np.arange(n_blocks + 1))
    last, t_last = initial_offset_rad, t[0]  # a block without a used heading keeps the last offset
    block_of_restart = first[1:]
    unknown_from = None  # the first block after a restart that has not had a used heading yet
    for j in range(n_blocks):
        if np.any(block_of_restart == j):
            unknown_from = j
        sel = by_block[starts[j] : starts[j + 1]]
        if gate_deg is not None and sel.size and unknown_from is None:
            gate = np.radians(gate_deg + gate_growth_degps * (block_t0[j] - t_last))
            keep = np.abs(wrap_angle(diff[sel] - last)) <= gate
            n_gated += int(np.count_nonzero(~keep))
            sel = sel[keep]
        if sel.size:
            d, ws = diff[sel], w[sel]
            last = float(np.arctan2(np.sum(ws * np.sin(d)), np.sum(ws * np.cos(d))))
            t_last = block_t0[j] + window_s
            n_fixes[j] = sel.size
            t_fix[j], var[j] = np.sum(ws * tf[sel]) / np.sum(ws), 1.0 / np.mean(ws)
            if unknown_from is not None:
                offset[unknown_from:j] = last
                unknown_from = None
        offset[j] = last
    n_outside = int(use.sum() - inside.sum())
    return Blocks(block_of_pose, block_t0, stretch, offset, n_fixes, t_fix, var, n_outside, n_gated)


def correct_heading(
    traj: Trajectory,
    fixes: HeadingFixes,
    *,
    config: CorrectionConfig | None = None,
    initial_offset_rad: float = 0.0,
    restarts_t_s=(),
) -> CorrectionResult:
    """Correct the yaw of a relative trajectory with absolute headings, block by block.

    Parameters
    ----------
    traj : the relative trajectory (ENU-aligned or not: the offsets absorb a constant yaw misalignment).
    fixes : absolute headings on the trajectory's time base.
    config : block length.
    initial_offset_rad : yaw offset applied until the first block with an accepted heading.
    restarts_t_s : times (s) after which the trajectory's heading no longer follows from before (module
        text).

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
    if cfg.offset == "smoothed" and fixes.sigma_rad is None:
        raise ConfigError("the smoothed heading correction needs each heading's sigma; these have none")
    crab = removed_crab_rad(traj, cfg)
    blocks = block_offsets(
        traj,
        fixes,
        cfg.window_s,
        initial_offset_rad,
        crab,
        cfg.outlier_gate_deg if cfg.gate_outliers else None,
        cfg.outlier_gate_growth_degps,
        restarts_t_s,
    )
    offset, noise, n_outliers = blocks.offset_rad, (None, None, None), 0
    delta = offset[blocks.of_pose]
    if cfg.offset == "smoothed":
        span = np.radians(2.0 * cfg.outlier_gate_deg) if cfg.gate_outliers else 2.0 * np.pi
        offset, delta, noise, n_outliers = _smoothed(traj, blocks, delta, cfg.offset_walk_rad2ps, span)
    Rz = rot_zyx(delta, 0.0, 0.0)
    # each step x_k - x_{k-1} is rotated by the delta of pose k's block: the anchor chain of the module
    # text; a step that ends at a restart (it crosses a CAN gap) takes the mean of the deltas either side
    step_delta = delta[1:].copy()
    for i in np.searchsorted(traj.t_s, _restarts_inside(traj.t_s, restarts_t_s), side="left"):
        step_delta[i - 1] = delta[i - 1] + 0.5 * wrap_angle(delta[i] - delta[i - 1])
    steps = np.einsum("nij,nj->ni", rot_zyx(step_delta, 0.0, 0.0), np.diff(traj.p_enu_m, axis=0))
    p0 = traj.p_enu_m[0]  # the first block turns about the first pose
    p = np.vstack([p0, p0 + np.cumsum(steps, axis=0)])
    R = np.einsum("nij,njk->nik", Rz, traj.R_enu_body)
    return CorrectionResult(
        Trajectory(traj.t_s.copy(), p, R),
        blocks.t0_s,
        offset,
        blocks.n_fixes,
        blocks.n_fixes_outside,
        crab,
        blocks.n_fixes_gated,
        *noise,
        n_outliers,
    )


def _smoothed(traj: Trajectory, blocks: Blocks, delta, walk_rad2ps, outlier_span_rad):
    """(per-block offset, per-pose offset, (intensity, turn term, variance scale), outliers) of the
    smoothed correction: the blocks with used headings are the smoother's measurements, the angle
    turned between them the relative trajectory's, and each pose of a stretch takes the smoothed offset
    interpolated at its time (before the stretch's first measurement the first's, after its last the
    last's). Only the blocks before the drive's first used heading keep ``initial_offset_rad``.
    ``outlier_span_rad``: the outlier gate's span."""
    t_s = traj.t_s
    nodes = np.flatnonzero(blocks.n_fixes > 0)
    t_node = blocks.t_fix_s[nodes]
    z = np.unwrap(blocks.offset_rad[nodes])
    segment = blocks.stretch[nodes]
    var = blocks.fix_var_rad2[nodes]
    turn = np.interp(t_node, t_s, traj.yaw_unwrapped_rad)
    if walk_rad2ps is None:
        noise = fit_noise(t_node, z, var, segment, turn_rad=turn, outlier_span_rad=outlier_span_rad)
    else:
        noise = (walk_rad2ps, 0.0, 1.0)
    x, inlier = smooth_offsets(
        t_node,
        z,
        var,
        noise[0],
        segment,
        turn_rad=turn,
        turn_walk=noise[1],
        variance_scale=noise[2],
        outlier_span_rad=outlier_span_rad,
    )
    offset, delta = blocks.offset_rad.copy(), delta.copy()
    offset[nodes] = wrap_angle(x)
    pose_segment = blocks.stretch[blocks.of_pose]
    for k in np.unique(segment):
        sel = (pose_segment == k) & (blocks.of_pose >= nodes[0])
        delta[sel] = wrap_angle(np.interp(t_s[sel], t_node[segment == k], x[segment == k]))
    return offset, delta, noise, int(np.count_nonzero(~inlier))
