"""Time of the staged calibration fits on a drive: the gyro-bias fit with the paper's growing history
(the baseline, measured in the same run), a 120 s memory and the bias as a random walk (the Kalman
filter), the wheel-scale fit with its check of its own history, and what ``[wheel_scale]
refine_with_tc`` adds: a TC heading pass with the paper's calibration and the running median of its
windows' scales; and the same TC pass with ``[tc] nlos_cn0_deficit_db = 6`` (learning the C/N0
template and leaving out the weak signals) and with ``[tc] reliability_history = "accepted"`` (the
reliability test in time order).

    python scripts/bench_calibration.py [--drive DIR] [--repeat N]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from dr_fg.errors import DrFgError
from dr_fg.io import load_drive
from dr_fg.pipeline import RunConfig, RunContext, accepted_conventional, reference_series, run_tc_heading
from dr_fg.products import gnss_products
from dr_fg.sim import demo_drive
from dr_fg.staged.calibration import GyroBiasConfig, fit_gyro_bias, fit_wheel_scale
from dr_fg.staged.tc_scale import refine_wheel_scale

FITS = {
    "growing history (paper)": GyroBiasConfig(),
    "memory_s = 120": GyroBiasConfig(memory_s=120.0),
    "bias_walk_radps = 1.75e-5": GyroBiasConfig(bias_walk_radps=1.75e-5),
}


TC_OPTIONS = {
    "TC pass, nlos_cn0_deficit_db = 6": {"nlos_cn0_deficit_db": 6.0},
    "TC pass, reliability_history = accepted": {"reliability_history": "accepted"},
}
TC_STEPS = ("TC pass (refine_with_tc)", "running median of its windows", *TC_OPTIONS)


def _windows(result) -> int:
    """Accepted TC windows of a TC pass or of the refinement made from one."""
    return int(result.accepted.sum()) if hasattr(result, "accepted") else result.n_windows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drive", type=Path, default=None, help="drive folder (default: the demo drive)")
    parser.add_argument("--repeat", type=int, default=3, help="runs of each fit; the best counts")
    args = parser.parse_args()
    if args.repeat < 1:
        parser.error("--repeat must be at least 1")
    try:
        drive = load_drive(args.drive or demo_drive())
    except DrFgError as err:
        raise SystemExit(f"error: {err}") from None
    config = RunConfig.build(methods=("imu+gps-tc",))
    gnss = gnss_products(drive.gnss, drive.ephemerides, drive.origin, velocity_config=config.velocity)
    can = drive.can
    fixes, _, body_speed, _ = accepted_conventional(drive, gnss, config, can.yaw_rate_radps)
    speed, heading = reference_series(fixes, body_speed)
    print(
        f"drive {drive.name}: {can.t_s[-1] - can.t_s[0]:.0f} s, {can.t_s.size} CAN samples, "
        f"{gnss.velocity.t_gps_s.size} reference epochs; best of {args.repeat}"
    )
    fits = {
        f"gyro bias, {name}": lambda cfg=cfg: fit_gyro_bias(
            can.t_s,
            can.yaw_rate_radps,
            gnss.velocity.t_gps_s,
            heading,
            ref_speed_mps=speed,
            wheel_speed_mps=can.wheel_speed_mps,
            config=cfg,
        )
        for name, cfg in FITS.items()
    }
    fits["wheel scale"] = lambda: fit_wheel_scale(can.t_s, can.wheel_speed_mps, gnss.velocity.t_gps_s, speed)
    ctx = RunContext(drive, config, gnss)
    scale = ctx.calibration().wheel_scale
    fits[TC_STEPS[0]] = lambda: run_tc_heading(ctx, *ctx.calibrated_can())
    tc = fits[TC_STEPS[0]]()
    fits[TC_STEPS[1]] = lambda: refine_wheel_scale(
        can.t_s, scale, tc.t_gps_s, tc.speed_scale_error, tc.accepted, min_windows=50
    )
    for name, option in TC_OPTIONS.items():
        option_ctx = RunContext(
            drive, config.model_copy(update={"tc": config.tc.model_copy(update=option)}), gnss
        )
        fits[name] = lambda c=option_ctx: run_tc_heading(c, *ctx.calibrated_can())
    best, results = {}, {}
    for name, fit in fits.items():
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            results[name] = fit()
            times.append(time.perf_counter() - t0)
        best[name] = min(times)
    base = best["gyro bias, growing history (paper)"]
    for name, s in best.items():
        r = results[name]
        count = f"{_windows(r)} windows" if name in TC_STEPS else f"{r.n_used} references"
        print(f"  {name:39s} {1e3 * s:8.1f} ms   ratio {s / base:5.2f}   ({count})")


if __name__ == "__main__":
    main()
