"""Arrays derived for display: distance along the reference, heading error, sky-plot positions and
classes, building wireframes. Pure numpy; shared by the rerun recording and the report figures."""

from __future__ import annotations

import numpy as np

from dr_fg.evaluate import compare, reference_trajectory
from dr_fg.frames import wrap_angle
from dr_fg.io.containers import Reference
from dr_fg.io.results_reader import BuildingFootprints, GnssSeries, GnssTruth
from dr_fg.sim.raytrace import PATH_LOS, PATH_NLOS
from dr_fg.trajectory import Trajectory
from dr_fg.viz.style import SAT_EXCLUDED, SAT_LOS, SAT_NLOS, SAT_UNUSED, SAT_USED

TRUTH_TIME_TOL_S = 1e-3
"""Largest time difference at which a truth epoch is taken as the results' epoch, s."""


def distance_along(ref: Reference, t_s: np.ndarray) -> np.ndarray:
    """Horizontal path length of the reference from its first sample at times ``t_s``, m (linear between
    samples, held constant before the first and after the last sample)."""
    d = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(ref.p_enu_m[:, :2], axis=0), axis=1))])
    return np.interp(t_s, ref.t_s, d)


def heading_error_deg(est: Trajectory, ref: Reference) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``wrap(yaw_est - yaw_ref)`` in degrees at the reference times inside the estimate's span.

    Returns (t_s, distance_m, error_deg); distance as in :func:`dr_fg.evaluate.heading_error`.
    """
    c = compare(est, reference_trajectory(ref))
    return c.t_s, c.distance_m, np.degrees(wrap_angle(c.est_yaw_rad - c.ref_yaw_rad))


def sky_xy(el_rad: np.ndarray, az_rad: np.ndarray) -> np.ndarray:
    """Polar sky-plot position (..., 2): radius ``1 - el / 90 deg`` (zenith at the centre, horizon on the
    unit circle), east to +x and north to -y (screen coordinates: y grows downwards)."""
    r = 1.0 - np.asarray(el_rad) / (np.pi / 2.0)
    return np.stack([r * np.sin(az_rad), -r * np.cos(az_rad)], axis=-1)


def truth_path_class(gnss: GnssSeries, truth: GnssTruth) -> tuple[np.ndarray, int]:
    """The simulator's path class at the results' epochs and satellites, (E, S) int (-1 where unknown).

    Epochs match within :data:`TRUTH_TIME_TOL_S`, satellites by PRN. Returns the classes and the number of
    results epochs without a truth epoch.
    """
    n = truth.t_gps_s.size
    j = np.searchsorted(truth.t_gps_s, gnss.t_gps_s)
    lo, hi = np.clip(j - 1, 0, n - 1), np.clip(j, 0, n - 1)
    j = np.where(np.abs(truth.t_gps_s[lo] - gnss.t_gps_s) <= np.abs(truth.t_gps_s[hi] - gnss.t_gps_s), lo, hi)
    hit = np.abs(truth.t_gps_s[j] - gnss.t_gps_s) <= TRUTH_TIME_TOL_S
    col = {int(p): k for k, p in enumerate(truth.prn)}
    out = np.full(gnss.el_rad.shape, -1, dtype=int)
    for s, prn in enumerate(gnss.prn):
        k = col.get(int(prn))
        if k is not None:
            out[hit, s] = truth.path_class[j[hit], k]
    return out, int((~hit).sum())


def satellite_classes(gnss: GnssSeries, truth: GnssTruth | None) -> tuple[np.ndarray, int]:
    """Sky-plot class (E, S) of each observed satellite (``dr_fg.viz.style.SAT_*``).

    With the simulator's truth: LOS or NLOS (an observed satellite of another or unknown truth class is
    "not used"). Without it, the estimator's verdict: used, excluded by its residual test, or not used,
    from the TC heading when the run kept its choices (a signal its C/N0 left out counts as excluded),
    else from the conventional velocity.

    Returns the classes and the number of epochs the truth does not cover (0 without truth).
    """
    if truth is not None:
        pc, n_unmatched = truth_path_class(gnss, truth)
        return np.select([pc == PATH_LOS, pc == PATH_NLOS], [SAT_LOS, SAT_NLOS], SAT_UNUSED), n_unmatched
    if gnss.tc_used is not None and gnss.tc_excluded is not None:
        used, excluded = gnss.tc_used, gnss.tc_excluded
        if gnss.tc_cn0_excluded is not None:  # left out by their C/N0 before the window
            excluded = excluded | gnss.tc_cn0_excluded
        if gnss.long_pseudorange is not None:  # left out by their pseudoranges before any method
            excluded = excluded | gnss.long_pseudorange
    else:
        used, excluded = gnss.conv_used, gnss.conv_excluded
    return np.select([excluded, used], [SAT_EXCLUDED, SAT_USED], SAT_UNUSED), 0


def building_wireframes(b: BuildingFootprints) -> list[np.ndarray]:
    """Line strips outlining each prism, ENU in m: per building the closed ground ring (5, 3), the closed
    roof ring (5, 3) and the four vertical edges (2, 3)."""
    n = b.height_m.size
    ring = np.concatenate([b.footprint_enu_m, b.footprint_enu_m[:, :1]], axis=1)  # (N, 5, 2)
    ground = np.concatenate([ring, np.zeros((n, 5, 1))], axis=2)
    roof = np.concatenate([ring, np.broadcast_to(b.height_m[:, None, None], (n, 5, 1))], axis=2)
    edges = np.stack([ground[:, :4], roof[:, :4]], axis=2).reshape(-1, 2, 3)  # (N * 4, 2, 3)
    return [*ground, *roof, *edges]
