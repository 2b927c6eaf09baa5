"""Smoothing of the block heading offsets of the correction (:mod:`dr_fg.staged.correction`) over time.

The paper's correction turns each block by the mean offset of its own absolute headings, so every
block's heading carries that block's noise in full, however little the relative trajectory drifted.
Here the offset is a random walk whose increments have the variance
``q (t' - t) + a (theta(t') - theta(t))^2``: ``q`` (rad^2/s) is the relative trajectory's heading drift
in time and ``a`` its drift with the angle ``theta`` it turns (a yaw-rate scale error, a time offset
between the relative and the absolute headings, or an antenna lever arm written wrong all move the
offset in turns and leave it on straights). Each block's mean offset ``z_j`` measures it with variance
``c r_j``. A Kalman filter runs forward over the blocks and a Rauch-Tung-Striebel pass backward, so the
smoothed offset of a block weighs its own headings against its neighbours' by how far the relative
trajectory can have turned in between. ``q -> infinity`` gives back the paper's block means; ``q = a =
0`` one weighted mean for the whole drive.

``r_j`` is the variance of one of the block's headings, not of their mean: the headings of a block come
from overlapping time-series windows and share most of their errors. ``c`` scales the headings' own
sigmas, which a reflected signal can leave optimistic.

Outliers: a block offset may come from a reflection that the acceptance tests and the correction's
gate let through, degrees off with a sigma below one. The measurement model is therefore a mixture:
with probability ``OUTLIER_SHARE`` an offset is spread evenly over the gate's span, and the filter
leaves out (and counts) a block that is likelier an outlier than not: 3.5 sigma off for a 0.3 deg sigma
and the correction's 10 deg gate.

``q``, ``a`` and ``c`` are chosen by maximum likelihood of the filter's innovations over a grid
(:func:`fit_noise`): a VO that drifts 0.05 deg per minute averages the headings over minutes, a dead
reckoning that drifts 0.4 deg per minute over seconds, and one whose stamps run late follows them in
the turns and averages them on the straights. A restart (a time from which the relative heading no
longer follows from before it, see the correction) makes the offset unknown again: each stretch
between restarts is filtered and smoothed on its own.
"""

from __future__ import annotations

import numpy as np

from dr_fg.checks import as_times
from dr_fg.errors import DataError

WALK_GRID_RAD2PS = np.logspace(-12.0, -2.0, 41)
"""The random-walk intensities q (rad^2/s) the likelihood chooses from: a drift of 0.0004 deg to 44 deg
in a minute (the largest is the paper's blocks in effect)."""

TURN_WALK_GRID = np.concatenate([[0.0], np.logspace(-6.0, -1.0, 11)])
"""The turn terms a (rad^2 per rad^2 turned) the likelihood chooses from: none, or a drift of 0.1 % to
32 % of the angle turned (sqrt(a))."""

VARIANCE_SCALE_GRID = 2.0 ** np.arange(-2, 5)
"""The scales c of the headings' variances the likelihood chooses from: sigmas from half to four times
those stated (a TC heading's sigma ran 1.7 times its error on the demo drive; a reflection's
conventional fix can be degrees off with a sigma below one)."""

OUTLIER_SHARE = 0.05
"""Prior probability that a block offset is an outlier."""

DIFFUSE_RAD2 = 1.0
"""Variance of the zero-mean offset before a stretch's first measurement, rad^2: unknown."""


def _filter(t_s, z_rad, var_rad2, segment, turn_rad, q, a, scale, outlier_span_rad, history=True):
    """Forward filter for every (q, a, c) at once: (prior mean, prior var, posterior mean, posterior
    var, inlier), each (n, m) for n measurements and m triples, and the log-likelihood (m,). Without
    ``history`` the five are not kept (one row each): the likelihood search over thousands of triples
    needs none of them."""
    n, m = t_s.size, q.size
    rows = n if history else 1
    x_pri, p_pri, x_post, p_post = (np.empty((rows, m)) for _ in range(4))
    inlier = np.ones((rows, m), dtype=bool)
    x, p, loglik = np.zeros(m), np.full(m, DIFFUSE_RAD2), np.zeros(m)
    # Far in the tail a density underflows to 0, a zero likelihood (log -inf) for that triple, as meant;
    # a caller's numpy error state (np.seterr(all="raise")) must not make that an exception.
    with np.errstate(under="ignore", divide="ignore"):
        for i in range(n):
            linked = i > 0 and segment[i] == segment[i - 1]
            if not linked:
                x, p = np.zeros(m), np.full(m, DIFFUSE_RAD2)  # a stretch's start: the offset is unknown
            else:
                p = p + q * (t_s[i] - t_s[i - 1]) + a * (turn_rad[i] - turn_rad[i - 1]) ** 2
            r = i if history else 0
            x_pri[r], p_pri[r], inlier[r] = x, p, True
            s = p + scale * var_rad2[i]
            nu = z_rad[i] - x
            density = np.exp(-0.5 * nu * nu / s) / np.sqrt(2.0 * np.pi * s)
            if outlier_span_rad is not None and linked:  # a stretch's first measurement initialises it
                spread = OUTLIER_SHARE / outlier_span_rad
                inlier[r] = (1.0 - OUTLIER_SHARE) * density >= spread
                loglik += np.log((1.0 - OUTLIER_SHARE) * density + spread)
            elif linked:
                loglik += np.log(density)
            k = np.where(inlier[r], p / s, 0.0)
            x, p = x + k * nu, (1.0 - k) * p
            x_post[r], p_post[r] = x, p
    return x_pri, p_pri, x_post, p_post, inlier, loglik


