"""Run the offline batch (method ``joint-batch``) over one drive: online smoother first, then our own
Levenberg-Marquardt over the whole graph; prints the cost of every iteration and the timings.

Run: ``python scripts/batch_optimization.py DRIVE [--no-camera] [--ordering colamd|metis] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from dr_fg.evaluate import evaluate_trajectory, reference_trajectory
from dr_fg.graph.batch import levenberg_marquardt
from dr_fg.graph.config import JointConfig
from dr_fg.graph.inputs import JointInputs
from dr_fg.graph.online import OnlineSmoother
from dr_fg.graph.result import NodeSeries
from dr_fg.io import load_drive
from dr_fg.io.results import write_tum
from dr_fg.products import gnss_products


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("drive", type=Path)
    ap.add_argument("--no-camera", action="store_true", help="the joint graph without landmarks")
    ap.add_argument("--ordering", choices=("colamd", "metis"), default="colamd")
    ap.add_argument(
        "--relative-tolerance",
        type=float,
        default=JointConfig().batch.relative_tolerance,
        help="stop when an iteration lowers the cost by less, relatively",
    )
    ap.add_argument("--out", type=Path, help="folder for trajectory_joint-batch.tum")
    args = ap.parse_args()

    drive = load_drive(args.drive)
    gnss = gnss_products(drive.gnss, drive.ephemerides, drive.origin)
    config = JointConfig(batch={"ordering": args.ordering, "relative_tolerance": args.relative_tolerance})
    inputs = JointInputs.from_drive(
        drive, gnss, p0_enu_m=gnss.rx.first_fix_enu_m(drive.origin), camera=not args.no_camera
    )
    t0 = time.perf_counter()
    res = OnlineSmoother(inputs, config).run()
    online_s = time.perf_counter() - t0
    graph = res.batch_graph()
    print(
        f"online: {online_s:.1f} s; graph of {graph.size()} factors on {res.values.size()} states "
        f"({res.dropped.size} landmark observations left out, as the smoother dropped them)"
    )
    t0 = time.perf_counter()
    lm = levenberg_marquardt(graph, res.values, config.batch)
    batch_s = time.perf_counter() - t0
    for i, cost in enumerate(lm.cost):
        lam = f", lambda {lm.lambdas[i - 1]:.0e}" if i else ""
        print(f"  iteration {i}: cost {cost:.3f}{lam}")
    print(
        f"batch: {batch_s:.2f} s ({lm.n_iterations} steps, {lm.n_rejected} rejected, stop: {lm.stop}); "
        f"linearise {lm.linearize_s:.2f} s, eliminate {lm.solve_s:.2f} s, cost {lm.error_s:.2f} s"
    )
    online = NodeSeries.from_states(res.node_t_s, res.smoothed)
    batch = NodeSeries.from_values(res.node_t_s, res.node_segment, lm.values)
    if drive.reference is not None:
        ref = reference_trajectory(drive.reference)
        for name, series in (("joint", online), ("joint-batch", batch)):
            m = evaluate_trajectory(series.trajectory, ref)
            print(
                f"{name}: error per 100 m {m['error_per_100m_m']:.3f} m, "
                f"heading RMS {m['heading_rms_deg']:.3f} deg"
            )
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        tr = batch.trajectory
        write_tum(args.out / "trajectory_joint-batch.tum", tr.t_s, tr.p_enu_m, tr.R_enu_body)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
