"""Benchmark of the visual odometry on rendered street frames, or on whole drives.

Rendered frames (default). Front end: frames per second at 640x480 and 1280x960 (tracking at full
resolution, and at the default 640 px tracking width), against two baselines timed on the same frames in
the same run: ``cv2.goodFeaturesToTrack`` alone (one detection per frame), and plain forward
``cv2.calcOpticalFlowPyrLK`` of the corners (re-detected when half are lost). Back end:
bundle-adjustment ms per frame and per keyframe over the same keyframe observations, with the
landmark-first ("schur") elimination against gtsam's default ordering ("colamd").

Drives (``--drive PATH``, repeatable; a dr-fg/1 drive with camera and reference, e.g. from
``dr-fg simulate --out /tmp/d3 --seed 0 --camera-scale 0.5``): the whole ``run_vo`` with images read
from disk, its real-time factor (drive duration / wall time), front-end and back-end ms per frame, and
its accuracy against the reference: the relative heading drift (deg, at the end and the largest over the
drive), the path-length ratio (with the wheel-distance ratio it inherits its scale from), the position
error per 100 m with the VO aligned to the reference at the first frame (at the end and the largest;
and the largest with the wheel's scale error divided out, as the run pipeline's calibration does), and
the largest frame-to-frame step error (a jump). Baseline in the same run: the same drive with six
Levenberg-Marquardt iterations per window (the previous default).

Usage: ``python scripts/bench_vo.py [--frames 60] [--repeats 2]`` or
``python scripts/bench_vo.py --drive /tmp/d3 [--drive /tmp/d3s1 ...]``
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_vo_scenes import rendered_drive  # noqa: E402

from dr_fg.frames import yaw_pitch_roll  # noqa: E402
from dr_fg.io import load_drive  # noqa: E402
from dr_fg.vo.bundle import SlidingWindowBundle  # noqa: E402
from dr_fg.vo.config import BundleConfig, FrontEndConfig, VoConfig  # noqa: E402
from dr_fg.vo.frontend import FrontEnd  # noqa: E402
from dr_fg.vo.pipeline import run_vo, wheel_distance_at  # noqa: E402

SPEED_MPS = 8.0


def best_time(fn, repeats: int):
    """Smallest wall time (s) of ``repeats`` calls (the least disturbed by other load), and the result."""
    best, result = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    return best, result


def run_front_end(frames, config: FrontEndConfig):
    front = FrontEnd(frames.calibration, config)
    return [front.process(t, im) for t, im in zip(frames.t_s, frames.images, strict=True)]


def detect_only(frames, n_corners: int) -> None:
    for im in frames.images:
        cv2.goodFeaturesToTrack(im, n_corners, 0.01, 12)


def plain_klt(frames, n_corners: int) -> None:
    prev = frames.images[0]
    pts = cv2.goodFeaturesToTrack(prev, n_corners, 0.01, 12)
    for im in frames.images[1:]:
        nxt, st, _ = cv2.calcOpticalFlowPyrLK(prev, im, pts, None, winSize=(21, 21), maxLevel=3)
        pts = nxt[st[:, 0] == 1].reshape(-1, 1, 2)
        if len(pts) < n_corners // 2:
            pts = cv2.goodFeaturesToTrack(im, n_corners, 0.01, 12)
        prev = im


def bundle_over(tracks, frames, T0, s_m, config: BundleConfig) -> SlidingWindowBundle:
    """Feed the front end's keyframes to a fresh bundle (as run_vo does, without the PnP frames)."""
    cal = frames.calibration
    ba = SlidingWindowBundle(cal.K, cal.T_body_camera, T0, config)
    last = None
    for i, ft in enumerate(tracks):
        if ft.is_keyframe:
            ba.add_keyframe(
                i,
                ft.ids[ft.inlier],
                ft.px_undistorted[ft.inlier],
                s_m[i] - s_m[last] if last is not None else 0.0,
            )
            last = i
    return ba


