"""A rerun recording of one run: trajectories in 3-D, camera frames with tracked features, the sky plot,
and time series of the heading error, satellites and estimated sensor states.

Entity paths (method names escaped as rerun entity-path parts, e.g. ``vo\\+gps``):

- ``/world``: ENU, z up. ``/world/reference`` and ``/world/est/<method>``: the whole path as a static
  line strip; ``.../pose``: the pose over time (a transform with its axes). ``/world/buildings``: the
  simulated buildings as wireframes (from the drive's ``truth/buildings.json``). ``/world/receiver``:
  the receiver positions the line of sight was computed from (static points; runs that kept them).
- ``/camera/image``: every ``image_stride``-th camera frame (JPEG); ``/camera/tracks``: the tracked
  features of every frame, inliers and outliers in two colours.
- ``/sky/satellites``: observed satellites per GNSS epoch in a polar sky plot (zenith at the centre,
  north up), labelled by PRN, coloured LOS / NLOS from the simulator's truth when the drive has it, else
  used / excluded / not used by the TC heading (by the conventional velocity when the run kept no TC
  choices); ``/sky/grid``: the elevation rings 0, 30, 60 deg.
- ``/plots/heading_error/<method>`` (deg), ``/plots/satellites/{visible,used,used_tc}``
  (used: by the conventional velocity; used_tc: by the TC heading, when the run kept it), and per
  ``states_<name>.npz`` (a method, or a shared step such as ``calibration``) ``/plots/wheel_scale/<name>``,
  ``/plots/gyro_bias/<name>`` (deg/s), ``/plots/gyro_scale_correction/<name>`` (%),
  ``/plots/clock_drift/<name>`` (m/s),
  ``/plots/clock_drift_slope/<name>`` (m/s^2); at the accepted TC headings, when the run kept them,
  ``/plots/tc_sigma/tc`` (their 1-sigma, deg) and ``/plots/tc_scale_error/tc`` (their windows'
  wheel-speed scale error ``eps``, %).
- ``/notes/<method>``: why a method has no heading-error series (its trajectory does not overlap the
  reference); ``/notes/sky``: how many GNSS epochs the drive's truth does not cover.

Timelines: ``gps_time`` (GPS seconds, as a duration since the GPS epoch) and, when the drive has a
reference, ``distance_cm`` (horizontal distance travelled along the reference, whole centimetres: rerun
sequence timelines are integers). Static data is logged once; long series go through
``rr.send_columns``.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from scipy.spatial.transform import Rotation

from dr_fg.errors import ConfigError, DataError
from dr_fg.io.containers import Drive, Reference
from dr_fg.io.results_reader import DriveTruth, RunResults, read_drive_truth
from dr_fg.trajectory import Trajectory
from dr_fg.viz.series import building_wireframes, distance_along, heading_error_deg, satellite_classes, sky_xy
from dr_fg.viz.style import (
    BUILDING_RGB,
    CONVENTIONAL_RGB,
    INLIER_RGB,
    OUTLIER_RGB,
    RECEIVER_RGB,
    REFERENCE_VIEWER_RGB,
    SAT_CLASS_RGB,
    SAT_EXCLUDED,
    TC_RGB,
    VISIBLE_RGB,
    method_colors,
)

APPLICATION_ID = "dr-fg"
IMAGE_STRIDE = 2
"""Default: log every second camera frame (the tracks of every frame are logged)."""
JPEG_QUALITY = 80
POSE_AXIS_LENGTH_M = 3.0
SKY_RINGS_DEG = (0.0, 30.0, 60.0)
# (entity group, states_<method>.npz key, factor to the displayed unit, displayed unit)
_STATE_PLOTS = (
    ("wheel_scale", "wheel_scale", 1.0, "-"),
    ("gyro_bias", "gyro_bias_radps", 180.0 / np.pi, "deg/s"),
    ("gyro_scale_correction", "gyro_scale_correction", 100.0, "%"),
    ("clock_drift", "clock_drift_mps", 1.0, "m/s"),
    ("clock_drift_slope", "clock_drift_slope_mps2", 1.0, "m/s^2"),
)


def _part(name: str) -> str:
    return rr.escape_entity_path_part(name)


def _distance_cm(ref: Reference, t_s: np.ndarray) -> np.ndarray:
    return np.round(100.0 * distance_along(ref, t_s)).astype(np.int64)


def _indexes(t_s: np.ndarray, ref: Reference | None) -> list[rr.TimeColumn]:
    cols = [rr.TimeColumn("gps_time", duration=np.asarray(t_s, dtype=float))]
    if ref is not None:
        cols.append(rr.TimeColumn("distance_cm", sequence=_distance_cm(ref, t_s)))
    return cols


def _rgba(rgb) -> np.ndarray:
    return np.array([*rgb, 255], dtype=np.uint8)


def _log_path(rec, path: str, traj: Trajectory, rgb, ref: Reference | None) -> None:
    """The whole path as a static line strip at ``path``, the pose over time at ``path/pose``."""
    rec.log(path, rr.LineStrips3D([traj.p_enu_m], colors=[_rgba(rgb)], radii=0.15), static=True)
    rec.log(f"{path}/pose", rr.TransformAxes3D(POSE_AXIS_LENGTH_M), static=True)
    q_xyzw = Rotation.from_matrix(traj.R_enu_body).as_quat()
    rec.send_columns(
        f"{path}/pose",
        indexes=_indexes(traj.t_s, ref),
        columns=rr.Transform3D.columns(translation=traj.p_enu_m, quaternion=q_xyzw),
    )


def _log_world(rec, results: RunResults, drive: Drive | None, truth: DriveTruth, colors: dict) -> None:
    ref = drive.reference if drive is not None else None
    rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    if ref is not None:
        _log_path(
            rec,
            "/world/reference",
            Trajectory.from_yaw(ref.t_s, ref.p_enu_m, ref.yaw_rad, ref.pitch_rad, ref.roll_rad),
            REFERENCE_VIEWER_RGB,
            ref,
        )
    for m, traj in results.trajectories.items():
        _log_path(rec, f"/world/est/{_part(m)}", traj, colors[m], ref)
    if results.gnss is not None and results.gnss.rx_enu_m is not None:
        rec.log(
            "/world/receiver",
            rr.Points3D(results.gnss.rx_enu_m, colors=[_rgba(RECEIVER_RGB)], radii=0.3),
            static=True,
        )
    if truth.buildings is not None:
        rec.log(
            "/world/buildings",
            rr.LineStrips3D(building_wireframes(truth.buildings), colors=[_rgba(BUILDING_RGB)], radii=0.05),
            static=True,
        )


def _log_camera(rec, results: RunResults, drive: Drive | None, image_stride: int) -> None:
    ref = drive.reference if drive is not None else None
    if drive is not None and drive.camera is not None:
        frames = np.arange(0, len(drive.camera), image_stride)
        d_cm = _distance_cm(ref, drive.camera.t_s[frames]) if ref is not None else None
        for k, i in enumerate(frames):
            rec.set_time("gps_time", duration=float(drive.camera.t_s[i]))
            if d_cm is not None:
                rec.set_time("distance_cm", sequence=int(d_cm[k]))
            rec.log("/camera/image", rr.Image(drive.camera.image(i)).compress(jpeg_quality=JPEG_QUALITY))
        rec.reset_time()
    vo = results.vo_tracks
    if vo is None or vo.frame_index.size == 0:
        return
    order = np.argsort(vo.frame_index, kind="stable")
    frames, counts = np.unique(vo.frame_index[order], return_counts=True)
    colors = np.where(vo.inlier[order, None], _rgba(INLIER_RGB), _rgba(OUTLIER_RGB))
    rec.send_columns(
        "/camera/tracks",
        indexes=_indexes(vo.frame_t_s[frames], ref),
        columns=rr.Points2D.columns(positions=vo.uv_px[order], colors=colors).partition(counts),
    )


def _log_sky(rec, results: RunResults, truth: DriveTruth, ref: Reference | None) -> None:
    g = results.gnss
    theta = np.linspace(0.0, 2.0 * np.pi, 73)
    rings = [(1.0 - e / 90.0) * np.column_stack([np.sin(theta), -np.cos(theta)]) for e in SKY_RINGS_DEG]
    rec.log(
        "/sky/grid",
        rr.LineStrips2D(
            rings + [np.array([[-1.0, 0.0], [1.0, 0.0]]), np.array([[0.0, -1.0], [0.0, 1.0]])],
            colors=[_rgba((120, 120, 120))],
            radii=0.004,
        ),
        static=True,
    )
    rec.log(
        "/sky/compass",
        rr.Points2D(
            [[0.0, -1.08], [1.08, 0.0], [0.0, 1.08], [-1.08, 0.0]], labels=["N", "E", "S", "W"], radii=0.001
        ),
        static=True,
    )
    if g is None:
        return
    seen = np.isfinite(g.el_rad) & np.isfinite(g.az_rad)
    cls, n_unmatched = satellite_classes(g, truth.gnss)
    if n_unmatched:
        rec.log(
            "/notes/sky",
            rr.TextLog(f"{n_unmatched} GNSS epochs have no truth epoch: shown as not used", level="WARN"),
            static=True,
        )
    e_idx, s_idx = np.nonzero(seen)  # row-major: grouped by epoch
    labels = [f"G{p:02d}" for p in g.prn[s_idx]]
    palette = np.array([_rgba(SAT_CLASS_RGB[k]) for k in sorted(SAT_CLASS_RGB)])
    keep_epochs = seen.any(axis=1)
    rec.send_columns(
        "/sky/satellites",
        indexes=_indexes(g.t_gps_s[keep_epochs], ref),
        columns=rr.Points2D.columns(
            positions=sky_xy(g.el_rad[seen], g.az_rad[seen]),
            colors=palette[cls[e_idx, s_idx]],
            labels=labels,
            radii=np.full(e_idx.size, 0.03),
        ).partition(seen.sum(axis=1)[keep_epochs]),
    )


def _log_scalars(rec, path: str, t_s: np.ndarray, values: np.ndarray, name: str, rgb, ref) -> None:
    rec.log(path, rr.SeriesLines(colors=[_rgba(rgb)], names=[name]), static=True)
    rec.send_columns(
        path, indexes=_indexes(t_s, ref), columns=rr.Scalars.columns(scalars=np.asarray(values, float))
    )


def _log_plots(rec, results: RunResults, ref: Reference | None, colors: dict) -> list[str]:
    """Log every time series; return the plot groups that received data (for the blueprint)."""
    groups = []
    if ref is not None:
        for m, traj in results.trajectories.items():
            try:
                t, _, err = heading_error_deg(traj, ref)
            except DataError as exc:
                rec.log(
                    f"/notes/{_part(m)}",
                    rr.TextLog(f"{m}: no heading error: {exc}", level="WARN"),
                    static=True,
                )
                continue
            _log_scalars(rec, f"/plots/heading_error/{_part(m)}", t, err, f"{m} [deg]", colors[m], ref)
        groups.append("heading_error")
    g = results.gnss
    if g is not None:
        counts = [("visible", g.n_visible, VISIBLE_RGB), ("used", g.conv_used.sum(axis=1), CONVENTIONAL_RGB)]
        if g.tc_used is not None:
            counts.append(("used_tc", g.tc_used.sum(axis=1), TC_RGB))
        if g.tc_cn0_excluded is not None:
            counts.append(("cn0_excluded_tc", g.tc_cn0_excluded.sum(axis=1), SAT_CLASS_RGB[SAT_EXCLUDED]))
        if g.long_pseudorange is not None:
            counts.append(("long_pseudorange", g.long_pseudorange.sum(axis=1), SAT_CLASS_RGB[SAT_EXCLUDED]))
        for name, count, rgb in counts:
            _log_scalars(rec, f"/plots/satellites/{name}", g.t_gps_s, count, name, rgb, ref)
        groups.append("satellites")
        groups += _log_tc_windows(rec, g, ref)
    for group, key, factor, unit in _STATE_PLOTS:
        have = [m for m, s in results.states.items() if key in s.series]
        for m in have:
            s = results.states[m]
            _log_scalars(
                rec,
                f"/plots/{group}/{_part(m)}",
                s.t_s,
                factor * s.series[key],
                f"{m} [{unit}]",
                colors[m],
                ref,
            )
        if have:
            groups.append(group)
    return groups


def _log_tc_windows(rec, g, ref) -> list[str]:
    """The accepted TC headings' 1-sigma (deg) and their windows' wheel-speed scale error (%), where the
    run kept them; return the plot groups logged."""
    groups = []
    if g.tc_accepted is None:
        return groups
    acc = g.tc_accepted
    for group, series, factor, unit in (
        ("tc_sigma", g.tc_sigma_rad, 180.0 / np.pi, "deg"),
        ("tc_scale_error", g.tc_speed_scale_error, 100.0, "%"),
    ):
        if series is not None and acc.any():
            _log_scalars(
                rec, f"/plots/{group}/tc", g.t_gps_s[acc], factor * series[acc], f"TC [{unit}]", TC_RGB, ref
            )
            groups.append(group)
    return groups


def blueprint(plot_groups: list[str]) -> rrb.Blueprint:
    """The layout: 3-D world above the camera and sky views, one time-series panel per plot group."""
    left = rrb.Vertical(
        rrb.Spatial3DView(origin="/world", name="world (ENU)"),
        rrb.Horizontal(
            rrb.Spatial2DView(origin="/camera", name="camera"),
            rrb.Spatial2DView(origin="/sky", name="sky plot (north up)"),
        ),
        row_shares=[3, 2],
    )
    plots = [rrb.TimeSeriesView(origin=f"/plots/{g}", name=g.replace("_", " ")) for g in plot_groups]
    return rrb.Blueprint(
        rrb.Horizontal(left, rrb.Vertical(*plots), column_shares=[3, 2]) if plots else left,
        collapse_panels=False,
    )


def log_run(
    results: RunResults,
    drive: Drive | None,
    *,
    recording: rr.RecordingStream,
    image_stride: int = IMAGE_STRIDE,
) -> rrb.Blueprint:
    """Log one run into ``recording``.

    Parameters
    ----------
    results
        The run (see :func:`dr_fg.io.results_reader.read_results`).
    drive
        The drive it ran on (reference, camera frames, ``truth/`` of a simulated drive), or None: then
        only the estimates, GNSS series, states and tracks are logged.
    recording
        Where to log.
    image_stride
        Log every ``image_stride``-th camera frame (>= 1).

    Returns
    -------
    The blueprint matching what was logged (the caller sends it, or passes it to a sink).
    """
    if image_stride < 1:
        raise ConfigError(f"image_stride must be >= 1, got {image_stride}")
    rec = recording
    truth = read_drive_truth(drive.path) if drive is not None else DriveTruth()
    ref = drive.reference if drive is not None else None
    colors = method_colors([*results.methods, *(s for s in results.states if s not in results.methods)])
    _log_world(rec, results, drive, truth, colors)
    _log_camera(rec, results, drive, image_stride)
    _log_sky(rec, results, truth, ref)
    return blueprint(_log_plots(rec, results, ref, colors))


def _recording(results: RunResults) -> rr.RecordingStream:
    return rr.RecordingStream(APPLICATION_ID, recording_id=results.path.name)


def save_rrd(
    results: RunResults, drive: Drive | None, path: str | Path, *, image_stride: int = IMAGE_STRIDE
) -> Path:
    """Write the recording of one run (see :func:`log_run`) with its blueprint to an ``.rrd`` file.

    Returns the file's path (open it with ``rerun FILE.rrd``).
    """
    path = Path(path)
    rec = _recording(results)
    rec.save(path)
    try:
        rec.send_blueprint(log_run(results, drive, recording=rec, image_stride=image_stride))
        rec.flush()
    finally:
        rec.disconnect()
    return path


def spawn_viewer(results: RunResults, drive: Drive | None, *, image_stride: int = IMAGE_STRIDE) -> None:
    """Start a rerun viewer and stream the recording of one run into it (see :func:`log_run`)."""
    rec = _recording(results)
    rec.spawn()
    rec.send_blueprint(log_run(results, drive, recording=rec, image_stride=image_stride))
    rec.flush()


def has_display() -> bool:
    """Whether a viewer window can open: on Linux, an X11 or Wayland display must be set."""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True
