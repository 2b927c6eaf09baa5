"""Benchmark of the joint graph: online latency, its growth over a long drive, batch scaling, memory.

1. Online per-epoch update latency (median, p95) on the demo drive with and without the camera, and
   with the camera's focal length estimated too (its wall time against the camera run's, same run),
   and the real-time factor of ``joint`` there, front end (image decoding and tracking) included.
2. Latency growth on a long drive (camera off: rendering 6 km of images takes too long): p95 of the
   updates in the last fifth of the drive against the first fifth (must stay <= 1.3).
3. Batch scaling: our Levenberg-Marquardt on a drive and on one twice as long (camera off), both times
   and their ratio from this run (linear cost: <= 2.3).
4. Peak memory (``ru_maxrss`` of a child process) of ``joint-batch`` (online run, then the batch) on the
   long drive.

Drives are simulated once into ``dr_fg.io.cache_dir()/bench-graph``.
Run: ``python scripts/bench_graph.py`` (long drive 6 km, twice-as-long pair 3/6 km; about 15 min),
``--quick`` (1.5 / 3 km, no demo drive) or ``--demo`` (the demo drive only).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from dr_fg.graph.batch import levenberg_marquardt
from dr_fg.graph.config import CameraConfig, JointConfig
from dr_fg.graph.inputs import JointInputs
from dr_fg.graph.online import OnlineResult, OnlineSmoother
from dr_fg.io import cache_dir, load_drive
from dr_fg.products import gnss_products
from dr_fg.sim import demo_drive, simulate


def long_drive(length_m: float) -> Path:
    """A camera-less Shinjuku drive of ``length_m``, simulated on first use."""
    path = cache_dir() / "bench-graph" / f"shinjuku-{length_m:.0f}m-seed7"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        simulate("shinjuku", path, seed=7, length_m=length_m, camera=False)
    return path


def online(path: Path, camera: bool, config: JointConfig | None = None) -> tuple[OnlineResult, float, float]:
    """The online run over a drive: result, wall time (s) and the drive's duration (s)."""
    drive = load_drive(path)
    gnss = gnss_products(drive.gnss, drive.ephemerides, drive.origin)
    inputs = JointInputs.from_drive(drive, gnss, p0_enu_m=np.zeros(3), camera=camera)
    t0 = time.perf_counter()
    res = OnlineSmoother(inputs, config or JointConfig()).run()
    return res, time.perf_counter() - t0, float(res.node_t_s[-1] - res.node_t_s[0])


def latency_line(label: str, update_s: np.ndarray) -> str:
    u = 1e3 * update_s
    return f"{label}: median {np.median(u):.2f} ms, p95 {np.percentile(u, 95):.2f} ms over {u.size} updates"


def bench_demo() -> None:
    path = demo_drive()
    print(f"demo drive {path.name}")
    focal = JointConfig(camera=CameraConfig(estimate_focal_length=True))
    walls = {}
    for label, camera, config in (
        ("without VO", False, None),
        ("with VO", True, None),
        ("with VO, focal length estimated", True, focal),
    ):
        res, wall, duration = online(path, camera, config)
        walls[label] = wall
        print("  " + latency_line(label, res.update_s))
        print(
            f"    wall {wall:.1f} s for {duration:.1f} s of drive (front end {res.frontend_s:.1f} s): "
            f"real-time factor {duration / wall:.2f}"
        )
    ratio = walls["with VO, focal length estimated"] / walls["with VO"]
    print(f"  the focal length estimated: {ratio:.2f}x the wall time with VO")


def bench_growth(path: Path) -> None:
    res, wall, duration = online(path, False)
    u = res.update_s
    fifth = u.size // 5
    first, last = np.percentile(u[:fifth], 95), np.percentile(u[-fifth:], 95)
    print(f"long drive {path.name}: {duration:.0f} s, {u.size} updates, wall {wall:.1f} s")
    print("  " + latency_line("all", u))
    print(
        f"  p95 first fifth {1e3 * first:.2f} ms, last fifth {1e3 * last:.2f} ms: "
        f"ratio {last / first:.2f} (<= 1.3)"
    )


def batch_time(path: Path) -> tuple[float, int, int]:
    res, _, _ = online(path, False)
    t0 = time.perf_counter()
    graph = res.batch_graph()
    lm = levenberg_marquardt(graph, res.values, JointConfig().batch)
    return time.perf_counter() - t0, lm.n_iterations, graph.size()


def bench_scaling(short: Path, long: Path) -> None:
    t1, it1, n1 = batch_time(short)
    t2, it2, n2 = batch_time(long)
    print(f"batch {short.name}: {t1:.2f} s ({it1} iterations, {n1} factors)")
    print(f"batch {long.name}: {t2:.2f} s ({it2} iterations, {n2} factors)")
    print(
        f"  ratio {t2 / t1:.2f} for {n2 / n1:.2f}x the factors (<= 2.3); per iteration "
        f"{(t2 / max(it2, 1)) / (t1 / max(it1, 1)):.2f}"
    )


def memory_child(path: Path) -> None:
    """In a fresh process: online run, then the batch; prints JSON with the peak resident memory."""
    t0 = time.perf_counter()
    res, _, _ = online(path, False)
    lm = levenberg_marquardt(res.batch_graph(), res.values, JointConfig().batch)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(
        json.dumps(
            {
                "peak_mb": peak_mb,
                "wall_s": time.perf_counter() - t0,
                "factors": res.graph.size(),
                "states": res.values.size(),
                "iterations": lm.n_iterations,
            }
        )
    )


def bench_memory(path: Path) -> None:
    out = subprocess.run(
        [sys.executable, __file__, "--memory-child", str(path)], capture_output=True, text=True, check=True
    )
    r = json.loads(out.stdout.strip().splitlines()[-1])
    print(
        f"joint-batch on {path.name}: peak memory {r['peak_mb']:.0f} MB (ru_maxrss), {r['factors']} factors, "
        f"{r['states']} states, {r['iterations']} iterations, {r['wall_s']:.1f} s"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="1.5 / 3 km drives, no demo drive")
    ap.add_argument("--demo", action="store_true", help="the demo drive only")
    ap.add_argument("--memory-child", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.memory_child is not None:
        memory_child(args.memory_child)
        return
    short_m, long_m = (1500.0, 3000.0) if args.quick else (3000.0, 6000.0)
    if not args.quick:
        bench_demo()
    if args.demo:
        return
    long = long_drive(long_m)
    bench_growth(long)
    bench_scaling(long_drive(short_m), long)
    bench_memory(long)


if __name__ == "__main__":
    main()
