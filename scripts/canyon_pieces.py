"""Error per 100 m split by how much of each piece the canyon hides, over one or more run folders.

A piece counts as a canyon piece when more than ``--share`` of its GNSS epochs see fewer than
``--below`` satellites above the mask (the run's own ``n_visible``). Each method's piece errors are
pooled over the runs and averaged within each class; the ratios compare two methods on the same pieces.

    python scripts/canyon_pieces.py RUN_DIR [RUN_DIR ...] [--share 0.5] [--below 4]
        [--ratio vo+gps-tc/vo+gps]

RUN_DIR is a folder ``dr-fg run`` wrote (with its trajectories and gnss.npz).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from dr_fg.errors import DrFgError
from dr_fg.evaluate import piece_errors, reference_trajectory
from dr_fg.io import load_drive
from dr_fg.io.results_reader import read_results


def canyon_share(t_s: np.ndarray, n_visible: np.ndarray, t0_s, t1_s, below: int) -> np.ndarray:
    """Per piece [t0, t1): the share of its epochs with fewer than ``below`` visible satellites."""
    share = np.full(len(t0_s), np.nan)
    for k, (a, b) in enumerate(zip(t0_s, t1_s, strict=True)):
        inside = (t_s >= a) & (t_s < b)
        if inside.any():
            share[k] = np.mean(n_visible[inside] < below)
    return share


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="+", help="run folders written by dr-fg run")
    ap.add_argument("--share", type=float, default=0.5, help="canyon piece: share of epochs above this")
    ap.add_argument("--below", type=int, default=4, help="... with fewer visible satellites than this")
    ap.add_argument("--ratio", default="vo+gps-tc/vo+gps", help="A/B: mean error of A over that of B")
    args = ap.parse_args()
    if args.ratio.count("/") != 1:
        ap.error("--ratio must read A/B")
    num, den = args.ratio.split("/")
    errors: dict[str, list[float]] = {}
    canyon: list[bool] = []
    try:
        for folder in args.runs:
            run = read_results(folder)
            if run.gnss is None or run.drive_path is None:
                raise SystemExit(f"error: {folder}: the run kept no gnss.npz or no drive path")
            if errors and set(run.trajectories) != set(errors):
                raise SystemExit(f"error: {folder}: its methods differ from the first run's")
            ref = reference_trajectory(load_drive(run.drive_path).reference)
            pieces = {m: piece_errors(traj, ref) for m, traj in run.trajectories.items()}
            first = next(iter(pieces.values()))
            share = canyon_share(run.gnss.t_gps_s, run.gnss.n_visible, first.t0_s, first.t1_s, args.below)
            canyon += list(share > args.share)
            for m, p in pieces.items():
                errors.setdefault(m, []).extend(p.error_m.tolist())
    except DrFgError as err:
        raise SystemExit(f"error: {err}") from None
    mask = np.asarray(canyon)
    print(
        f"{mask.size} pieces, {mask.sum()} of them canyon pieces (> {args.share:.0%} of epochs below "
        f"{args.below} satellites)"
    )
    for label, sel in (("canyon", mask), ("other", ~mask)):
        means = {
            m: float(np.mean(np.asarray(e)[sel])) if sel.any() else float("nan") for m, e in errors.items()
        }
        cells = "  ".join(f"{m} {v:.3f}" for m, v in means.items())
        ratio = means[num] / means[den] if num in means and den in means else float("nan")
        print(f"  {label:6s} ({int(sel.sum()):3d}): {cells}   {args.ratio} {ratio:.2f}")


if __name__ == "__main__":
    main()
