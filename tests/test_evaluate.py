"""Trajectory metrics against hand-computed cases and evo's APE."""

from __future__ import annotations

import json

import numpy as np
import pytest
from evo.core import metrics as evo_metrics
from evo.core.trajectory import PoseTrajectory3D
from scipy.spatial.transform import Rotation

from dr_fg.errors import DataError
from dr_fg.evaluate import (
    accumulated_error,
    align_at_reference_start,
    availability,
    evaluate_trajectory,
    heading_error,
    overlap_problem,
    piece_errors,
    reference_trajectory,
    shift_time,
)
from dr_fg.frames import rot_zyx
from dr_fg.io.containers import Reference
from dr_fg.io.results import read_tum, write_tum
from dr_fg.trajectory import Trajectory


def straight(t_s, speed_mps=10.0, yaw_rad=0.3, p0=(5.0, -3.0, 2.0), heading_error_rad=0.0, t0_s=None):
    """Straight drive along ``yaw + heading_error``, at ``p0`` at time ``t0_s`` (default ``t_s[0]``)."""
    d = speed_mps * (t_s - (t_s[0] if t0_s is None else t0_s))
    yaw = yaw_rad + heading_error_rad
    p = np.column_stack([p0[0] + d * np.cos(yaw), p0[1] + d * np.sin(yaw), np.full_like(d, p0[2])])
    return Trajectory.from_yaw(t_s, p, np.full_like(d, yaw))


def test_constant_heading_error_on_a_straight_line_gives_the_chord():
    t_ref = 100.0 + np.arange(0.0, 105.0, 0.1)  # 1050 m: ten complete pieces
    err = np.radians(2.0)
    ref = straight(t_ref)
    # the estimate at other times (7 Hz) over a wider span
    est = straight(99.5 + np.arange(0.0, 106.0, 1 / 7), heading_error_rad=err, t0_s=100.0)
    chord = 2 * 100 * np.sin(err / 2)
    pieces = piece_errors(est, ref)
    assert pieces.error_m.size == 10
    assert np.allclose(pieces.error_m, chord, atol=1e-9)
    assert np.allclose(pieces.start_distance_m, 100.0 * np.arange(10))
    # turned 2 deg to the left: short along the chord by 100 (1 - cos), left of it by 100 sin
    assert np.allclose(pieces.along_m, 100.0 * (np.cos(err) - 1.0), atol=1e-9)
    assert np.allclose(pieces.cross_m, 100.0 * np.sin(err), atol=1e-9)
    dist, acc = accumulated_error(est, ref)
    assert np.allclose(acc, 2 * dist * np.sin(err / 2), atol=1e-9)
    _, dh = heading_error(est, ref)
    assert np.allclose(dh, err, atol=1e-12)
    figures = evaluate_trajectory(est, ref)
    assert figures["error_per_100m_m"] == pytest.approx(chord, abs=1e-9)
    assert figures["n_pieces"] == 10 and figures["path_length_m"] == pytest.approx(1049.0)
    assert figures["final_error_m"] == pytest.approx(2 * 1049.0 * np.sin(err / 2), abs=1e-9)
    assert figures["heading_rms_deg"] == pytest.approx(2.0) and figures["heading_max_deg"] == pytest.approx(
        2.0
    )
    json.dumps(figures)  # JSON-ready


