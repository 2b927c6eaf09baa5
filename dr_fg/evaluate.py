"""Trajectory metrics in the horizontal (east-north) plane of the local ENU frame.

The estimate is interpolated at the times where it is compared (positions linear, yaw linear in the
unwrapped yaw): the reference sample times, and the reference times of the piece boundaries. Reference
samples outside the estimate's time span are left out and counted (``n_ref_outside``). Distance is the
reference's horizontal path length from the first compared reference sample; a piece boundary at
distance ``d`` is at the time where the (piecewise linear) reference path reaches ``d``.

- **error per 100 m**: consecutive complete pieces of ``piece_length_m`` of reference path. At each
  piece start the estimate's position is moved onto the reference position (translation only; the
  heading is not reset), and the piece's error is the horizontal distance between the two end points:
  ``|(e(t1) - e(t0)) - (r(t1) - r(t0))|``. The figure is the mean over the pieces, m per piece. Each
  piece's error vector is also split along the piece's reference chord ``r(t1) - r(t0)`` (positive:
  the estimate went too far; a wheel-scale error shows here) and across it (positive: the estimate
  ends to the left; a heading error shows here); NaN where the chord is shorter than a tenth of the
  piece (a U-turn or a loop).
- **accumulated error**: the estimate shifted so its position at the first compared time equals the
  reference's; ``|e(t) - r(t)|`` (horizontal) against distance.
- **heading error**: ``wrap(yaw_est - yaw_ref)`` against distance; RMS and max of its magnitude.
- **availability**: the fraction of GNSS epochs with an accepted absolute heading, per number of
  visible satellites.

A trajectory written by another tool may count time from its own start, or hold its poses in its own
level frame: :func:`shift_time` and :func:`align_at_reference_start` put it on the reference's time and
start pose, and :func:`overlap_problem` says why one shares no time with the reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dr_fg.errors import DataError
from dr_fg.frames import wrap_angle
from dr_fg.io.containers import Reference
from dr_fg.trajectory import Trajectory, align_start

PIECE_LENGTH_M = 100.0
"""The paper's piece length for the error per 100 m."""

MIN_CHORD_SHARE = 0.1
"""A piece's error is split along and across its reference chord only where the chord is at least this
share of the piece's path length."""


@dataclass(frozen=True)
class Comparison:
    """Estimate and reference at the compared reference times (n,), and the distance travelled."""

    t_s: np.ndarray
    distance_m: np.ndarray  # (n,) reference horizontal path length from the first compared sample
    ref_en_m: np.ndarray  # (n, 2)
    est_en_m: np.ndarray  # (n, 2)
    ref_yaw_rad: np.ndarray
    est_yaw_rad: np.ndarray
    n_ref_outside: int


@dataclass(frozen=True)
class PieceErrors:
    """Per piece: start distance (m), start and end time (s), horizontal end-point error (m), and its
    components along the piece's reference chord and to the left of it (m)."""

    start_distance_m: np.ndarray
    t0_s: np.ndarray
    t1_s: np.ndarray
    error_m: np.ndarray
    along_m: np.ndarray
    cross_m: np.ndarray

    @property
    def mean_m(self) -> float:
        """Mean error over the pieces, m (NaN without a complete piece)."""
        return float(np.mean(self.error_m)) if self.error_m.size else float("nan")


def reference_trajectory(ref: Reference) -> Trajectory:
    """The reference stream as a :class:`Trajectory` (attitude from its roll, pitch and yaw)."""
    return Trajectory.from_yaw(ref.t_s, ref.p_enu_m, ref.yaw_rad, ref.pitch_rad, ref.roll_rad)


def compare(est: Trajectory, ref: Trajectory) -> Comparison:
    """Interpolate ``est`` at the reference times inside its span (at least two are required)."""
    est.check()
    ref.check()
    problem = overlap_problem(est, ref)
    if problem is not None:
        raise DataError(f"estimate: {problem}")
    inside = (ref.t_s >= est.t_s[0]) & (ref.t_s <= est.t_s[-1])
    t = ref.t_s[inside]
    ref_en = ref.p_enu_m[inside, :2]
    distance = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(ref_en, axis=0), axis=1))])
    return Comparison(
        t_s=t,
        distance_m=distance,
        ref_en_m=ref_en,
        est_en_m=est.position_at(t)[:, :2],
        ref_yaw_rad=ref.yaw_rad[inside],
        est_yaw_rad=est.yaw_at(t),
        n_ref_outside=int((~inside).sum()),
    )


