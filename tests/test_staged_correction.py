"""VO heading correction (paper 3.6) on synthetic relative trajectories with a known heading error."""

from __future__ import annotations

import numpy as np
import pytest
from test_staged_synthetic import T0_GPS_S, Truth, drifting_vo

from dr_fg.errors import DataError
from dr_fg.evaluate import evaluate_trajectory, piece_errors
from dr_fg.frames import rot_zyx, wrap_angle, yaw_pitch_roll
from dr_fg.staged.correction import CorrectionConfig, HeadingFixes, correct_heading, crab_angle_rad
from dr_fg.staged.methods import align_start, initial_yaw_rad
from dr_fg.trajectory import Trajectory

TRUTH = Truth()
DURATION_S = 60.0
TRUE = TRUTH.trajectory(DURATION_S)
T_VO = T0_GPS_S + np.arange(0.0, DURATION_S, 1 / 15)
T_GNSS = T0_GPS_S + np.arange(0.0, DURATION_S, 0.05)
# The exact checks compare the fixes with the VO yaw alone, as the paper does; removing the crab angle
# (default, tested at the end) changes these VOs, which travel along their attitude, by its estimate
# (~1e-4 rad). The outlier gate (on) drops none of their true headings.
YAW_ALONE = CorrectionConfig(remove_crab=False)


def true_fixes(accepted=None):
    yaw = TRUTH.yaw(T_GNSS - T0_GPS_S)
    return HeadingFixes(T_GNSS, wrap_angle(yaw), np.ones(T_GNSS.size, bool) if accepted is None else accepted)


def aligned_vo(drift_radps):
    vo = drifting_vo(TRUE, T_VO, drift_radps)
    return align_start(vo, p0_enu_m=TRUE.p_enu_m[0], yaw0_rad=TRUTH.yaw0_rad)


def loop_reference(traj: Trajectory, fixes: HeadingFixes, window_s: float) -> Trajectory:
    """The module's definition written as a plain loop over blocks: x~ = Rz(d)(x - x_a) + x~_a."""
    t, p, R = traj.t_s, traj.p_enu_m, traj.R_enu_body
    yaw_vo = np.unwrap(traj.yaw_rad)
    block = np.floor((t - t[0]) / window_s)
    fix_block = np.floor((fixes.t_s - t[0]) / window_s)
    p_out, R_out = p.copy(), R.copy()
    delta, anchor = 0.0, 0
    for j in np.unique(block):
        sel = fixes.accepted & (fix_block == j) & (fixes.t_s <= t[-1])
        if sel.any():
            d = wrap_angle(fixes.heading_rad[sel] - np.interp(fixes.t_s[sel], t, yaw_vo))
            delta = np.arctan2(np.sin(d).sum(), np.cos(d).sum())
        Rz = rot_zyx(delta, 0.0, 0.0)
        poses = np.flatnonzero(block == j)
        for i in poses:
            p_out[i] = Rz @ (p[i] - p[anchor]) + p_out[anchor]
            R_out[i] = Rz @ R[i]
        anchor = poses[-1]
    return Trajectory(t, p_out, R_out)


def test_constant_heading_error_is_removed_exactly():
    vo = drifting_vo(TRUE, T_VO, 0.0)
    vo = align_start(vo, p0_enu_m=TRUE.p_enu_m[0], yaw0_rad=TRUTH.yaw0_rad + np.radians(4.0))
    res = correct_heading(vo, true_fixes(), config=YAW_ALONE)
    ref = TRUE.interpolate(T_VO)
    # 2e-5 rad: the VO yaw is interpolated linearly between its 15 Hz poses at the fix times
    assert np.allclose(res.offset_rad, np.radians(-4.0), atol=2e-5)
    assert np.abs(res.trajectory.p_enu_m - ref.p_enu_m).max() < 5e-3
    assert np.abs(wrap_angle(res.trajectory.yaw_rad - ref.yaw_rad)).max() < 2e-5


