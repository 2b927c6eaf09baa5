"""The joint methods of a run: ``joint`` (online fixed-lag smoother), ``joint-batch`` (offline batch over
the whole drive, started from the online result) and ``joint-novo`` (the online smoother without the
camera: what the landmarks add).

Each reads the drive and its GNSS products from the run context, never the reference. The online run is
shared: ``joint-batch`` starts from the states of ``joint`` (computed once per run). Per-method arrays
for the results folder (sensor states, the filtered poses, the NLOS rejections) are kept in
:data:`ARRAYS_KEY` of the context's cache for :func:`dr_fg.pipeline.run_arrays`.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from dr_fg.frames import mounting_change
from dr_fg.graph.batch import levenberg_marquardt
from dr_fg.graph.config import JointConfig
from dr_fg.graph.inputs import JointInputs
from dr_fg.graph.landmarks import EXTRINSIC, INTRINSICS
from dr_fg.graph.online import OnlineResult, OnlineSmoother
from dr_fg.graph.result import NodeSeries, rejected_measurements
from dr_fg.staged.methods import MethodResult
from dr_fg.trajectory import Trajectory

if TYPE_CHECKING:
    from dr_fg.pipeline import RunContext

METHOD_NAMES = ("joint", "joint-batch", "joint-novo")
"""The joint methods, as named in the CLI and in metrics."""

ARRAYS_KEY = "graph:arrays"
"""Cache entry: method name -> {"states": {...}, "rejected": (E, S) bool}."""


def joint_inputs(ctx: RunContext, *, camera: bool) -> JointInputs:
    """What the joint graph reads from a run context (the camera only when asked and present)."""
    return JointInputs.from_drive(ctx.drive, ctx.gnss, p0_enu_m=ctx.initial_position_enu_m(), camera=camera)


def _online(ctx: RunContext, use_camera: bool) -> tuple[OnlineResult, float]:
    cfg: JointConfig = ctx.config.graph
    cam = use_camera and cfg.camera.enabled and ctx.drive.camera is not None
    key = f"graph:online:{'camera' if cam else 'novo'}"
    if key not in ctx._cache:
        report = None if ctx.progress is None else (lambda i, n: ctx.progress("joint graph", i, n))
        t0 = time.perf_counter()
        smoother = OnlineSmoother(joint_inputs(ctx, camera=cam), cfg, ctx.config.vo.frontend)
        res = smoother.run(progress=report)
        if res.image_yaw is not None:  # the frames' clock, before anything is made of their poses
            ctx.camera_clock(res.image_yaw)
        ctx._cache[key] = (res, time.perf_counter() - t0)
    return ctx._cache[key]


def _mounting(ctx: RunContext, T_est: np.ndarray | None) -> dict:
    """:func:`dr_fg.frames.mounting_change` against the drive's calibration; empty where it was held
    fixed."""
    if T_est is None:
        return {}
    return mounting_change(np.asarray(ctx.drive.camera.calibration.T_body_camera, dtype=float), T_est)


def _focal_length(ctx: RunContext, K_est: np.ndarray | None) -> dict:
    """The estimated focal lengths and their change from the drive's calibration, %; empty where they
    were held fixed."""
    if K_est is None:
        return {}
    cal = ctx.drive.camera.calibration
    fx, fy = float(K_est[0, 0]), float(K_est[1, 1])
    return {
        "fx_px": fx,
        "fy_px": fy,
        "focal_length_change_pct": [100.0 * (fx / cal.fx - 1.0), 100.0 * (fy / cal.fy - 1.0)],
    }


def _diagnostics(ctx: RunContext, res: OnlineResult, wall_s: float) -> dict:
    u = res.update_s * 1e3
    hi = res.heading_init
    return {
        **res.counts,
        "online_s": wall_s,
        "frontend_s": res.frontend_s,
        "update_ms_median": float(np.median(u)) if u.size else float("nan"),
        "update_ms_p95": float(np.percentile(u, 95)) if u.size else float("nan"),
        "heading_init_t_s": hi.t_end_s,
        "heading_init_deg": float(np.degrees(hi.heading0_rad)),
        "heading_init_measurements": hi.n_measurements,
        "heading_init_cost_ratio": hi.cost_ratio,
        **_mounting(ctx, res.T_body_camera),
        **_focal_length(ctx, res.K),
    }


def _finish(
    ctx: RunContext,
    name: str,
    res: OnlineResult,
    series: NodeSeries,
    diagnostics: dict,
    extra=None,
    filtered: Trajectory | None = None,
):
    rejected = rejected_measurements(res.doppler, series, ctx.gnss.prr_mps.shape, res.rejection_weight)
    diagnostics["n_doppler_rejected"] = int(rejected.sum())
    states = series.arrays()
    if extra:
        states.update(extra)
    ctx._cache.setdefault(ARRAYS_KEY, {})[name] = {"states": states, "rejected": rejected}
    return MethodResult(name, series.trajectory, diagnostics, filtered)


def _online_method(ctx: RunContext, name: str, use_camera: bool) -> MethodResult:
    res, wall_s = _online(ctx, use_camera)
    series = NodeSeries.from_states(res.node_t_s, res.smoothed)
    filtered = {
        "filtered_t_s": res.filtered_t_s,
        "filtered_p_enu_m": res.filtered_p_enu_m,
        "filtered_yaw_rad": np.arctan2(res.filtered_R_enu_body[:, 1, 0], res.filtered_R_enu_body[:, 0, 0]),
    }
    trajectory = Trajectory(res.filtered_t_s, res.filtered_p_enu_m, res.filtered_R_enu_body)
    return _finish(ctx, name, res, series, _diagnostics(ctx, res, wall_s), filtered, trajectory)


def method_joint(ctx: RunContext) -> MethodResult:
    """``joint``: the online fixed-lag smoother with all sensors; its trajectory is the smoothed one."""
    return _online_method(ctx, "joint", True)


def method_joint_novo(ctx: RunContext) -> MethodResult:
    """``joint-novo``: the online smoother without the camera."""
    return _online_method(ctx, "joint-novo", False)


def method_joint_batch(ctx: RunContext) -> MethodResult:
    """``joint-batch``: Levenberg-Marquardt over the whole drive, started from the online states, on the
    factors the online smoother used (:meth:`~dr_fg.graph.online.OnlineResult.batch_graph`)."""
    res, wall_s = _online(ctx, True)
    t0 = time.perf_counter()
    graph = res.batch_graph()
    lm = levenberg_marquardt(graph, res.values, ctx.config.graph.batch)
    batch_s = time.perf_counter() - t0
    series = NodeSeries.from_values(res.node_t_s, res.node_segment, lm.values)
    diagnostics = {
        **res.counts,
        "online_s": wall_s,
        "batch_s": batch_s,
        "lm_iterations": lm.n_iterations,
        "lm_rejected_steps": lm.n_rejected,
        "lm_stop": lm.stop,
        "lm_cost_initial": lm.cost[0],
        "lm_cost_final": lm.cost[-1],
        "lm_linearize_s": lm.linearize_s,
        "lm_solve_s": lm.solve_s,
        "n_factors": int(graph.size()),
        "n_observations_left_out": int(res.dropped.size),
        "n_values": int(res.values.size()),
    }
    if lm.values.exists(EXTRINSIC):
        diagnostics.update(_mounting(ctx, lm.values.atPose3(EXTRINSIC).matrix()))
    if lm.values.exists(INTRINSICS):
        diagnostics.update(_focal_length(ctx, lm.values.atCal3_S2(INTRINSICS).K()))
    return _finish(ctx, "joint-batch", res, series, diagnostics)
