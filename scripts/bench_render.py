"""Benchmark of the simulator's camera renderer and building layout.

Renders a canyon world (20-150 m buildings) along a 500 m route with one 90 deg corner, with a camera
driving along it, and prints the median time per frame at 640x480 and 1280x960 next to baselines measured
in the same run: one full-frame ``cv2.warpPerspective`` and one 5x5 ``cv2.GaussianBlur`` of the frame.
It also times a whole 1000-frame drive at 640x480 (texture building included), and the layout of
buildings along a 6 km route.

Usage: python scripts/bench_render.py [--frames 50]
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np
from scipy.spatial import cKDTree

from dr_fg.frames import rot_zyx
from dr_fg.sim.render import Renderer
from dr_fg.sim.world import Road, World, lay_buildings_along, resample_road

CANYON = dict(
    height_range_m=(20.0, 150.0),
    block_length_range_m=(20.0, 60.0),
    depth_range_m=(15.0, 30.0),
    gap_range_m=(5.0, 15.0),
)
# Camera in the body frame (x forward, y left, z up): looking forward, 1.3 m up.
R_BODY_CAMERA = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def canyon_world(seed: int = 0) -> World:
    c = np.array([[0.0, 0.0], [250.0, 0.0], [250.0, 250.0]])
    b = lay_buildings_along(c, street_width_m=14.0, rng=np.random.default_rng(seed), **CANYON)
    return World(b, Road(c, np.full(len(c), 14.0)))


def camera_track(world: World, n: int):
    """n camera poses along the route, 2 m right of the centreline, the corner rounded off."""
    r = resample_road(world.road, 0.5)
    k = 41
    pad = np.pad(r.p_enu_m, ((k // 2, k // 2), (0, 0)), mode="edge")
    smooth = np.column_stack([np.convolve(pad[:, i], np.ones(k) / k, mode="valid") for i in range(2)])
    d = np.gradient(smooth, axis=0)
    yaw = np.arctan2(d[:, 1], d[:, 0])
    pick = np.linspace(0, len(smooth) - 1, n).round().astype(int)
    right = np.column_stack([np.sin(yaw[pick]), -np.cos(yaw[pick])])
    p = np.column_stack([smooth[pick] + 2.0 * right, np.full(n, 1.3)])
    return rot_zyx(yaw[pick], 0.0, 0.0) @ R_BODY_CAMERA, p


def median_ms(fn, n: int) -> float:
    t = []
    for i in range(n):
        t0 = time.perf_counter()
        fn(i)
        t.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(t))


def bench_resolution(world: World, width: int, height: int, n_frames: int) -> None:
    f = 0.5 * width / np.tan(np.radians(25.0))
    K = np.array([[f, 0.0, 0.5 * width - 0.5], [0.0, f, 0.5 * height - 0.5], [0.0, 0.0, 1.0]])
    t0 = time.perf_counter()
    r = Renderer(world, K, width, height, seed=1)
    t_init = time.perf_counter() - t0
    # 50 consecutive frames at 15 Hz and 8 m/s (0.53 m apart), textures built in a first pass.
    R, p = camera_track(world, 1000)
    start = 300
    for i in range(n_frames):
        r.render(R[start + i], p[start + i], i)
    frame = r.render(R[start], p[start], 0)
    t_render = median_ms(lambda i: r.render(R[start + i], p[start + i], i), n_frames)
    Hw = np.array([[1.0, 0.02, 3.0], [0.01, 1.0, -2.0], [1e-5, 2e-5, 1.0]])
    t_warp = median_ms(lambda i: cv2.warpPerspective(frame, Hw, (width, height)), n_frames)
    t_blur = median_ms(lambda i: cv2.GaussianBlur(frame, (5, 5), 1.0), n_frames)
    print(
        f"{width}x{height}: renderer set-up {1e3 * t_init:.0f} ms; render median {t_render:.2f} ms/frame "
        f"over {n_frames} frames"
    )
    print(f"  baseline full-frame warpPerspective {t_warp:.3f} ms -> ratio {t_render / t_warp:.1f}")
    print(f"  baseline GaussianBlur 5x5           {t_blur:.3f} ms -> ratio {t_render / t_blur:.1f}")


def bench_drive(world: World) -> None:
    width, height = 640, 480
    f = 0.5 * width / np.tan(np.radians(25.0))
    K = np.array([[f, 0.0, 0.5 * width - 0.5], [0.0, f, 0.5 * height - 0.5], [0.0, 0.0, 1.0]])
    R, p = camera_track(world, 1000)
    t0 = time.perf_counter()
    r = Renderer(world, K, width, height, seed=2)
    per = [time.perf_counter()]
    for i in range(len(p)):
        r.render(R[i], p[i], i)
        per.append(time.perf_counter())
    dt = np.diff(per) * 1e3
    frame = r.render(R[0], p[0], 0)
    t_base = median_ms(lambda i: cv2.GaussianBlur(frame, (5, 5), 1.0), 200) * len(p) / 1e3
    total = time.perf_counter() - t0
    print(
        f"500 m drive, {len(p)} frames at 640x480, all textures built on the way: {total:.1f} s "
        f"(median {np.median(dt):.1f} ms, 95th percentile {np.percentile(dt, 95):.1f} ms, "
        f"max {dt.max():.0f} ms)"
    )
    print(f"  baseline {len(p)} x GaussianBlur 5x5 {t_base:.2f} s -> ratio {total / t_base:.0f}")


def bench_layout() -> None:
    s = np.linspace(0.0, 6000.0, 3001)
    c = np.column_stack([s, 80.0 * np.sin(s / 150.0)])
    c[1500:, 1] += np.linspace(0.0, 400.0, 1501)  # some long curves too
    t0 = time.perf_counter()
    b = lay_buildings_along(c, street_width_m=14.0, rng=np.random.default_rng(0), **CANYON)
    t_layout = time.perf_counter() - t0
    t0 = time.perf_counter()
    r = resample_road(Road(c, np.full(len(c), 14.0)), 0.5)
    cKDTree(r.p_enu_m).query(r.p_enu_m + 5.0)
    t_base = time.perf_counter() - t0
    print(f"layout of {len(b)} buildings along a 6 km route: {1e3 * t_layout:.0f} ms")
    print(
        f"  baseline resample + KD-tree build and query of its 0.5 m samples {1e3 * t_base:.1f} ms "
        f"-> ratio {t_layout / t_base:.1f}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=50, help="frames per timing median")
    args = ap.parse_args()
    print(f"OpenCV {cv2.__version__}, {cv2.getNumThreads()} threads")
    world = canyon_world()
    print(f"canyon world: {len(world.buildings)} buildings along a 500 m route")
    for w, h in ((640, 480), (1280, 960)):
        bench_resolution(world, w, h, args.frames)
    bench_drive(world)
    bench_layout()


if __name__ == "__main__":
    main()