def test_drifting_vo_is_corrected_block_by_block_as_defined():
    drift = np.radians(0.1)  # 6 deg per minute
    vo = aligned_vo(drift)
    fixes = true_fixes()
    res = correct_heading(vo, fixes, config=YAW_ALONE)
    expected = loop_reference(vo, fixes, 2.0)
    assert np.abs(res.trajectory.p_enu_m - expected.p_enu_m).max() < 1e-9
    assert np.abs(res.trajectory.R_enu_body - expected.R_enu_body).max() < 1e-12
    # within a block the yaw error is at most the drift over one block
    ref = TRUE.interpolate(T_VO)
    yaw_err = wrap_angle(res.trajectory.yaw_rad - ref.yaw_rad)
    assert np.abs(yaw_err).max() <= drift * 2.0 + 1e-6
    # the trajectory stays continuous: every step keeps its length
    assert np.allclose(
        np.linalg.norm(np.diff(res.trajectory.p_enu_m, axis=0), axis=1),
        np.linalg.norm(np.diff(vo.p_enu_m, axis=0), axis=1),
    )
    before = evaluate_trajectory(vo, TRUE)["error_per_100m_m"]
    after = evaluate_trajectory(res.trajectory, TRUE)["error_per_100m_m"]
    assert before > 3.0 and after < 0.2


def test_pitch_and_roll_are_left_alone():
    vo = aligned_vo(np.radians(0.1))
    tilt = rot_zyx(0.0, np.radians(2.0), np.radians(-1.0))
    tilted = Trajectory(vo.t_s, vo.p_enu_m, vo.R_enu_body @ tilt)
    res = correct_heading(tilted, true_fixes())
    _, pitch0, roll0 = yaw_pitch_roll(tilted.R_enu_body)
    _, pitch1, roll1 = yaw_pitch_roll(res.trajectory.R_enu_body)
    assert np.allclose(pitch1, pitch0, atol=1e-12) and np.allclose(roll1, roll0, atol=1e-12)
    assert np.allclose(res.trajectory.p_enu_m[:, 2], tilted.p_enu_m[:, 2])


def test_blocks_without_accepted_heading_carry_the_last_offset():
    vo = aligned_vo(np.radians(0.1))
    tau = T_GNSS - T0_GPS_S
    accepted = (tau < 10.0) | (tau >= 30.0)
    res = correct_heading(
        vo, true_fixes(accepted), config=CorrectionConfig(window_s=2.0), initial_offset_rad=0.123
    )
    assert np.all(res.n_fixes[5:15] == 0) and np.all(res.n_fixes[:5] == 40)
    assert np.allclose(res.offset_rad[5:15], res.offset_rad[4])
    late = correct_heading(vo, true_fixes(tau >= 30.0), initial_offset_rad=0.123)
    assert np.allclose(late.offset_rad[:15], 0.123)
    outside = HeadingFixes(np.array([T_VO[0] - 1.0, T_VO[-1] + 1.0]), np.zeros(2), np.ones(2, bool))
    assert correct_heading(vo, outside).n_fixes_outside == 2


