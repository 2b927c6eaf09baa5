"""The camera's clock against the CAN's (dr_fg.camera_timing): the images' own yaw through a rendered
90 deg corner against the true poses, the lag of moved frame stamps found again, a mirror invariance,
stretches broken by a failed frame, a straight road and bad input; and runs on a simulated canyon drive
whose frames are stamped seconds off inside the CAN log."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_vo_scenes import CANYON_STREET, T_BODY_CAMERA, rendered_drive

from dr_fg.camera_timing import (
    CameraClockLag,
    ImageYaw,
    ImageYawChain,
    camera_clock_lag,
    check_camera_clock,
)
from dr_fg.errors import DataError
from dr_fg.frames import yaw_pitch_roll
from dr_fg.io import load_drive
from dr_fg.pipeline import Pipeline, RunConfig
from dr_fg.sim import simulate
from dr_fg.vo.frontend import FrameTracks, FrontEnd

SPEED_MPS = 4.5
IDENTITY = np.eye(3)
TURN = (10.0, 24.7, 90.0)  # a 90 deg corner over 24.7 m, 0.45 rad/s at its peak (test_vo_turn's)


@pytest.fixture(scope="module")
def corner():
    """The corner rendered at 320 x 240, the images' yaw chained from the front end, and the true yaw."""
    frames, T, _ = rendered_drive(140, 320, 240, 343.0, speed_mps=SPEED_MPS, turn=TURN, street=CANYON_STREET)
    fe = FrontEnd(frames.calibration)
    chain = ImageYawChain(T_BODY_CAMERA[:3, :3])
    for i in range(len(frames)):
        chain.add(fe.process(float(frames.t_s[i]), frames.image(i)))
    return chain.result(), np.unwrap(yaw_pitch_roll(T[:, :3, :3])[0])


def gyro(t_frames_s, true_yaw_rad, *, bias_degps=0.0, span_s=(-70.0, 80.0)):
    """A CAN yaw rate at 100 Hz from the true yaw at the frame times (straight outside them)."""
    t = np.arange(*span_s, 0.01)
    rate = np.interp(t, t_frames_s, np.gradient(true_yaw_rad, t_frames_s), left=0.0, right=0.0)
    return t, rate + np.radians(bias_degps)


def test_the_images_alone_follow_the_true_turn(corner):
    """Chained two-view rotations, with no bundle and no gyro, random-walk by about 0.1 deg per keyframe
    at 320 x 240 (0.95 deg off after the corner's 45 keyframes when measured): noise on the mismatch of
    a lag, not a shift of where it is least."""
    image, true_yaw = corner
    assert (image.segment == 0).all() and np.isfinite(image.yaw_rad).all()
    err = np.degrees((image.yaw_rad - image.yaw_rad[0]) - (true_yaw - true_yaw[0]))
    assert np.abs(err).max() < 1.5


@pytest.mark.parametrize("lag_s", [0.0, 0.1, -2.5, -18.0])
def test_the_lag_of_moved_frame_stamps_is_found(corner, lag_s):
    """Frames stamped ``lag_s`` late (the moment at t stamped t + lag) against a gyro with a bias the
    calibration left (0.05 deg/s)."""
    image, true_yaw = corner
    t_can, rate = gyro(image.t_s, true_yaw, bias_degps=0.05)
    moved = replace(image, t_s=image.t_s + lag_s)
    lag = camera_clock_lag(moved, t_can, rate)
    assert lag.lag_s == pytest.approx(lag_s, abs=0.02)
    assert lag.mismatch_degps < 0.3
    # the time the images turned faster than 2 deg/s over 0.5 s spans, as the truth did
    d_true = np.interp(image.t_s + 0.5, image.t_s, true_yaw, right=np.nan) - true_yaw
    true_turning_s = np.count_nonzero(np.abs(d_true) / 0.5 > np.radians(2.0)) / 15.0
    assert lag.turning_s == pytest.approx(true_turning_s, abs=0.3)
    if abs(lag_s) >= 1.0:
        assert lag.mismatch_as_stamped_degps > 10.0 * lag.mismatch_degps
        with pytest.raises(DataError, match=f"run {lag_s:+.1f} s from the CAN log's") as info:
            check_camera_clock(lag, "camera/frames.csv")
        assert ("UTC" in str(info.value)) == (lag_s == -18.0)
        assert "camera_time_offset" in str(info.value)
    else:
        check_camera_clock(lag, "camera/frames.csv")  # within a second: reported, not called