def test_translation_is_reset_at_each_piece_but_heading_is_not():
    t = np.arange(0.0, 31.0, 0.1)
    ref = straight(t)
    shifted = Trajectory(t, ref.p_enu_m + [10.0, -5.0, 3.0], ref.R_enu_body)
    figures = evaluate_trajectory(shifted, ref)
    assert figures["error_per_100m_m"] == pytest.approx(0.0, abs=1e-9)
    assert figures["final_error_m"] == pytest.approx(0.0, abs=1e-9)
    # a 3 m sideways jump inside the second piece (100 m .. 200 m, i.e. 10 s .. 20 s) hurts that piece only
    jump = np.where(t[:, None] >= 15.0, 3.0 * np.array([-np.sin(0.3), np.cos(0.3), 0.0]), 0.0)
    jumped = Trajectory(t, ref.p_enu_m + jump, ref.R_enu_body)
    pieces = piece_errors(jumped, ref)
    assert np.allclose(pieces.error_m, [0.0, 3.0, 0.0], atol=1e-9)
    assert np.allclose(pieces.cross_m, [0.0, 3.0, 0.0], atol=1e-9)  # the jump is to the left
    assert np.allclose(pieces.along_m, 0.0, atol=1e-9)
    assert evaluate_trajectory(jumped, ref)["error_per_100m_m"] == pytest.approx(1.0)
    assert evaluate_trajectory(jumped, ref)["final_error_m"] == pytest.approx(3.0)


def _curvy(t):
    """A drive at 10 m/s whose yaw rate swings between left and right turns."""
    yaw = 0.4 + 1.2 * np.sin(0.3 * t)
    dt = np.diff(t, prepend=t[0])
    p = np.column_stack([np.cumsum(10.0 * np.cos(yaw) * dt), np.cumsum(10.0 * np.sin(yaw) * dt), 0.0 * t])
    return Trajectory.from_yaw(t, p, yaw)


def test_a_scale_error_shows_along_the_track_only():
    """The reference's path stretched by 1 % about its start: every piece ends 1 % of its chord too far
    along it and not sideways, however the road turns; the components make up the error."""
    t = np.arange(0.0, 120.0, 0.05)
    ref = _curvy(t)
    p0 = ref.p_enu_m[0]
    est = Trajectory(t, p0 + 1.01 * (ref.p_enu_m - p0), ref.R_enu_body)
    pieces = piece_errors(est, ref)
    t_b = np.concatenate([pieces.t0_s, pieces.t1_s[-1:]])
    chord = np.linalg.norm(np.diff(ref.position_at(t_b)[:, :2], axis=0), axis=1)
    assert pieces.error_m.size == 11 and chord.min() < 90.0  # the pieces do turn
    np.testing.assert_allclose(pieces.along_m, 0.01 * chord, rtol=1e-6)
    np.testing.assert_allclose(pieces.cross_m, 0.0, atol=1e-9)
    rng = np.random.default_rng(5)
    noisy = Trajectory(t, est.p_enu_m + np.cumsum(rng.normal(0.0, 0.02, (t.size, 3)), axis=0), ref.R_enu_body)
    p = piece_errors(noisy, ref)
    np.testing.assert_allclose(np.hypot(p.along_m, p.cross_m), p.error_m, rtol=1e-12)
    figures = evaluate_trajectory(noisy, ref)
    np.testing.assert_allclose(figures["along_track_per_piece_m"], p.along_m)
    np.testing.assert_allclose(figures["cross_track_per_piece_m"], p.cross_m)


def test_a_piece_that_ends_near_where_it_began_has_no_along_or_cross_track_split():
    """A 100 m circle: the piece's chord has no direction worth the name (shorter than a tenth of the
    piece), its error is still the end-point distance."""
    t = np.arange(0.0, 10.5, 0.01)
    yaw = 2 * np.pi * t / 10.0  # 10 m/s round a circle of 100 m in 10 s
    r = 100.0 / (2 * np.pi)
    p = np.column_stack([r * np.sin(yaw), r * (1 - np.cos(yaw)), 0.0 * t])
    ref = Trajectory.from_yaw(t, p, yaw)
    est = Trajectory(t, p + np.column_stack([0.1 * t, 0.0 * t, 0.0 * t]), ref.R_enu_body)
    pieces = piece_errors(est, ref)
    assert pieces.error_m.size == 1 and pieces.error_m[0] == pytest.approx(1.0, abs=0.01)
    assert np.isnan(pieces.along_m[0]) and np.isnan(pieces.cross_m[0])


