"""The wheel-speed scale refined by the TC heading's own windows (beyond the paper; off by default).

The paper's scale (3.3, :mod:`dr_fg.staged.calibration`) fits the wheel speed to the conventional Doppler
speed, and only epochs with a conventional fix that passes its tests give a reference: on simulated
Shinjuku seeds 0-19, 2 to 28 distinct seconds of a 500 m drive. Those few references leave the scale
0.10 % off on average and up to 0.29 %, on some drives most of the staged methods' along-track error
per 100 m (``scripts/wheel_scale_budget.py``). Every TC window solves
for the remaining scale error ``eps`` of the speed it was given (:mod:`dr_fg.staged.tc_heading`), from
the raw pseudorange rates of every satellite over seconds, and the windows are accepted on many more
epochs. Each accepted window at time ``t_j`` thus measures the scale ``s_j = scale(t_j) * (1 + eps_j)``.
The refined scale at time ``t`` is the median of the ``s_j`` of the windows accepted up to ``t`` (causal,
like the paper's growing history; the median because a reflected signal can pull a window's ``eps``
far off), in force once ``min_windows`` windows are in it; before that the paper's scale holds.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np

from dr_fg.errors import DataError
from dr_fg.staged.screening import as_series


@dataclass(frozen=True)
class TcScale:
    """The refined scale at the requested times and what it rests on.

    ``wheel_scale`` (N,): ``true speed = wheel_scale * wheel speed``; ``n_windows`` the accepted windows
    used; ``t_in_force_s`` the time of the ``min_windows``-th (NaN when there were fewer, and then
    ``wheel_scale`` is the paper's throughout); ``final`` the median over all of them (NaN likewise).
    """

    wheel_scale: np.ndarray
    n_windows: int
    t_in_force_s: float
    final: float


def running_median(x: np.ndarray) -> np.ndarray:
    """(n,) the median of ``x[: i + 1]`` for every ``i`` (two heaps: O(n log n))."""
    low: list[float] = []  # max-heap of the lower half, negated
    high: list[float] = []  # min-heap of the upper half
    out = np.empty(x.size)
    for i, value in enumerate(np.asarray(x, dtype=float)):
        if low and value > -low[0]:
            heapq.heappush(high, value)
        else:
            heapq.heappush(low, -value)
        if len(low) > len(high) + 1:
            heapq.heappush(high, -heapq.heappop(low))
        elif len(high) > len(low):
            heapq.heappush(low, -heapq.heappop(high))
        out[i] = -low[0] if len(low) > len(high) else 0.5 * (high[0] - low[0])
    return out


def refine_wheel_scale(t_s, wheel_scale, tc_t_s, speed_scale_error, accepted, *, min_windows: int) -> TcScale:
    """The wheel scale refined by the accepted TC windows' scale errors.

    Parameters
    ----------
    t_s : (N,) increasing times of the scale series (the CAN times), s.
    wheel_scale : (N,) the scale the TC heading's speed was computed with (``true = scale * wheel``).
    tc_t_s : (E,) increasing TC epoch times, s, on the same clock.
    speed_scale_error : (E,) each window's ``eps`` (NaN where the window was not solved).
    accepted : (E,) bool, the TC heading was accepted.
    min_windows : accepted windows needed before the refined scale comes into force (>= 1).

    Returns
    -------
    TcScale; DataError for inputs of the wrong shape, times that do not increase, or an accepted
    window without a finite ``eps``.
    """
    t, scale = as_series("wheel scale", t_s, wheel_scale)
    tc_t, eps = as_series("TC speed-scale error", tc_t_s, speed_scale_error)
    acc = np.asarray(accepted)
    if acc.shape != tc_t.shape or acc.dtype != bool:
        raise DataError(f"TC acceptance: need bools of shape {tc_t.shape}, got {acc.dtype} {acc.shape}")
    if min_windows < 1:
        raise DataError(f"min_windows must be at least 1, got {min_windows}")
    bad = np.flatnonzero(acc & ~np.isfinite(eps))
    if bad.size:
        raise DataError("an accepted TC window has no finite speed-scale error", epoch=int(bad[0]))
    tj = tc_t[acc]
    sj = np.interp(tj, t, scale) * (1.0 + eps[acc])
    if sj.size < min_windows:
        return TcScale(scale.copy(), int(sj.size), float("nan"), float("nan"))
    med = running_median(sj)
    i = np.searchsorted(tj, t, side="right") - 1  # the latest accepted window at or before each time
    refined = np.where(i >= min_windows - 1, med[np.clip(i, 0, None)], scale)
    return TcScale(refined, int(sj.size), float(tj[min_windows - 1]), float(med[-1]))