def test_a_mirrored_drive_gives_the_same_lag(corner):
    image, true_yaw = corner
    moved = replace(image, t_s=image.t_s - 1.3)
    t_can, rate = gyro(image.t_s, true_yaw)
    mirrored = replace(moved, yaw_rad=-moved.yaw_rad)
    a, b = camera_clock_lag(moved, t_can, rate), camera_clock_lag(mirrored, t_can, -rate)
    assert a.lag_s == pytest.approx(-1.3, abs=0.02)
    assert b.lag_s == a.lag_s and b.mismatch_degps == pytest.approx(a.mismatch_degps)


def test_a_failed_frame_breaks_the_stretch_and_nothing_is_compared_across_it():
    """Tracking fails on frame 3 and starts afresh on frame 4, whose yaw restarts at 0: the spans that
    would cross the failure are left out, so the restart is no turn."""

    def frame(t, status, R=IDENTITY, keyframe=False):
        none = np.zeros(0)
        return FrameTracks(
            t,
            none.astype(int),
            none.reshape(0, 2),
            none.reshape(0, 2),
            none.astype(bool),
            keyframe,
            status,
            0.0,
            R,
        )

    turn = np.array([[np.cos(0.1), np.sin(0.1), 0.0], [-np.sin(0.1), np.cos(0.1), 0.0], [0.0, 0.0, 1.0]])
    chain = ImageYawChain(np.eye(3))  # camera axes = body axes
    chain.add(frame(0.0, "started", keyframe=True))
    # the frame's camera turned 0.1 rad left, so the keyframe's coordinates turn right into the frame's
    chain.add(frame(0.5, "ok", turn, keyframe=True))
    chain.add(frame(1.0, "ok", turn @ turn))  # 0.2 rad since that keyframe
    chain.add(frame(1.5, "failed", None))
    chain.add(frame(2.0, "started", keyframe=True))
    chain.add(frame(2.5, "stationary"))
    image = chain.result()
    np.testing.assert_allclose(image.yaw_rad, [0.0, 0.1, 0.3, np.nan, 0.0, 0.0], atol=1e-12)
    np.testing.assert_array_equal(image.segment, [0, 0, 0, -1, 1, 1])
    t_can = np.arange(-70.0, 70.0, 0.01)
    lag = camera_clock_lag(image, t_can, np.zeros_like(t_can))
    assert lag.n_spans == 3  # (0, 0.5), (0.5, 1.0) and (2.0, 2.5): none across the failure
    assert lag.turning_s == pytest.approx(1.0)  # the two turning spans, each standing for 0.5 s


def test_a_straight_road_calls_nothing_and_bad_input_raises():
    rng = np.random.default_rng(4)
    t = np.arange(0.0, 30.0, 1 / 15)
    image = ImageYaw(t, np.radians(0.01) * rng.standard_normal(t.size), np.zeros(t.size, dtype=int))
    t_can = np.arange(-70.0, 100.0, 0.01)
    lag = camera_clock_lag(image, t_can, np.radians(0.05) * rng.standard_normal(t_can.size))
    assert lag.turning_s == 0.0
    check_camera_clock(lag, "camera/frames.csv")  # a straight road: the lag is not observable
    # A lag that fits barely better than the stamps is not called either.
    check_camera_clock(CameraClockLag(5.0, 0.4, 0.8, 500, 300.0), "camera/frames.csv")
    check_camera_clock(CameraClockLag(5.0, 0.1, 0.5, 500, 300.0), "camera/frames.csv")  # gain 0.4 deg/s
    with pytest.raises(DataError, match="yaw rates"):
        camera_clock_lag(image, t_can, np.zeros(t_can.size - 1))
    with pytest.raises(DataError, match="yaw rates"):
        camera_clock_lag(image, t_can, np.full(t_can.size, np.nan))
    with pytest.raises(DataError, match="CAN times"):
        camera_clock_lag(image, t_can[::-1], np.zeros(t_can.size))


@pytest.fixture(scope="module")
def canyon(tmp_path_factory):
    """150 m of the Shinjuku canyon (seed 1) rendered at 320 x 240; and the same drive whose frames from
    6 s on are stamped 5 s early, all inside the CAN log."""
    drive = load_drive(
        simulate(
            "shinjuku", tmp_path_factory.mktemp("sim") / "clock", seed=1, length_m=150.0, camera_scale=0.25
        )
    )
    cam = drive.camera
    keep = cam.t_s >= cam.t_s[0] + 6.0
    files = tuple(f for f, k in zip(cam.files, keep, strict=True) if k)
    early = replace(cam, t_s=cam.t_s[keep] - 5.0, files=files)
    return drive, replace(drive, camera=early)