def _check(t_s, z_rad, var_rad2, segment, turn_rad):
    t = as_times("offset smoother", t_s, min_size=0, order="non-decreasing")
    z, r = (np.asarray(x, dtype=float) for x in (z_rad, var_rad2))
    seg = np.zeros(t.shape, dtype=int) if segment is None else np.asarray(segment)
    turn = np.zeros(t.shape) if turn_rad is None else np.asarray(turn_rad, dtype=float)
    if not (t.ndim == 1 and all(x.shape == t.shape for x in (z, r, seg, turn))):
        raise DataError(
            f"offset smoother: times {t.shape}, offsets {z.shape}, variances {r.shape}, segments "
            f"{seg.shape} and turned angles {turn.shape} must be 1-D of one length"
        )
    bad = np.flatnonzero(~(np.isfinite(z) & np.isfinite(r) & (r > 0) & np.isfinite(turn)))
    if bad.size:
        raise DataError(
            "offset smoother: an offset, variance or turned angle is not finite (or a variance not positive)",
            epoch=int(bad[0]),
        )
    if np.any(np.diff(seg) < 0):
        raise DataError("offset smoother: segments must not decrease")
    return t, z, r, seg, turn


def smooth_offsets(
    t_s,
    z_rad,
    var_rad2,
    q_rad2ps: float,
    segment=None,
    *,
    turn_rad=None,
    turn_walk: float = 0.0,
    variance_scale: float = 1.0,
    outlier_span_rad: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed random-walk offsets at the measurement times (module text).

    Parameters
    ----------
    t_s : (n,) measurement times, s, not decreasing.
    z_rad : (n,) measured offsets, rad, unwrapped (no 2 pi jumps between neighbours).
    var_rad2 : (n,) their variances, rad^2, positive.
    q_rad2ps : random-walk intensity, rad^2/s, >= 0.
    segment : (n,) int, not decreasing: the stretch (restarts before it) of each measurement.
    turn_rad : (n,) the relative trajectory's unwrapped yaw at the measurement times, rad (None: 0).
    turn_walk : a, the random walk's variance per squared angle turned, >= 0.
    variance_scale : c, multiplying every variance.
    outlier_span_rad : the span (rad) over which an outlier spreads; None: no outliers (Gaussian).

    Returns
    -------
    (n,) smoothed offsets, rad, and (n,) bool, False for a measurement left out as an outlier.
    """
    t, z, r, seg, turn = _check(t_s, z_rad, var_rad2, segment, turn_rad)
    if not (min(q_rad2ps, turn_walk) >= 0 and np.isfinite(q_rad2ps + turn_walk) and variance_scale > 0):
        raise DataError(
            f"offset smoother: need a random-walk intensity and turn term >= 0 and a variance scale > 0, "
            f"got {q_rad2ps!r}, {turn_walk!r} and {variance_scale!r}"
        )
    if t.size == 0:
        return np.zeros(0), np.zeros(0, dtype=bool)
    one = (np.array([float(v)]) for v in (q_rad2ps, turn_walk, variance_scale))
    x_pri, p_pri, x_post, p_post, inlier, _ = _filter(t, z, r, seg, turn, *one, outlier_span_rad)
    x = x_post[:, 0].copy()
    for i in range(t.size - 2, -1, -1):
        if seg[i + 1] == seg[i]:
            gain = p_post[i, 0] / p_pri[i + 1, 0]
            x[i] = x_post[i, 0] + gain * (x[i + 1] - x_pri[i + 1, 0])
    return x, inlier[:, 0]


def fit_noise(
    t_s,
    z_rad,
    var_rad2,
    segment=None,
    *,
    turn_rad=None,
    outlier_span_rad: float | None = None,
    walk_grid_rad2ps=WALK_GRID_RAD2PS,
    turn_walk_grid=TURN_WALK_GRID,
    variance_scale_grid=VARIANCE_SCALE_GRID,
) -> tuple[float, float, float]:
    """The (q, a, c) of the grids under which the measured offsets are most likely (the forward
    filter's innovations; arguments as :func:`smooth_offsets`). With fewer than three measurements that
    share a stretch with the one before them: the largest q (the paper's block means), a = 0, c = 1."""
    t, z, r, seg, turn = _check(t_s, z_rad, var_rad2, segment, turn_rad)
    grids = [
        np.asarray(g, dtype=float).ravel() for g in (walk_grid_rad2ps, turn_walk_grid, variance_scale_grid)
    ]
    if np.count_nonzero(np.diff(seg) == 0) < 3:
        return float(grids[0].max()), 0.0, 1.0
    q, a, c = (g.ravel() for g in np.meshgrid(*grids, indexing="ij"))
    best = int(np.argmax(_filter(t, z, r, seg, turn, q, a, c, outlier_span_rad, history=False)[5]))
    return float(q[best]), float(a[best]), float(c[best])