def accuracy(drive, res) -> dict:
    """VO against the drive's reference at the frame times (see the module text)."""
    ref = drive.reference
    t = res.t_s
    p_ref = np.column_stack([np.interp(t, ref.t_s, ref.p_enu_m[:, j]) for j in range(3)])
    yaw_ref = np.interp(t, ref.t_s, np.unwrap(ref.yaw_rad))
    yaw_vo = np.unwrap(yaw_pitch_roll(res.R_enu_body)[0])
    drift_deg = np.degrees((yaw_vo - yaw_vo[0]) - (yaw_ref - yaw_ref[0]))
    a = yaw_ref[0] - yaw_vo[0]
    Rz = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    p_vo = (res.p_enu_m[:, :2] - res.p_enu_m[0, :2]) @ Rz.T + p_ref[0, :2]
    err_m = np.linalg.norm(p_vo - p_ref[:, :2], axis=1)
    wheel_m = wheel_distance_at(t, drive.can.t_s, drive.can.wheel_speed_mps)
    step_vo = np.linalg.norm(np.diff(res.p_enu_m, axis=0), axis=1)
    step_ref = np.linalg.norm(np.diff(p_ref, axis=0), axis=1)
    length_m = float(step_ref.sum())
    wheel_ratio = float((wheel_m[-1] - wheel_m[0]) / length_m)
    # The VO inherits the wheel's scale error, which the run pipeline calibrates away first.
    err_unscaled_m = np.linalg.norm((p_vo - p_ref[0, :2]) / wheel_ratio + p_ref[0, :2] - p_ref[:, :2], axis=1)
    return {
        "drift_end_deg": float(drift_deg[-1]),
        "drift_max_deg": float(np.abs(drift_deg).max()),
        "path_ratio": float(step_vo.sum() / length_m),
        "wheel_ratio": wheel_ratio,
        "err_end_per_100m": float(100.0 * err_m[-1] / length_m),
        "err_max_per_100m": float(100.0 * err_m.max() / length_m),
        "err_max_per_100m_wheel_scale_removed": float(100.0 * err_unscaled_m.max() / length_m),
        "max_step_error_m": float(np.abs(step_vo - step_ref).max()),
        "length_m": length_m,
    }


def bench_drive(path: str) -> None:
    drive = load_drive(path)
    duration_s = float(drive.camera.t_s[-1] - drive.camera.t_s[0])
    print(f"\n{path}: {len(drive.camera)} frames over {duration_s:.1f} s")
    print(
        f"  {'settings':>15} {'wall s':>7} {'RTF':>5} {'fe ms/f':>8} {'be ms/f':>8} {'kf':>4} "
        f"{'drift end':>9} {'max':>6} {'path':>6} {'wheel':>6} {'err/100m':>8} {'max':>6} {'unscaled':>8} "
        f"{'jump m':>7} "
        f"{'rejected pnp/2v/ba':>18}"
    )
    walls = {}
    for name, lm_iterations in (("default", BundleConfig().lm_max_iterations), ("baseline", 6)):
        config = VoConfig(bundle=BundleConfig(lm_max_iterations=lm_iterations))
        t0 = time.perf_counter()
        res = run_vo(drive.camera, drive.can.t_s, drive.can.wheel_speed_mps, config=config)
        walls[name] = time.perf_counter() - t0
        st, acc = res.stats, accuracy(drive, res)
        print(
            f"  {name + f' (LM {lm_iterations})':>15} {walls[name]:7.1f} {duration_s / walls[name]:5.2f} "
            f"{st['frontend_ms_per_frame']:8.1f} {st['backend_ms_per_frame']:8.1f} {st['n_keyframes']:4d} "
            f"{acc['drift_end_deg']:+9.2f} {acc['drift_max_deg']:6.2f} {acc['path_ratio']:6.3f} "
            f"{acc['wheel_ratio']:6.3f} {acc['err_end_per_100m']:8.2f} {acc['err_max_per_100m']:6.2f} "
            f"{acc['err_max_per_100m_wheel_scale_removed']:8.2f} "
            f"{acc['max_step_error_m']:7.3f} "
            f"{st['n_rejected_pnp']:>8d}/{st['n_rejected_two_view']}/{st['n_rejected_optimisations']}"
        )
    print(f"  ratio default / baseline wall time: {walls['default'] / walls['baseline']:.2f}")


