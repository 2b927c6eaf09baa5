"""Every method on several simulated drives: the accuracy table over seeds, with the ratios that matter.

Simulates ``--scenario`` (default shinjuku, 500 m, 640x480 camera) for each seed into ``--drives`` (kept
and reused), runs every method through the run pipeline and prints a Markdown table: error per 100 m and
heading RMS per method and seed, their means, ``joint / vo+gps-tc`` and ``vo+gps-tc / vo+gps`` per seed,
and the TC heading's availability on the epochs with 1-3 visible satellites.

    python scripts/seed_table.py --seeds 0,1,2,3,4 [--drives DIR] [--out DIR] [--config FILE.toml]
        [--camera-focal-errors E0,E1,...]

``--config`` takes run settings as ``dr-fg run --config`` does (RunConfig fields in TOML).
``--camera-focal-errors`` gives each seed's drive a focal length off in ``dataset.toml`` (as
``dr-fg simulate --camera-focal-error``; one fraction per seed): the same images, a miscalibrated camera.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from dr_fg.cli import config_values
from dr_fg.io import cache_dir
from dr_fg.pipeline import METHODS, Pipeline, RunConfig
from dr_fg.sim import simulate

CAMERA_SCALE = 0.5


def drive_for(scenario: str, seed: int, folder: Path, focal_error: float = 0.0) -> Path:
    name = f"{scenario}-seed{seed}" + (f"-focal{focal_error:+.6f}" if focal_error else "")
    path = folder / name
    if not (path / "dataset.toml").exists():
        simulate(scenario, path, seed=seed, camera_scale=CAMERA_SCALE, camera_focal_error=focal_error)
    return path


def few_satellite_availability(metrics: dict) -> float:
    """TC heading availability over the epochs with 1 to 3 visible satellites (NaN without any)."""
    tc = metrics["availability"]["tc"]
    rows = [tc[n] for n in (1, 2, 3) if n in tc]
    epochs = sum(r["epochs"] for r in rows)
    return sum(r["accepted"] for r in rows) / epochs if epochs else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="shinjuku")
    ap.add_argument("--seeds", default="0,1,2,3,4", help="comma-separated seeds")
    ap.add_argument("--drives", type=Path, default=cache_dir() / "seed-table", help="simulated drives")
    ap.add_argument("--out", type=Path, default=None, help="results folders (default: a temporary one)")
    ap.add_argument("--config", type=Path, default=None, help="run settings (TOML), as dr-fg run --config")
    ap.add_argument(
        "--camera-focal-errors", default=None, help="comma-separated focal-length errors, one per seed"
    )
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    focal = [0.0] * len(seeds)
    if args.camera_focal_errors is not None:
        try:
            focal = [float(e) for e in args.camera_focal_errors.split(",")]
        except ValueError:
            ap.error(f"--camera-focal-errors takes comma-separated numbers, not {args.camera_focal_errors!r}")
        if len(focal) != len(seeds):
            ap.error(f"--camera-focal-errors gives {len(focal)} values for {len(seeds)} seeds")
    methods = tuple(METHODS)
    settings = {**config_values(args.config), "methods": methods}
    out_root = args.out or Path(tempfile.mkdtemp(prefix="dr-fg-seeds-"))
    err = np.full((len(seeds), len(methods)), np.nan)
    head = np.full_like(err, np.nan)
    avail = np.full(len(seeds), np.nan)
    for i, seed in enumerate(seeds):
        path = drive_for(args.scenario, seed, args.drives, focal[i])
        run = Pipeline(path, RunConfig.build(**settings)).run(out_root / f"seed{seed}")
        for j, m in enumerate(methods):
            err[i, j] = run.metrics["methods"][m]["error_per_100m_m"]
            head[i, j] = run.metrics["methods"][m]["heading_rms_deg"]
        avail[i] = few_satellite_availability(run.metrics)
        print(f"seed {seed}: done ({run.out_dir})", flush=True)

    col = {m: j for j, m in enumerate(methods)}
    print(f"\nerror per 100 m [m] (heading RMS [deg]), {args.scenario}, 500 m per seed\n")
    ratios = "joint / vo+gps-tc | vo+gps-tc / vo+gps | TC avail. 1-3 sats"
    print("| seed | " + " | ".join(methods) + f" | {ratios} |")
    print("|---" * (len(methods) + 4) + "|")
    for i, seed in enumerate(seeds):
        cells = [f"{err[i, j]:.3f} ({head[i, j]:.2f})" for j in range(len(methods))]
        r1 = err[i, col["joint"]] / err[i, col["vo+gps-tc"]]
        r2 = err[i, col["vo+gps-tc"]] / err[i, col["vo+gps"]]
        print(f"| {seed} | " + " | ".join(cells) + f" | {r1:.2f} | {r2:.2f} | {avail[i]:.0%} |")
    mean_e, mean_h = err.mean(0), head.mean(0)
    cells = [f"{mean_e[j]:.3f} ({mean_h[j]:.2f})" for j in range(len(methods))]
    r1 = mean_e[col["joint"]] / mean_e[col["vo+gps-tc"]]
    r2 = mean_e[col["vo+gps-tc"]] / mean_e[col["vo+gps"]]
    print("| mean | " + " | ".join(cells) + f" | {r1:.2f} | {r2:.2f} | {np.nanmean(avail):.0%} |")

    j, tc, b, conv = col["joint"], col["vo+gps-tc"], col["joint-batch"], col["vo+gps"]
    staged = [col[m] for m in ("vo", "vo+gps", "imu+gps-tc", "vo+gps-tc")]
    checks = {
        "vo+gps-tc < imu+gps-tc < vo+gps": (err[:, tc] < err[:, col["imu+gps-tc"]])
        & (err[:, col["imu+gps-tc"]] < err[:, conv]),
        "vo worst on heading (staged methods)": head[:, col["vo"]] >= head[:, staged].max(1),
        "vo+gps-tc <= vo+gps": err[:, tc] <= err[:, conv],
        "vo+gps-tc <= 0.5 x vo+gps": err[:, tc] <= 0.5 * err[:, conv],
        "joint <= 0.8 x vo+gps-tc": err[:, j] <= 0.8 * err[:, tc],
        "joint-batch <= joint": err[:, b] <= err[:, j],
        "heading RMS joint <= vo+gps-tc": head[:, j] <= head[:, tc],
    }
    print()
    for name, ok in checks.items():
        print(f"{name}: {int(ok.sum())} of {ok.size} seeds")


if __name__ == "__main__":
    main()