def shift_time(est: Trajectory, offset_s: float) -> Trajectory:
    """``est`` with ``offset_s`` (s) added to every time: e.g. the drive's first GPS second for a file
    that counts time from the start of the drive."""
    if not np.isfinite(offset_s):
        raise DataError(f"time offset must be finite, got {offset_s!r}")
    return Trajectory(est.t_s + offset_s, est.p_enu_m, est.R_enu_body)


def align_at_reference_start(est: Trajectory, ref: Trajectory) -> Trajectory:
    """``est`` from the first reference time inside its span on, moved rigidly (a rotation about up
    and a translation) onto the reference's position and yaw there.

    For a trajectory held in its own level frame (z up, body x forward), as a relative odometry writes
    it; the comparison then starts from the true pose, as the paper's error per 100 m does at every
    piece (where it resets the position but not the heading).
    """
    problem = overlap_problem(est, ref)
    if problem is not None:
        raise DataError(f"estimate: {problem}")
    i0 = int(np.searchsorted(ref.t_s, est.t_s[0]))  # the first reference time inside the estimate's span
    t0 = ref.t_s[i0]
    start = est.interpolate(np.concatenate([[t0], est.t_s[est.t_s > t0]]))
    return align_start(start, p0_enu_m=ref.p_enu_m[i0], yaw0_rad=float(ref.yaw_rad[i0]))


def overlap_problem(est: Trajectory, ref: Trajectory) -> str | None:
    """Why ``est`` shares too little time with ``ref`` to be scored (None if it shares enough): its
    span and the reference's, and, for times that fit the drive's duration from 0, the offset that
    puts them on the reference's time."""
    inside = (ref.t_s >= est.t_s[0]) & (ref.t_s <= est.t_s[-1])
    if inside.sum() >= 2:
        return None
    t0, t1 = float(ref.t_s[0]), float(ref.t_s[-1])
    msg = (
        f"times {float(est.t_s[0]):.3f}-{float(est.t_s[-1]):.3f} s share fewer than two samples with the "
        f"reference's {t0:.3f}-{t1:.3f} s"
    )
    if est.t_s[0] >= -1.0 and est.t_s[-1] <= (t1 - t0) + 1.0 and t0 > t1 - t0:
        msg += f" (times from the drive's start? --time-offset {t0:.3f} puts them on the reference's)"
    return msg


def _pieces(c: Comparison, est: Trajectory, piece_length_m: float) -> PieceErrors:
    if not piece_length_m > 0:
        raise DataError(f"piece length must be positive, got {piece_length_m!r}")
    n_pieces = int(np.floor(c.distance_m[-1] / piece_length_m + 1e-9))
    bounds = piece_length_m * np.arange(n_pieces + 1)
    # strictly increasing distance for the inverse map (a standstill repeats a distance)
    d_u, first = np.unique(c.distance_m, return_index=True)
    t_b = np.interp(bounds, d_u, c.t_s[first])
    ref_b = np.column_stack([np.interp(bounds, d_u, c.ref_en_m[first, k]) for k in range(2)])
    est_b = est.position_at(t_b)[:, :2]
    chord = np.diff(ref_b, axis=0)
    e = np.diff(est_b, axis=0) - chord
    length = np.linalg.norm(chord, axis=1)
    # a piece that ends near where it began (a U-turn, a loop) has no direction to split along: NaN
    u = chord / np.where(length >= MIN_CHORD_SHARE * piece_length_m, length, np.nan)[:, None]
    along, cross = np.sum(e * u, axis=1), u[:, 0] * e[:, 1] - u[:, 1] * e[:, 0]
    return PieceErrors(bounds[:-1], t_b[:-1], t_b[1:], np.linalg.norm(e, axis=1), along, cross)


