"""The accepted TC headings' errors on simulated drives, split by whether a reflected signal took part.

A window "holds a reflected signal" when one of the satellites its solution used arrived by a
reflection (the drive's ``truth/gnss_truth.npz``: NLOS) at any epoch of the window. Each accepted
heading is compared with the reference heading at its epoch; the errors are pooled over the runs.

    python scripts/tc_error_budget.py RUN_DIR [RUN_DIR ...]

RUN_DIR is a folder ``dr-fg run`` wrote with a TC method (``imu+gps-tc`` or ``vo+gps-tc``) on a
simulated drive; the drive is the one its run.toml names.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from dr_fg.errors import DataError, DrFgError
from dr_fg.frames import wrap_angle
from dr_fg.io import load_drive
from dr_fg.io.results_reader import read_drive_truth, read_results
from dr_fg.sim.raytrace import PATH_NLOS


def reflected_in_window(t_s, used, nlos, window_s: float) -> np.ndarray:
    """(E,) bool: whether a satellite used by the window ending at each epoch was reflected at any of
    the window's epochs ``(t_k - window_s, t_k]``. ``used`` and ``nlos`` are (E, S) bool."""
    start = np.searchsorted(t_s, t_s - window_s, side="right")
    # reflected[j, s] summed over epochs: the count inside a window is a difference of cumulative sums
    cum = np.vstack([np.zeros((1, nlos.shape[1]), dtype=int), np.cumsum(nlos, axis=0)])
    n_reflected = cum[np.arange(t_s.size) + 1] - cum[start]
    return ((n_reflected > 0) & used).any(axis=1)


def run_errors(run_dir: Path) -> dict[str, np.ndarray]:
    """Accepted TC heading errors (deg) of one run, by window class, and the satellites each used."""
    res = read_results(run_dir)
    if res.gnss is None or res.drive_path is None:
        raise DataError("needs gnss.npz and a [drive] path in run.toml", run_dir)
    truth = read_drive_truth(res.drive_path).gnss
    if truth is None:
        raise DataError("the drive has no truth/gnss_truth.npz (not a simulated drive?)", res.drive_path)
    g = res.gnss
    rows = np.searchsorted(truth.t_gps_s, g.t_gps_s)
    cols = np.searchsorted(truth.prn, g.prn)
    if (
        rows.max() >= truth.t_gps_s.size
        or not np.allclose(truth.t_gps_s[rows], g.t_gps_s, atol=1e-6)
        or not np.array_equal(truth.prn[np.minimum(cols, truth.prn.size - 1)], g.prn)
    ):
        raise DataError("the run's epochs or satellites are not the drive truth's", run_dir)
    nlos = truth.path_class[np.ix_(rows, cols)] == PATH_NLOS
    window_s = float(res.config["config"]["tc"]["window_s"])
    reflected = reflected_in_window(g.t_gps_s, g.tc_used, nlos, window_s)
    ref = load_drive(res.drive_path).reference
    yaw = np.interp(g.t_gps_s, ref.t_s, np.unwrap(ref.yaw_rad))
    err = np.degrees(wrap_angle(g.tc_heading_rad - yaw))
    acc = g.tc_accepted
    return {"error_deg": err[acc], "reflected": reflected[acc], "n_used": g.tc_used.sum(axis=1)[acc]}


def _line(name: str, e: np.ndarray) -> str:
    if e.size == 0:
        return f"{name:<32} {0:6d}"
    rms, p95 = np.sqrt(np.mean(e**2)), np.percentile(np.abs(e), 95)
    return f"{name:<32} {e.size:6d} {rms:8.3f} {p95:8.3f} {np.mean(e):+8.3f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="+", help="run folders written by dr-fg run")
    args = ap.parse_args()
    try:
        parts = [run_errors(r) for r in args.runs]
    except DrFgError as err:
        raise SystemExit(f"error: {err}") from None
    e = np.concatenate([p["error_deg"] for p in parts])
    refl = np.concatenate([p["reflected"] for p in parts])
    n = np.concatenate([p["n_used"] for p in parts])
    print(f"accepted TC headings over {len(parts)} run(s); error against the reference heading [deg]")
    print(f"{'':<32} {'count':>6} {'RMS':>8} {'p95 |e|':>8} {'mean':>8}")
    print(_line("all", e))
    print(_line("window with line of sight only", e[~refl]))
    print(_line("window with a reflected signal", e[refl]))
    for k in np.unique(n):
        print(_line(f"{k} satellites used", e[n == k]))
        print(_line("  line of sight only", e[(n == k) & ~refl]))
        print(_line("  with a reflected signal", e[(n == k) & refl]))


if __name__ == "__main__":
    main()