def test_heading_error_is_wrapped():
    t = np.arange(0.0, 5.0, 0.1)
    ref = straight(t, yaw_rad=np.radians(179.0))
    est = straight(t, yaw_rad=np.radians(-179.0))
    _, dh = heading_error(est, ref)
    assert np.allclose(np.degrees(dh), 2.0)


def test_short_drive_has_no_piece_and_reference_outside_the_estimate_is_counted():
    t = np.arange(0.0, 8.0, 0.1)
    ref = straight(t)
    est = straight(t[10:50])
    figures = evaluate_trajectory(est, ref)
    assert figures["n_pieces"] == 0 and figures["error_per_100m_m"] is None
    assert figures["n_ref_outside"] == 40
    # compared 1.0-4.9 s of a 0-7.9 s reference at 10 m/s: 39 m scored, 40 m outside
    assert figures["path_length_m"] == pytest.approx(39.0)
    assert figures["ref_outside_path_m"] == pytest.approx(40.0)
    with pytest.raises(DataError, match="fewer than two"):
        evaluate_trajectory(straight(t[:1] + 100.0), ref)


def random_drive(seed, n=600, dt=0.1):
    rng = np.random.default_rng(seed)
    yaw = np.cumsum(rng.normal(0.0, 0.03, n))
    speed = 8.0 + np.cumsum(rng.normal(0.0, 0.05, n))
    p = np.zeros((n, 3))
    p[1:, 0] = np.cumsum(speed[1:] * dt * np.cos(yaw[1:]))
    p[1:, 1] = np.cumsum(speed[1:] * dt * np.sin(yaw[1:]))
    p[:, 2] = np.cumsum(rng.normal(0.0, 0.02, n))
    pitch = rng.normal(0.0, 0.02, n)
    return Trajectory.from_yaw(1000.0 + dt * np.arange(n), p, yaw, pitch, 0.0)


def to_evo(traj: Trajectory) -> PoseTrajectory3D:
    q_xyzw = Rotation.from_matrix(traj.R_enu_body).as_quat()
    return PoseTrajectory3D(
        positions_xyz=traj.p_enu_m, orientations_quat_wxyz=q_xyzw[:, [3, 0, 1, 2]], timestamps=traj.t_s
    )


def test_accumulated_error_matches_evo_ape_on_a_random_drive(tmp_path):
    ref = random_drive(1)
    rng = np.random.default_rng(2)
    drift = np.radians(0.05) * np.arange(len(ref))
    steps = np.diff(ref.p_enu_m, axis=0)
    c, s = np.cos(drift[1:]), np.sin(drift[1:])
    turned = np.column_stack(
        [c * steps[:, 0] - s * steps[:, 1], s * steps[:, 0] + c * steps[:, 1], steps[:, 2]]
    )
    p_est = np.vstack(
        [[7.0, 8.0, 9.0], [7.0, 8.0, 9.0] + np.cumsum(turned + rng.normal(0, 0.02, turned.shape), 0)]
    )
    est = Trajectory.from_yaw(ref.t_s, p_est, ref.yaw_rad + drift)
    # through TUM files, as any estimate would come
    write_tum(tmp_path / "est.tum", est.t_s, est.p_enu_m, est.R_enu_body)
    est = Trajectory(*read_tum(tmp_path / "est.tum"))

    dist, ours = accumulated_error(est, ref)
    # evo: estimate moved onto the true initial position, both flattened to the horizontal plane
    flat_ref = Trajectory(ref.t_s, ref.p_enu_m * [1, 1, 0], ref.R_enu_body)
    flat_est = Trajectory(
        est.t_s, (est.p_enu_m - est.p_enu_m[0] + ref.p_enu_m[0]) * [1, 1, 0], est.R_enu_body
    )
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((to_evo(flat_ref), to_evo(flat_est)))
    assert np.allclose(ours, ape.error, rtol=0.0, atol=1e-9)
    assert ours[-1] > 5.0
    assert np.allclose(dist[-1], ref.path_length_m)


