"""Cost of the heading correction on a drive: the smoothed offsets against the paper's blocks.

Both correct the same wheel + gyro dead reckoning with the same accepted TC headings (the run's
``imu+gps-tc``); the blocks, measured in the same run, are the baseline.

    python scripts/bench_correction.py [--drive DIR] [--repeats N]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from dr_fg.io import load_drive
from dr_fg.pipeline import RunConfig, RunContext
from dr_fg.products import gnss_products
from dr_fg.sim import demo_drive
from dr_fg.staged.correction import CorrectionConfig, correct_heading
from dr_fg.staged.dead_reckoning import dead_reckon
from dr_fg.staged.methods import initial_yaw_rad


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drive", type=Path, default=None, help="drive folder (default: the demo drive)")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    drive = load_drive(args.drive or demo_drive())
    ctx = RunContext(drive, RunConfig(), gnss_products(drive.gnss, drive.ephemerides, drive.origin))
    fixes = ctx.tc().fixes()
    wheel, yaw_rate = ctx.calibrated_can()
    start = dead_reckon(ctx.t_can_s, wheel, yaw_rate, p0_enu_m=np.zeros(3), yaw0_rad=0.0)
    rel = dead_reckon(
        ctx.t_can_s, wheel, yaw_rate, p0_enu_m=np.zeros(3), yaw0_rad=initial_yaw_rad(start, fixes)
    )
    restarts = drive.can.gaps()[:, 1]
    duration_s = ctx.t_can_s[-1] - ctx.t_can_s[0]
    print(f"drive {drive.name}: {duration_s:.0f} s, {int(fixes.usable().sum())} TC headings")
    times = {}
    for offset in ("block", "smoothed"):
        cfg = CorrectionConfig(offset=offset)
        t0 = time.perf_counter()
        for _ in range(args.repeats):
            res = correct_heading(rel, fixes, config=cfg, restarts_t_s=restarts)
        times[offset] = (time.perf_counter() - t0) / args.repeats
        print(
            f"{offset:<9} {1e3 * times[offset]:8.1f} ms per correction "
            f"({int(np.count_nonzero(res.n_fixes))} of {res.n_fixes.size} blocks with headings)"
        )
    print(f"smoothed / blocks: {times['smoothed'] / times['block']:.2f}")


if __name__ == "__main__":
    main()
