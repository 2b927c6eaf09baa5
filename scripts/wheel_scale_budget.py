"""The paper's wheel-scale references on simulated drives: how far off they are, and what a fit makes of them.

For each drive, the conventional Doppler speeds that the staged calibration accepts as wheel-scale
references (the run's defaults, or a ``--config`` file; the CAN stamps shifted as the run shifts them) are
compared with the reference speed at their
epochs. A reference "used a reflected signal" when one of the satellites of its fix arrived by a
reflection (``truth/gnss_truth.npz``: NLOS). Printed per drive: the references and the distinct seconds
they come from, the scale of the paper's least-squares fit and of the median speed ratio against the
simulated one (``truth/sensors.json``), and the mean relative speed error of the references with and
without a reflected signal; then the mean absolute scale errors over the drives.

    python scripts/wheel_scale_budget.py DRIVE [DRIVE ...] [--config FILE.toml]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from dr_fg.cli import config_values
from dr_fg.errors import DataError, DrFgError
from dr_fg.io import load_drive
from dr_fg.io.results_reader import read_drive_truth
from dr_fg.pipeline import (
    RunConfig,
    accepted_conventional,
    applied_can_time_offset,
    can_checks,
    can_shifted,
    reference_series,
)
from dr_fg.products import gnss_products
from dr_fg.sim.raytrace import PATH_NLOS
from dr_fg.staged.calibration import fit_wheel_scale


def simulated_scale(drive_path: Path) -> float:
    """The simulator's ``true speed / wheel speed`` (``truth/sensors.json``: wheel speed = true x
    ``wheel_scale``)."""
    path = drive_path / "truth" / "sensors.json"
    try:
        return 1.0 / float(json.loads(path.read_text())["wheel_scale"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise DataError(f"no simulated wheel_scale to compare with ({err})", path) from None


def drive_budget(drive_path: Path, config: RunConfig) -> dict:
    """The accepted references of one drive and the scales fitted to them (errors in %)."""
    drive = load_drive(drive_path)
    truth = read_drive_truth(drive_path).gnss
    if truth is None or drive.reference is None:
        raise DataError("needs truth/gnss_truth.npz and reference.csv (a simulated drive)", drive_path)
    gnss = gnss_products(drive.gnss, drive.ephemerides, drive.origin, velocity_config=config.velocity)
    drive = can_shifted(drive, applied_can_time_offset(can_checks(drive, gnss, config)[1], config))
    fixes, _, body_speed, _ = accepted_conventional(drive, gnss, config, drive.can.yaw_rate_radps)
    speed, _ = reference_series(fixes, body_speed)
    v, can = gnss.velocity, drive.can
    fit = fit_wheel_scale(can.t_s, can.wheel_speed_mps, v.t_gps_s, speed, config=config.wheel_scale)
    k = np.flatnonzero(fit.screening.accepted)
    t = v.t_gps_s[k]
    ref_v = drive.reference.v_enu_mps
    true_speed = np.hypot(*(np.interp(t, drive.reference.t_s, ref_v[:, i]) for i in range(2)))
    rel = speed[k] / true_speed - 1.0
    rows = np.searchsorted(truth.t_gps_s, t)
    cols = np.searchsorted(truth.prn, gnss.obs.prn)
    if rows.max(initial=0) >= truth.t_gps_s.size or not np.allclose(truth.t_gps_s[rows], t, atol=1e-6):
        raise DataError("the drive's GNSS epochs are not its truth's", drive_path)
    nlos = truth.path_class[np.ix_(rows, np.minimum(cols, truth.prn.size - 1))] == PATH_NLOS
    reflected = (nlos & v.used[k]).any(axis=1)
    wheel = np.interp(t, can.t_s, can.wheel_speed_mps)
    true_scale = simulated_scale(drive_path)
    return {
        "n": k.size,
        "seconds": np.unique(np.floor(t - t[0])).size if k.size else 0,
        "ls_pct": 100.0 * (fit.scale / true_scale - 1.0),
        "median_pct": 100.0 * (np.median(speed[k] / wheel) / true_scale - 1.0),
        "n_reflected": int(reflected.sum()),
        "reflected_pct": 100.0 * rel[reflected].mean() if reflected.any() else np.nan,
        "los_pct": 100.0 * rel[~reflected].mean() if (~reflected).any() else np.nan,
    }


def _pct(x: float) -> str:
    return "none" if np.isnan(x) else f"{x:+.3f} %"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("drives", type=Path, nargs="+", help="simulated drive folders")
    ap.add_argument("--config", type=Path, help="a TOML file of RunConfig fields (default: the defaults)")
    args = ap.parse_args()
    try:
        config = RunConfig.build(**config_values(args.config))
        parts = [(d, drive_budget(d, config)) for d in args.drives]
    except DrFgError as err:
        raise SystemExit(f"error: {err}") from None
    print("| drive | references (seconds) | least squares | median ratio | reflected: n, speed | others |")
    print("|---|---|---|---|---|---|")
    for d, b in parts:
        print(
            f"| {d.name} | {b['n']} ({b['seconds']}) | {b['ls_pct']:+.3f} % | {b['median_pct']:+.3f} % "
            f"| {b['n_reflected']}, {_pct(b['reflected_pct'])} | {_pct(b['los_pct'])} |"
        )
    ls = np.array([b["ls_pct"] for _, b in parts])
    med = np.array([b["median_pct"] for _, b in parts])
    print(
        f"\nscale off by {np.mean(np.abs(ls)):.3f} % (least squares) and {np.mean(np.abs(med)):.3f} % "
        f"(median ratio) on average over {len(parts)} drive(s); least squares high on {int((ls > 0).sum())}"
    )


if __name__ == "__main__":
    main()