def bench_rendered(n_frames: int, repeats: int) -> None:
    n_corners = FrontEndConfig().max_corners
    print(
        f"visual odometry benchmark: {n_frames} rendered frames, best of {repeats}, "
        f"{cv2.getNumThreads()} OpenCV threads"
    )
    sequences = {}
    for w, h, f in ((640, 480, 700.0), (1280, 960, 1400.0)):
        t0 = time.perf_counter()
        sequences[w] = rendered_drive(n_frames, w, h, f, speed_mps=SPEED_MPS)
        print(f"  rendered {w}x{h} in {time.perf_counter() - t0:.1f} s")

    print("\nfront end (frames per second; ratio = front end time / baseline time)")
    print(
        f"  {'image':>9} {'tracking':>9} {'fps':>7} {'tracks':>7} {'inliers':>8} "
        f"{'gftt fps':>9} {'ratio':>6} {'klt fps':>8} {'ratio':>6}"
    )
    for w, (frames, _, _) in sequences.items():
        n = len(frames)
        t_det, _ = best_time(lambda fr=frames: detect_only(fr, n_corners), repeats)
        t_klt, _ = best_time(lambda fr=frames: plain_klt(fr, n_corners), repeats)
        widths = (0, 640) if w > 640 else (0,)
        for track_w in widths:
            cfg = FrontEndConfig(track_width_px=track_w)
            t_fe, tracks = best_time(lambda fr=frames, c=cfg: run_front_end(fr, c), repeats)
            n_tr = np.mean([t.ids.size for t in tracks])
            inl = np.mean([t.n_inliers / max(t.ids.size, 1) for t in tracks])
            h = frames.calibration.height
            tracking = f"{track_w or w}px"
            print(
                f"  {w:>4}x{h:<4} {tracking:>9} {n / t_fe:7.1f} {n_tr:7.0f} {inl:8.3f} "
                f"{n / t_det:9.1f} {t_fe / t_det:6.2f} {n / t_klt:8.1f} {t_fe / t_klt:6.2f}"
            )

    print("\nbundle adjustment (window of 30 keyframes; 640x480 keyframe observations)")
    frames, T, _ = sequences[640]
    s_m = wheel_distance_at(frames.t_s, frames.t_s, np.full(len(frames), SPEED_MPS))
    tracks = run_front_end(frames, FrontEndConfig())
    rows = {}
    for elim in ("schur", "colamd"):
        ba = bundle_over(tracks, frames, T[0], s_m, BundleConfig(elimination=elim))
        rows[elim] = float(np.sum(ba.stats.ba_ms))
        st = ba.stats
        print(
            f"  {elim:>7}: {rows[elim] / len(frames):7.1f} ms/frame {np.mean(st.ba_ms):7.1f} ms/keyframe "
            f"({len(st.ba_ms)} keyframes, {np.mean(st.n_landmarks):.0f} landmarks and "
            f"{np.mean(st.n_observations):.0f} observations per window, "
            f"reprojection RMS {np.nanmedian(st.reprojection_rms_px):.2f} px)"
        )
    print(f"  ratio schur / colamd: {rows['schur'] / rows['colamd']:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--drive", action="append", default=[], help="a drive folder (repeatable)")
    args = ap.parse_args()
    if args.drive:
        print(f"visual odometry on whole drives, {cv2.getNumThreads()} OpenCV threads")
        for path in args.drive:
            bench_drive(path)
    else:
        bench_rendered(args.frames, args.repeats)


if __name__ == "__main__":
    main()
