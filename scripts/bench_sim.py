"""Benchmark of the simulator: generation time of the 500 m ``shinjuku`` drive.

Measured in one run:

- baseline: the drive without camera (course, world, GNSS ray tracing, CAN, all files written);
- the drive with 640 x 480 frames and with 1280 x 960 frames (rendered in 2 processes, PNG written);
- rendering time per frame in one process at both sizes (frames spread over the drive).

Prints the figures and each ratio to the baseline. The demo target is the 640 x 480 drive in <= 60 s on
2 cores.

    python scripts/bench_sim.py [--seed N] [--skip-full-res]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from dr_fg.sim import simulate
from dr_fg.sim.drive import generate
from dr_fg.sim.render import Renderer
from dr_fg.sim.scenarios import scenario

_RENDER_SAMPLE = 60


def _timed_drive(root: Path, name: str, **kwargs) -> tuple[float, int]:
    t0 = time.perf_counter()
    out = simulate("shinjuku", root / name, **kwargs)
    elapsed = time.perf_counter() - t0
    n_frames = len(list((out / "camera").glob("*.png"))) if (out / "camera").is_dir() else 0
    shutil.rmtree(out)
    return elapsed, n_frames


def _render_per_frame(seed: int, scale: float) -> float:
    sim = generate(scenario("shinjuku", seed=seed, camera_scale=scale))
    c, track = sim.camera.calibration, sim.camera
    renderer = Renderer(sim.world, c.K, c.width, c.height, seed)
    frames = np.linspace(0, track.t_gps_s.size - 1, _RENDER_SAMPLE).astype(int)
    t0 = time.perf_counter()
    for i in frames:
        renderer.render(track.R_enu_camera[i], track.p_enu_camera_m[i], int(i), float(track.exposure_gain[i]))
    return (time.perf_counter() - t0) / frames.size


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--skip-full-res", action="store_true", help="leave out the 1280 x 960 drive")
    args = parser.parse_args()
    root = Path(tempfile.mkdtemp(prefix="bench_sim_"))
    try:
        base, _ = _timed_drive(root, "base", seed=args.seed, camera=False)
        print(f"baseline (GNSS + CAN + reference, no camera): {base:7.2f} s")
        sizes = [(0.5, "640x480")] + ([] if args.skip_full_res else [(1.0, "1280x960")])
        for scale, label in sizes:
            elapsed, n = _timed_drive(root, label, seed=args.seed, camera_scale=scale)
            print(
                f"drive with {label} camera ({n} frames, 2 processes): {elapsed:7.2f} s  "
                f"ratio to baseline {elapsed / base:6.1f}"
            )
        for scale, label in sizes:
            per = _render_per_frame(args.seed, scale)
            print(f"render {label}, 1 process: {1e3 * per:7.1f} ms/frame (mean of {_RENDER_SAMPLE} frames)")
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