def test_availability_per_number_of_visible_satellites():
    accepted = np.array([True, False, True, True, False, False, True])
    n_visible = np.array([3, 3, 5, 5, 0, 2, 3])
    a = availability(accepted, n_visible)
    assert list(a) == [0, 1, 2, 3, 4, 5]
    assert a[3] == {"epochs": 3, "accepted": 2, "fraction": pytest.approx(2 / 3)}
    assert a[5]["fraction"] == 1.0 and a[0]["fraction"] == 0.0 and a[2]["accepted"] == 0
    assert a[1]["epochs"] == 0 and np.isnan(a[1]["fraction"])
    with pytest.raises(DataError):
        availability(accepted, n_visible[:3])
    with pytest.raises(DataError):
        availability(accepted, n_visible - 1)


def test_reference_container_becomes_a_trajectory():
    t = np.arange(0.0, 3.0, 0.5)
    ref = Reference(
        t, np.column_stack([t, 2 * t, 0 * t]), np.full(6, 0.01), np.full(6, -0.02), np.full(6, 1.0)
    )
    traj = reference_trajectory(ref)
    traj.check()
    assert np.allclose(traj.yaw_rad, 1.0)
    # REP-103: a negative pitch raises the nose (the body x axis points up)
    assert traj.R_enu_body[0, 2, 0] == pytest.approx(np.sin(0.02))


def test_align_at_reference_start_undoes_a_rigid_move_in_the_plane():
    ref = random_drive(3)
    truth = Trajectory(ref.t_s[::2], ref.p_enu_m[::2], ref.R_enu_body[::2])
    # the same poses in another level frame, with one pose 1 s before the reference begins
    Rz = rot_zyx(1.1, 0.0, 0.0)
    t = np.concatenate([[truth.t_s[0] - 1.0], truth.t_s])
    p = np.vstack([truth.p_enu_m[:1] - [8.0, 0.0, 0.0], truth.p_enu_m]) @ Rz.T + [250.0, -40.0, 3.0]
    moved = Trajectory(t, p, Rz @ np.concatenate([truth.R_enu_body[:1], truth.R_enu_body]))
    assert evaluate_trajectory(moved, ref)["error_per_100m_m"] > 1.0
    aligned = align_at_reference_start(moved, ref)
    # the estimate from the reference's first time on, on the reference
    np.testing.assert_allclose(aligned.t_s, truth.t_s)
    np.testing.assert_allclose(aligned.p_enu_m, truth.p_enu_m, atol=1e-9)
    np.testing.assert_allclose(aligned.R_enu_body, truth.R_enu_body, atol=1e-12)
    figures, direct = evaluate_trajectory(aligned, ref), evaluate_trajectory(truth, ref)
    assert 0.0 < direct["error_per_100m_m"] < 0.05  # every other sample of a curved drive
    for key in ("error_per_100m_m", "final_error_m", "heading_rms_deg", "path_length_m"):
        assert figures[key] == pytest.approx(direct[key], abs=1e-9)


def test_times_from_the_drive_start_are_named_with_the_offset_that_mends_them():
    ref = random_drive(4)  # 1000.0-1059.9 s
    from_start = shift_time(ref, -1000.0)
    problem = overlap_problem(from_start, ref)
    assert "0.000-59.900 s" in problem and "1000.000-1059.900 s" in problem
    assert "--time-offset 1000.000" in problem
    assert overlap_problem(shift_time(from_start, 1000.0), ref) is None
    far = overlap_problem(shift_time(ref, 5000.0), ref)
    assert "fewer than two samples" in far and "--time-offset" not in far
    with pytest.raises(DataError, match="fewer than two samples"):
        evaluate_trajectory(from_start, ref)
    with pytest.raises(DataError, match="time offset must be finite"):
        shift_time(ref, float("nan"))
