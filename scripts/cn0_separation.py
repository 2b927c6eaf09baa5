"""How well C/N0 tells reflected signals apart: a simulated drive against the real smartLoc Berlin drive.

For each drive the line-of-sight C/N0 envelope is the 95th percentile of the tracked signals' C/N0 in
each 10 deg of elevation (bins of at least 50 signals, made non-decreasing with elevation), and a
signal is *weak* when it lies more than ``--margin`` dB below the envelope at its elevation.

- Simulated drive (its ``truth/gnss_truth.npz``): the share of reflected (NLOS) signals among the weak
  and among the others.
- smartLoc Berlin Potsdamer Platz (``pseudorange3`` lines: pseudorange, satellite position, elevation,
  C/N0; ``point3`` reference positions): the pseudorange residual against the reference position, less a
  receiver clock per epoch and constellation (the median residual, which the reflections bias too); the
  share of residuals over 30 m among the weak signals and among the others.

    python scripts/cn0_separation.py --drive SIM_DRIVE
        --smartloc ../shared/data/drives/smartloc_berlin_potsdamer_platz [--margin 6]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from dr_fg.errors import DataError, DrFgError
from dr_fg.sim.raytrace import PATH_LOS, PATH_NLOS

BIN_DEG = 10.0
MIN_PER_BIN = 50
LARGE_RESIDUAL_M = 30.0


def los_envelope_dbhz(el_deg: np.ndarray, cn0_dbhz: np.ndarray) -> np.ndarray:
    """The envelope (dB-Hz) at each signal's elevation: per-bin 95th percentiles, non-decreasing,
    interpolated between bin centres and held beyond the outer ones."""
    centres, level = [], []
    for lo in np.arange(0.0, 90.0, BIN_DEG):
        inside = (el_deg >= lo) & (el_deg < lo + BIN_DEG)
        if inside.sum() >= MIN_PER_BIN:
            centres.append(lo + BIN_DEG / 2)
            level.append(np.percentile(cn0_dbhz[inside], 95))
    if not centres:
        raise DataError(f"no elevation bin holds {MIN_PER_BIN} signals")
    return np.interp(el_deg, centres, np.maximum.accumulate(level))


def simulated(drive: Path, margin_db: float) -> str:
    path = drive / "truth" / "gnss_truth.npz"
    if not path.is_file():
        raise DataError("no truth/gnss_truth.npz (not a simulated drive?)", path)
    tr = np.load(path)
    signal = tr["tracked"] & np.isin(tr["path_class"], (PATH_LOS, PATH_NLOS))
    el, cn0, nlos = np.degrees(tr["elevation_rad"][signal]), tr["cn0_dbhz"][signal], tr["path_class"][signal]
    weak = cn0 < los_envelope_dbhz(el, cn0) - margin_db
    nlos = nlos == PATH_NLOS
    return (
        f"{drive.name}: {signal.sum()} signals, {weak.mean():.0%} weak; reflected among the weak "
        f"{nlos[weak].mean():.1%}, among the others {nlos[~weak].mean():.1%}"
    )


def _rows(path: Path, tag: str, n: int) -> np.ndarray:
    if not path.is_file():
        raise DataError("not found", path)
    with open(path) as f:
        return np.array(
            [[float(x) for x in line.split()[1 : n + 1]] for line in f if line.startswith(tag + " ")]
        )


def smartloc(folder: Path, margin_db: float) -> str:
    # columns: t, pseudorange, variance, satellite ECEF x y z, id, system, elevation, C/N0
    pr = _rows(folder / "Berlin_Potsdamer_Platz_RTK_Input.txt", "pseudorange3", 10)
    gt = _rows(folder / "Berlin_Potsdamer_Platz_RTK_GT.txt", "point3", 4)
    t, system, el, cn0 = pr[:, 0], pr[:, 7], pr[:, 8], pr[:, 9]
    rx = np.column_stack([np.interp(t, gt[:, 0], gt[:, k]) for k in (1, 2, 3)])
    residual = pr[:, 1] - np.linalg.norm(pr[:, 3:6] - rx, axis=1)
    _, group = np.unique(np.column_stack([t, system]), axis=0, return_inverse=True)
    clock = np.array([np.median(residual[group == g]) for g in range(group.max() + 1)])
    large = np.abs(residual - clock[group]) > LARGE_RESIDUAL_M
    weak = cn0 < los_envelope_dbhz(el, cn0) - margin_db
    return (
        f"smartLoc Berlin: {t.size} signals, {weak.mean():.0%} weak; residual over {LARGE_RESIDUAL_M:.0f} m "
        f"among the weak {large[weak].mean():.1%}, among the others {large[~weak].mean():.1%}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drive", type=Path, help="a simulated drive folder")
    ap.add_argument("--smartloc", type=Path, help="the smartLoc Berlin Potsdamer Platz folder")
    ap.add_argument("--margin", type=float, default=6.0, help="dB below the envelope that counts as weak")
    args = ap.parse_args()
    try:
        if args.drive is not None:
            print(simulated(args.drive, args.margin))
        if args.smartloc is not None:
            print(smartloc(args.smartloc, args.margin))
    except DrFgError as err:
        raise SystemExit(f"error: {err}") from None


if __name__ == "__main__":
    main()
