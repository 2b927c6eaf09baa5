"""How much of a drive's camera-method figures is chance: every method again on nudged frames.

Runs the methods on the drive as it is, then ``--runs`` times with its frames nudged by one grey level
at ``--pixels`` seeded pixels per frame (``dr_fg.sim.perturb``: what two OpenCV builds' renderings of the
same simulated drive differ by), and prints a Markdown table: each method's error per 100 m and heading
RMS as they are, and their minimum, median and maximum over the nudged runs. Then, over the runs, how
often ``vo+gps-tc`` beats ``imu+gps-tc`` and the range of ``vo+gps-tc / vo+gps``. Methods without the
camera give the same figures every run; they are the baseline the others are compared with.

    python scripts/vo_spread.py [--drive DIR] [--runs 8] [--pixels 2] [--methods vo,vo+gps,...]
        [--config FILE.toml]

The default drive is the demo drive (``dr-fg demo``'s, generated into the cache on first use).
``--config`` takes run settings as ``dr-fg run --config`` does (RunConfig fields in TOML), so a
setting's effect on a camera method can be told from the chance.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from dr_fg.cli import config_values
from dr_fg.errors import DrFgError
from dr_fg.io import load_drive
from dr_fg.pipeline import Pipeline, RunConfig
from dr_fg.sim import demo_drive
from dr_fg.sim.perturb import nudged_drive

DEFAULT_METHODS = "vo,vo+gps,imu+gps-tc,vo+gps-tc"


def figures(pipeline: Pipeline, drive) -> dict[str, tuple[float, float]]:
    """Method -> (error per 100 m, heading RMS in deg) on ``drive``; NaN where it could not be scored."""
    _, _, metrics = pipeline.estimate(drive)
    nan = float("nan")
    methods = metrics["methods"]
    return {m: (v.get("error_per_100m_m", nan), v.get("heading_rms_deg", nan)) for m, v in methods.items()}


def spread_table(plain: dict, runs: list[dict]) -> list[str]:
    """Markdown rows: method, as is, and min / median / max over the nudged runs."""
    rows = [
        "| method | as is: error per 100 m [m] (heading RMS [deg]) | nudged: min | median | max |",
        "|---|---|---|---|---|",
    ]
    for m, (e, h) in plain.items():
        es = np.array([r[m][0] for r in runs])
        hs = np.array([r[m][1] for r in runs])
        cells = [f"{np.min(es):.3f} ({np.min(hs):.2f})", f"{np.median(es):.3f} ({np.median(hs):.2f})"]
        cells.append(f"{np.max(es):.3f} ({np.max(hs):.2f})")
        rows.append(f"| `{m}` | {e:.3f} ({h:.2f}) | " + " | ".join(cells) + " |")
    return rows


def main() -> None:
    try:
        spread()
    except DrFgError as err:  # bad drive or settings: one line, as the CLI does
        sys.exit(f"error: {err}")


def spread() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drive", help="drive folder (default: the demo drive)")
    ap.add_argument("--runs", type=int, default=8, help="nudged runs (seeds 1..runs)")
    ap.add_argument("--pixels", type=int, default=2, help="pixels nudged per frame")
    ap.add_argument("--methods", default=DEFAULT_METHODS, help="comma-separated methods")
    ap.add_argument("--config", type=Path, default=None, help="run settings (TOML), as dr-fg run --config")
    args = ap.parse_args()
    if args.runs < 1 or args.pixels < 1:
        ap.error(f"--runs and --pixels must be at least 1, got {args.runs} and {args.pixels}")

    path = args.drive or demo_drive()
    drive = load_drive(path)
    settings = {**config_values(args.config), "methods": tuple(args.methods.split(","))}
    pipeline = Pipeline(path, RunConfig.build(**settings))
    t0 = time.perf_counter()
    plain = figures(pipeline, drive)
    runs = []
    for seed in range(1, args.runs + 1):
        runs.append(figures(pipeline, nudged_drive(drive, seed, args.pixels)))
        row = ", ".join(f"{m} {e:.3f} ({h:.2f})" for m, (e, h) in runs[-1].items())
        print(f"nudged run {seed}: {row}", flush=True)
    print(
        f"\n{drive.name}: {args.runs} runs with {args.pixels} pixels per frame nudged by one grey level "
        f"({time.perf_counter() - t0:.0f} s)\n"
    )
    print("\n".join(spread_table(plain, runs)))
    if {"vo+gps-tc", "imu+gps-tc"} <= plain.keys():
        wins = sum(r["vo+gps-tc"][0] < r["imu+gps-tc"][0] for r in runs)
        print(f"\n`vo+gps-tc` below `imu+gps-tc` on {wins} of {len(runs)} nudged runs")
    if {"vo+gps-tc", "vo+gps"} <= plain.keys():
        ratio = [r["vo+gps-tc"][0] / r["vo+gps"][0] for r in runs]
        print(
            f"`vo+gps-tc` / `vo+gps`: {min(ratio):.2f}-{max(ratio):.2f} (as is "
            f"{plain['vo+gps-tc'][0] / plain['vo+gps'][0]:.2f})"
        )


if __name__ == "__main__":
    main()
