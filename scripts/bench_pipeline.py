"""Real-time factor of each method on a drive (default: the demo drive), front end included.

Real-time factor = drive duration / processing time (> 1 is faster than real time). Baseline, measured in
the same run: decoding every camera frame once, the I/O floor under any camera method.

    python scripts/bench_pipeline.py [--drive DIR] [--methods vo,vo+gps,imu+gps-tc,vo+gps-tc,joint]
        [--config FILE.toml]

With ``receiver_track = "dead-reckoning"`` in FILE its first pass is a shared step too.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from dr_fg.cli import config_values
from dr_fg.errors import DrFgError
from dr_fg.io import load_drive
from dr_fg.pipeline import Pipeline, RunConfig
from dr_fg.sim import demo_drive


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drive", type=Path, default=None, help="drive folder (default: the demo drive)")
    parser.add_argument("--methods", default="vo,vo+gps,imu+gps-tc,vo+gps-tc")
    parser.add_argument("--config", type=Path, default=None, help="run settings (TOML), as dr-fg run takes")
    args = parser.parse_args()
    methods = tuple(m for m in args.methods.split(",") if m)
    try:  # a bad file or setting is one line, as dr-fg run gives it
        config = RunConfig.build(**{**config_values(args.config), "methods": methods})
    except DrFgError as err:
        raise SystemExit(f"error: {err}") from None
    drive_path = args.drive or demo_drive()
    drive = load_drive(drive_path)
    duration_s = drive.can.t_s[-1] - drive.can.t_s[0]

    t0 = time.perf_counter()
    if drive.camera is not None:
        for i in range(len(drive.camera)):
            drive.camera.image(i)
    decode_s = time.perf_counter() - t0

    with tempfile.TemporaryDirectory() as out:
        output = Pipeline(drive_path, config).run(out)
    t = output.timings_s
    print(f"drive {drive.name}: {duration_s:.1f} s, {len(drive.camera) if drive.camera else 0} frames")
    print(f"baseline: decoding every frame {decode_s:.2f} s (real-time factor {duration_s / decode_s:.1f})")
    track = t.get("receiver track", 0.0)
    extra = f", the receiver track's first pass {track:.2f} s" if "receiver track" in t else ""
    print(f"shared steps: load {t['load']:.2f} s, GNSS products {t['gnss']:.2f} s{extra}")
    print(f"{'method':<12} {'time [s]':>9} {'real-time factor':>17} {'x decode':>9}")
    shared = t["load"] + t["gnss"] + track
    for m in methods:
        # The first method to need the VO, calibration or TC heading pays for it; later ones reuse it.
        total = t[m] + shared
        print(f"{m:<12} {t[m]:>9.2f} {duration_s / total:>17.2f} {total / decode_s:>9.1f}")
    staged_total = shared + sum(t[m] for m in methods)
    print(
        f"all listed methods together: {staged_total:.2f} s, real-time factor {duration_s / staged_total:.2f}"
    )


if __name__ == "__main__":
    main()
