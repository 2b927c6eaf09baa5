"""Run the online joint smoother (method ``joint``) over one drive and print what it did.

Writes, when ``--out`` is given, ``trajectory_joint.tum`` (the fixed-lag smoothed poses) and
``trajectory_joint-filtered.tum`` (the newest pose right after each epoch's update).

Run: ``python scripts/online_smoothing.py DRIVE [--no-camera] [--lag 4] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from dr_fg.evaluate import evaluate_trajectory, reference_trajectory
from dr_fg.graph.config import JointConfig
from dr_fg.graph.inputs import JointInputs
from dr_fg.graph.online import OnlineSmoother
from dr_fg.graph.result import NodeSeries
from dr_fg.io import load_drive
from dr_fg.io.results import write_tum
from dr_fg.products import gnss_products
from dr_fg.trajectory import Trajectory


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("drive", type=Path)
    ap.add_argument("--no-camera", action="store_true", help="the joint graph without landmarks")
    ap.add_argument("--lag", type=float, default=JointConfig().smoother.lag_s, help="smoother lag, s")
    ap.add_argument("--out", type=Path, help="folder for the TUM trajectories")
    args = ap.parse_args()

    drive = load_drive(args.drive)
    gnss = gnss_products(drive.gnss, drive.ephemerides, drive.origin)
    config = JointConfig(smoother={"lag_s": args.lag})
    inputs = JointInputs.from_drive(
        drive, gnss, p0_enu_m=gnss.rx.first_fix_enu_m(drive.origin), camera=not args.no_camera
    )
    t0 = time.perf_counter()
    res = OnlineSmoother(inputs, config).run()
    wall = time.perf_counter() - t0
    duration = float(res.node_t_s[-1] - res.node_t_s[0])
    u = 1e3 * res.update_s
    print(
        f"drive {drive.name}: {duration:.1f} s, {res.counts['n_nodes']} nodes "
        f"({res.counts['n_keyframe_nodes']} keyframes), camera {'off' if inputs.camera is None else 'on'}"
    )
    print(f"wall {wall:.1f} s (front end {res.frontend_s:.1f} s): real-time factor {duration / wall:.2f}")
    print(
        f"update latency median {np.median(u):.2f} ms, p95 {np.percentile(u, 95):.2f} ms, "
        f"max {u.max():.1f} ms"
    )
    print(
        f"initial heading {np.degrees(res.heading_init.heading0_rad):.2f} deg from the first "
        f"{res.heading_init.t_end_s - res.node_t_s[0]:.1f} s"
    )
    for key, value in res.counts.items():
        print(f"  {key}: {value}")
    smoothed = NodeSeries.from_states(res.node_t_s, res.smoothed)
    filtered = Trajectory(res.filtered_t_s, res.filtered_p_enu_m, res.filtered_R_enu_body)
    if drive.reference is not None:
        ref = reference_trajectory(drive.reference)
        for name, traj in (("smoothed", smoothed.trajectory), ("filtered", filtered)):
            m = evaluate_trajectory(traj, ref)
            print(
                f"{name}: error per 100 m {m['error_per_100m_m']:.3f} m, heading RMS "
                f"{m['heading_rms_deg']:.3f} deg, final error {m['final_error_m']:.2f} m"
            )
    print(
        f"wheel scale {smoothed.wheel_scale[-1]:.5f}, "
        f"gyro bias {np.degrees(smoothed.gyro_bias_radps[-1]):.4f} deg/s"
    )
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        tr = smoothed.trajectory
        write_tum(args.out / "trajectory_joint.tum", tr.t_s, tr.p_enu_m, tr.R_enu_body)
        write_tum(
            args.out / "trajectory_joint-filtered.tum", filtered.t_s, filtered.p_enu_m, filtered.R_enu_body
        )
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