@pytest.fixture(scope="module")
def late(canyon):
    """The drive with its frames stamped 0.1 s late (the last ones, then past the CAN log, left out)."""
    drive, _ = canyon
    cam = drive.camera
    keep = cam.t_s + 0.1 <= drive.can.t_s[-1]
    files = tuple(f for f, k in zip(cam.files, keep, strict=True) if k)
    return replace(drive, camera=replace(cam, t_s=cam.t_s[keep] + 0.1, files=files))


@pytest.fixture(scope="module")
def as_simulated(canyon):
    """The ``vo`` method's result and metrics on the drive as simulated."""
    drive, _ = canyon
    _, results, metrics = Pipeline(drive.path, RunConfig.build(methods=("vo",))).estimate(drive)
    return results["vo"], metrics


def test_the_drive_as_simulated_passes_with_its_lag_reported(as_simulated):
    clock = as_simulated[1]["camera_clock"]
    assert abs(clock["lag_s"]) <= 0.02 and clock["turning_s"] > 3.0
    assert clock["mismatch_as_stamped_degps"] == pytest.approx(clock["mismatch_degps"], abs=0.02)


@pytest.mark.parametrize("method", ["vo", "joint"])
def test_frames_stamped_seconds_off_inside_the_can_log_stop_the_run(canyon, method):
    _, early = canyon
    with pytest.raises(DataError, match=r"frame stamps run -5\.0 s from the CAN log's") as info:
        Pipeline(early.path, RunConfig.build(methods=(method,))).estimate(early)
    assert "frames.csv" in str(info.value) and "UTC" not in str(info.value)


def test_the_offset_given_runs_them_as_the_drive_does(canyon, as_simulated):
    _, early = canyon
    cfg = RunConfig.build(methods=("vo",), camera_time_offset=-5.0)
    _, results, metrics = Pipeline(early.path, cfg).estimate(early)
    assert abs(metrics["camera_clock"]["lag_s"]) <= 0.02
    assert metrics["camera_clock"]["applied_offset_s"] == -5.0
    # the frames are back at the moments the drive's own were taken
    t = results["vo"].trajectory.t_s
    np.testing.assert_allclose(t, as_simulated[0].trajectory.t_s[-t.size :])


def test_a_latency_is_estimated_and_taken_off_when_asked(late):
    cfg = RunConfig.build(methods=("vo",), camera_time_offset="estimate")
    _, results, metrics = Pipeline(late.path, cfg).estimate(late)
    clock = metrics["camera_clock"]
    assert clock["estimate"]["lag_s"] == pytest.approx(0.1, abs=0.01)
    assert clock["applied_offset_s"] == clock["estimate"]["lag_s"]
    assert abs(clock["lag_s"]) <= 0.01  # what the VO's own frames show after the offset is taken off
    # the frames the offset moved out of the CAN log are left out, and counted
    t = late.camera.t_s - clock["applied_offset_s"]
    inside = (t >= late.can.t_s[0]) & (t <= late.can.t_s[-1])
    assert clock["n_frames_left_out"] == np.count_nonzero(~inside)
    np.testing.assert_allclose(results["vo"].trajectory.t_s, t[inside])


def test_the_estimate_passes_a_drive_as_simulated_and_stops_seconds_off(canyon):
    drive, early = canyon
    cfg = RunConfig.build(methods=("vo",), camera_time_offset="estimate")
    pipeline = Pipeline(drive.path, cfg)
    ctx, _, metrics = pipeline.estimate(drive)
    assert abs(metrics["camera_clock"]["estimate"]["lag_s"]) < 0.01  # 0.006 s when measured
    assert metrics["camera_clock"]["applied_offset_s"] == 0.0
    assert "camera clock" in pipeline.timings_s
    with pytest.raises(DataError, match=r"frame stamps run -5\.0 s"):
        Pipeline(early.path, cfg).estimate(early)


def test_a_run_without_a_camera_method_makes_no_estimate(canyon):
    drive, _ = canyon
    cfg = RunConfig.build(methods=("imu+gps-tc",), camera_time_offset="estimate")
    pipeline = Pipeline(drive.path, cfg)
    _, _, metrics = pipeline.estimate(drive)
    assert "camera_clock" not in metrics and "camera clock" not in pipeline.timings_s
