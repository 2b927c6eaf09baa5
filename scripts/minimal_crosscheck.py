"""The library's ``imu+gps-tc`` against the minimal one written from the paper alone, on finished runs.

For each run folder (written by ``dr-fg run`` with ``imu+gps-tc``), the minimal implementation of
``tests/minimal_imu_gps_tc.py`` runs on the drive its run.toml names, from the same start (the receiver
track's first fix), calibrated online as the method is and, beside it, by one batch fit over the whole
drive (which no online method can have); all are scored against the drive's reference the way ``dr-fg
evaluate`` scores: error per 100 m [m] (heading RMS [deg]).

    python scripts/minimal_crosscheck.py RUN_DIR [RUN_DIR ...]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dr_fg.errors import DataError, DrFgError
from dr_fg.evaluate import evaluate_trajectory, reference_trajectory
from dr_fg.io import load_drive
from dr_fg.io.results_reader import read_results
from dr_fg.products import gnss_products

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from minimal_imu_gps_tc import (  # noqa: E402  (the independent reference lives in tests/)
    NoTcHeading,
    TooFewReferences,
    minimal_imu_gps_tc,
)

METHOD = "imu+gps-tc"


CALIBRATIONS = ("online", "batch")


def compare(run_dir: Path) -> tuple[dict, dict[str, dict | str]]:
    """(library's scores, the minimal implementation's scores per calibration) on one run's drive; for
    a minimal one that could not run, why."""
    res = read_results(run_dir)
    if res.drive_path is None or METHOD not in res.trajectories:
        raise DataError(f"needs a [drive] path in run.toml and trajectory_{METHOD}.tum", run_dir)
    drive = load_drive(res.drive_path)
    if drive.reference is None:
        raise DataError("the drive has no reference.csv to score against", res.drive_path)
    ref = reference_trajectory(drive.reference)
    gnss = gnss_products(drive.gnss, drive.ephemerides, drive.origin)
    ours = evaluate_trajectory(res.trajectories[METHOD], ref)
    p0 = gnss.rx.first_fix_enu_m(drive.origin)
    theirs: dict[str, dict | str] = {}
    for calibration in CALIBRATIONS:
        try:
            minimal, _ = minimal_imu_gps_tc(drive, gnss, p0, calibration)
            theirs[calibration] = evaluate_trajectory(minimal, ref)
        except NoTcHeading:  # nothing to score
            theirs[calibration] = "no TC heading accepted"
        except TooFewReferences as err:
            theirs[calibration] = f"not calibrated: {err}"
    return ours, theirs


def _cell(scores: dict | str) -> str:
    if isinstance(scores, str):
        return scores
    return f"{scores['error_per_100m_m']:.3f} ({scores['heading_rms_deg']:.2f})"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="+", help="run folders written by dr-fg run")
    args = ap.parse_args()
    print("| run | library | minimal, online | minimal, batch |\n|---|---|---|---|")
    worse = dict.fromkeys(CALIBRATIONS, 0)
    for run in args.runs:
        try:
            ours, theirs = compare(run)
        except DrFgError as err:
            raise SystemExit(f"error: {err}") from None
        cells = [_cell(m) for m in (ours, *theirs.values())]
        print(f"| {run} | {' | '.join(cells)} |")
        for calibration, scores in theirs.items():
            scored = isinstance(scores, dict)
            worse[calibration] += scored and ours["error_per_100m_m"] > scores["error_per_100m_m"]
    for calibration, n in worse.items():
        print(
            f"library worse than the minimal one calibrated {calibration} on {n} of {len(args.runs)} run(s)"
        )


if __name__ == "__main__":
    main()