def test_headings_are_weighted_by_their_sigma():
    """Per 2 s block, 10 of 40 headings 3 deg off with sigma 0.6 deg, the rest true with sigma 0.15 deg:
    the block offset is the inverse-variance circular mean, and equal weights follow the biased ones."""
    vo = aligned_vo(0.0)
    fixes = true_fixes()
    biased = (np.arange(T_GNSS.size) % 40) < 10
    heading = wrap_angle(fixes.heading_rad + np.where(biased, np.radians(3.0), 0.0))
    sigma = np.where(biased, np.radians(0.6), np.radians(0.15))
    weighted = correct_heading(vo, HeadingFixes(T_GNSS, heading, fixes.accepted, sigma), config=YAW_ALONE)
    plain = correct_heading(vo, HeadingFixes(T_GNSS, heading, fixes.accepted), config=YAW_ALONE)
    w_bad, w_good = 10 / 0.6**2, 30 / 0.15**2
    expected = np.arctan2(w_bad * np.sin(np.radians(3.0)), w_bad * np.cos(np.radians(3.0)) + w_good)
    full = weighted.n_fixes == 40  # the last block misses its last heading (past the VO's end)
    assert full.sum() == full.size - 1
    # 2e-5 rad: the VO yaw is interpolated linearly between its 15 Hz poses at the fix times
    assert np.allclose(weighted.offset_rad[full], expected, atol=2e-5)
    assert np.degrees(np.abs(weighted.offset_rad)).max() < 0.2
    assert np.degrees(np.abs(plain.offset_rad)).min() > 0.7
    # a heading whose sigma is not finite is not usable
    sigma[5] = np.nan
    assert not HeadingFixes(T_GNSS, heading, fixes.accepted, sigma).usable()[5]


def test_mismatched_fixes_raise():
    vo = aligned_vo(0.0)
    with pytest.raises(DataError, match="accepted"):
        correct_heading(vo, HeadingFixes(T_GNSS, np.zeros(T_GNSS.size), np.ones(3, bool)))
    with pytest.raises(DataError, match="sigma_rad"):
        n = T_GNSS.size
        correct_heading(vo, HeadingFixes(T_GNSS, np.zeros(n), np.ones(n, bool), np.ones(3)))


def crabbing(traj: Trajectory, misalignment_rad: float) -> Trajectory:
    """The trajectory with its attitude turned about up by ``misalignment_rad`` and its positions kept:
    what a VO reports when the camera's yaw relative to the body is off by that much."""
    return Trajectory(traj.t_s, traj.p_enu_m, rot_zyx(misalignment_rad, 0.0, 0.0) @ traj.R_enu_body)


def test_the_crab_angle_is_the_travel_direction_against_the_attitude():
    on_path = TRUE.interpolate(T_VO)
    # chords of 5-5.8 m (15 Hz poses) turning by < 3 deg: their direction is the mean yaw of their
    # ends to a few 1e-4 rad
    assert abs(crab_angle_rad(on_path)) < 3e-4
    assert crab_angle_rad(crabbing(on_path, np.radians(2.0))) == pytest.approx(np.radians(-2.0), abs=3e-4)
    # noisy positions (5 cm per pose, a VO's frame-to-frame scatter) leave the median within 0.1 deg
    rng = np.random.default_rng(8)
    noisy = Trajectory(
        on_path.t_s,
        on_path.p_enu_m + rng.normal(0.0, 0.05, on_path.p_enu_m.shape),
        crabbing(on_path, np.radians(2.0)).R_enu_body,
    )
    assert np.degrees(crab_angle_rad(noisy)) == pytest.approx(-2.0, abs=0.1)
    # too little qualifying travel (a crawl at 1 m/s): no estimate, nothing removed
    crawl = np.c_[np.arange(100.0), np.zeros((100, 2))]
    assert crab_angle_rad(Trajectory.from_yaw(np.arange(100.0), crawl, np.full(100, 0.1))) == 0.0