def _accumulated(c: Comparison) -> np.ndarray:
    return np.linalg.norm((c.est_en_m - c.est_en_m[0]) - (c.ref_en_m - c.ref_en_m[0]), axis=1)


def piece_errors(est: Trajectory, ref: Trajectory, piece_length_m: float = PIECE_LENGTH_M) -> PieceErrors:
    """End-point errors of the consecutive complete pieces of ``piece_length_m`` reference path."""
    return _pieces(compare(est, ref), est, piece_length_m)


def accumulated_error(est: Trajectory, ref: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """(distance_m, error_m) at the compared reference times, from the true initial position."""
    c = compare(est, ref)
    return c.distance_m, _accumulated(c)


def heading_error(est: Trajectory, ref: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """(distance_m, error_rad): ``wrap(yaw_est - yaw_ref)`` at the compared reference times."""
    c = compare(est, ref)
    return c.distance_m, wrap_angle(c.est_yaw_rad - c.ref_yaw_rad)


def availability(accepted, n_visible) -> dict[int, dict[str, float]]:
    """Fraction of epochs with an accepted heading, per number of visible satellites.

    Parameters
    ----------
    accepted : (E,) bool, an absolute heading was accepted at the epoch.
    n_visible : (E,) int >= 0, satellites visible (usable) at the epoch.

    Returns
    -------
    ``{n: {"epochs": count, "accepted": count, "fraction": accepted / epochs}}`` for every ``n`` from 0
    to the largest count seen (``fraction`` is NaN where no epoch has that count).
    """
    acc = np.asarray(accepted, dtype=bool)
    nv = np.asarray(n_visible)
    if acc.shape != nv.shape or acc.ndim != 1:
        raise DataError(f"accepted {acc.shape} and n_visible {nv.shape} must be 1-D of the same length")
    if nv.size and (nv.min() < 0 or not np.issubdtype(nv.dtype, np.integer)):
        raise DataError("n_visible must hold non-negative integers")
    epochs = np.bincount(nv, minlength=1)
    hits = np.bincount(nv, weights=acc, minlength=epochs.size)
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = hits / epochs
    return {
        n: {"epochs": int(epochs[n]), "accepted": int(hits[n]), "fraction": float(frac[n])}
        for n in range(epochs.size)
    }


def evaluate_trajectory(est: Trajectory, ref: Trajectory, *, piece_length_m: float = PIECE_LENGTH_M) -> dict:
    """The headline figures of one estimate, JSON-ready (a figure without data is None).

    Keys: ``error_per_100m_m`` (mean piece error), ``error_per_piece_m`` (list) and its components
    ``along_track_per_piece_m`` and ``cross_track_per_piece_m`` (lists, signed), ``n_pieces``,
    ``final_error_m`` and ``max_error_m`` (accumulated error), ``heading_rms_deg``, ``heading_max_deg``,
    ``path_length_m`` (compared reference path), ``n_ref_outside`` and ``ref_outside_path_m`` (the
    reference samples, and the horizontal reference path, outside the estimate's span: not scored).
    """
    c = compare(est, ref)
    pieces = _pieces(c, est, piece_length_m)
    acc = _accumulated(c)
    dh_deg = np.degrees(np.abs(wrap_angle(c.est_yaw_rad - c.ref_yaw_rad)))
    return {
        "error_per_100m_m": pieces.mean_m if pieces.error_m.size else None,
        "error_per_piece_m": [float(e) for e in pieces.error_m],
        "along_track_per_piece_m": [float(e) for e in pieces.along_m],
        "cross_track_per_piece_m": [float(e) for e in pieces.cross_m],
        "n_pieces": int(pieces.error_m.size),
        "final_error_m": float(acc[-1]),
        "max_error_m": float(acc.max()),
        "heading_rms_deg": float(np.sqrt(np.mean(dh_deg**2))),
        "heading_max_deg": float(dh_deg.max()),
        "path_length_m": float(c.distance_m[-1]),
        "n_ref_outside": c.n_ref_outside,
        "ref_outside_path_m": max(ref.path_length_m - float(c.distance_m[-1]), 0.0),
    }