def test_removing_the_crab_angle_keeps_a_camera_yaw_misalignment_out_of_the_positions():
    """A VO whose attitude is 2 deg off its true direction of travel, positions true. With its crab
    angle removed the Doppler headings leave the positions alone; by the attitude alone (the paper)
    they turn the trajectory by -2 deg: 2 sin(1 deg) = 3.5 % of each 100 m piece's chord."""
    crab = crabbing(aligned_vo(0.0), np.radians(2.0))
    removed = correct_heading(crab, true_fixes())
    paper = correct_heading(crab, true_fixes(), config=YAW_ALONE)
    assert removed.crab_rad == pytest.approx(np.radians(-2.0), abs=3e-4) and paper.crab_rad == 0.0
    assert np.abs(removed.offset_rad).max() < 3e-4
    assert np.allclose(paper.offset_rad, np.radians(-2.0), atol=2e-5)
    assert evaluate_trajectory(removed.trajectory, TRUE)["error_per_100m_m"] < 0.03
    pieces = piece_errors(paper.trajectory, TRUE)
    ref = TRUE.position_at(np.append(pieces.t0_s, pieces.t1_s[-1]))[:, :2]
    chords = np.linalg.norm(np.diff(ref, axis=0), axis=1)
    np.testing.assert_allclose(pieces.error_m, 2 * np.sin(np.radians(1.0)) * chords, rtol=1e-3)
    # the start yaw the same headings imply: the attitude whose direction of travel agrees with them
    rel = crabbing(drifting_vo(TRUE, T_VO, 0.0), np.radians(2.0))
    yaw0 = initial_yaw_rad(rel, true_fixes(), crab_rad=crab_angle_rad(rel))
    assert wrap_angle(yaw0 - TRUTH.yaw0_rad - np.radians(2.0)) == pytest.approx(0.0, abs=3e-4)


def test_a_gross_heading_is_gated_and_an_outage_drift_is_caught_up_with():
    """One conventional-like fix 100 deg off with a tiny sigma alone in its block: the gate drops it
    (counted) and the block keeps the last offset; without the gate it turns the block by 100 deg. After
    20 s without headings a VO that drifted 0.5 deg/s (10 deg) is still corrected: the gate has widened
    to 10 + 0.5 * 20 deg."""
    vo = aligned_vo(0.0)
    tau = T_GNSS - T0_GPS_S
    heading = wrap_angle(TRUTH.yaw(tau) + np.where(np.isclose(tau, 11.0), np.radians(100.0), 0.0))
    accepted = (tau < 10.0) | np.isclose(tau, 11.0) | (tau >= 12.0)
    fixes = HeadingFixes(T_GNSS, heading, accepted, np.full(T_GNSS.size, np.radians(0.3)))
    gated = correct_heading(vo, fixes, config=YAW_ALONE)
    ungated = correct_heading(vo, fixes, config=CorrectionConfig(remove_crab=False, gate_outliers=False))
    assert gated.n_fixes_gated == 1 and ungated.n_fixes_gated == 0
    assert gated.n_fixes[5] == 0 and gated.offset_rad[5] == gated.offset_rad[4]
    assert np.degrees(ungated.offset_rad[5]) == pytest.approx(100.0, abs=0.01)
    assert evaluate_trajectory(gated.trajectory, TRUE)["error_per_100m_m"] < 0.01
    drifting = aligned_vo(np.radians(0.5))
    outage = correct_heading(drifting, true_fixes((tau < 10.0) | (tau >= 30.0)), config=YAW_ALONE)
    assert outage.n_fixes_gated == 0
    # the first block after the outage takes the whole drift back (10 deg), then the blocks follow it
    assert np.degrees(outage.offset_rad[15] - outage.offset_rad[4]) == pytest.approx(-10.5, abs=0.6)


def test_after_a_restart_the_blocks_take_the_next_offset_and_the_gate_waits_for_it():
    """A relative trajectory whose heading jumps by 15 deg at 30 s (a CAN gap across which the dead
    reckoning only interpolated), no heading accepted in 30-36 s. Without the restart the blocks of
    30-36 s carry the old offset and the gate (10 deg + 0.5 deg/s since the last used block) turns away
    the first headings after; with it they take the first new block's offset and nothing is gated."""
    rel = aligned_vo(0.0)
    step = np.radians(15.0) * (rel.t_s - T0_GPS_S >= 30.0)
    R = np.einsum("nij,njk->nik", rot_zyx(step, 0.0, 0.0), rel.R_enu_body)
    steps = np.einsum("nij,nj->ni", rot_zyx(step[1:], 0.0, 0.0), np.diff(rel.p_enu_m, axis=0))
    jumped = Trajectory(rel.t_s, np.vstack([rel.p_enu_m[:1], rel.p_enu_m[0] + np.cumsum(steps, axis=0)]), R)
    tau = T_GNSS - T0_GPS_S
    fixes = true_fixes((tau < 30.0) | (tau >= 36.0))
    plain = correct_heading(jumped, fixes, config=YAW_ALONE)
    restarted = correct_heading(jumped, fixes, config=YAW_ALONE, restarts_t_s=[T0_GPS_S + 30.0])
    assert plain.n_fixes_gated > 0 and restarted.n_fixes_gated == 0
    assert np.allclose(plain.offset_rad[15:18], plain.offset_rad[14])
    assert np.all(restarted.offset_rad[15:18] == restarted.offset_rad[18])  # the first new block's
    assert np.degrees(restarted.offset_rad[18]) == pytest.approx(-15.0, abs=0.2)
    assert restarted.offset_rad[14] == plain.offset_rad[14]
    after = restarted.trajectory.t_s - T0_GPS_S >= 30.0
    for res, worst in ((plain, 14.0), (restarted, 0.2)):
        err = wrap_angle(res.trajectory.yaw_rad - TRUE.yaw_at(res.trajectory.t_s))[after]
        assert bool(np.degrees(np.abs(err)).max() > worst) == (res is plain)
    # a restart with headings right after it changes nothing
    assert np.allclose(
        correct_heading(rel, true_fixes(), config=YAW_ALONE, restarts_t_s=[T0_GPS_S + 30.0]).offset_rad,
        correct_heading(rel, true_fixes(), config=YAW_ALONE).offset_rad,
    )


def test_the_step_across_a_gap_is_turned_by_the_mean_of_the_offsets_either_side():
    """A dead-reckoning-like trajectory with no pose in 30-33 s (a CAN gap): its heading is 15 deg off
    after the gap and its step across it runs along the mean of the headings at its ends (7.5 deg off).
    Restarted at the gap's end, the corrected positions after it are the truth's; turning the step by
    the offset after the gap alone would leave it 7.5 deg off (3.9 m across on its 30 m)."""
    tr = aligned_vo(0.0)
    tau = tr.t_s - T0_GPS_S
    keep = (tau <= 30.0) | (tau >= 33.0)
    t, p, R = tr.t_s[keep], tr.p_enu_m[keep], tr.R_enu_body[keep]
    after = t - T0_GPS_S >= 33.0
    err = np.radians(15.0) * after
    step_err = np.where(after[1:] & ~after[:-1], 0.5 * np.radians(15.0), err[1:])
    steps = np.einsum("nij,nj->ni", rot_zyx(step_err, 0.0, 0.0), np.diff(p, axis=0))
    dr = Trajectory(
        t,
        np.vstack([p[:1], p[0] + np.cumsum(steps, axis=0)]),
        np.einsum("nij,njk->nik", rot_zyx(err, 0.0, 0.0), R),
    )
    fix_tau = T_GNSS - T0_GPS_S
    fixes = true_fixes((fix_tau < 30.0) | (fix_tau >= 36.0))
    res = correct_heading(dr, fixes, config=YAW_ALONE, restarts_t_s=[t[after][0]])
    truth = TRUE.interpolate(t)
    moved = np.linalg.norm(res.trajectory.p_enu_m[after, :2] - truth.p_enu_m[after, :2], axis=1)
    assert moved.max() < 0.05
    gap_step = np.diff(res.trajectory.p_enu_m[:, :2], axis=0)[np.flatnonzero(after)[0] - 1]
    true_step = np.diff(truth.p_enu_m[:, :2], axis=0)[np.flatnonzero(after)[0] - 1]
    assert np.degrees(abs(wrap_angle(np.arctan2(*gap_step[::-1]) - np.arctan2(*true_step[::-1])))) < 0.1
