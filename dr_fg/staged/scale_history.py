"""The wheel-scale fit's check of its own history, in O(n log n) over a drive.

At each accepted reference the online fit ``s = sum(w y) / sum(w^2)`` is taken over the samples so far
less those it puts more than ``max_dev`` off (``|y - s w| > max_dev``), iterated until the kept set
settles (:func:`online_scale`). Redone from scratch at every sample that costs O(n) per sample and
O(n^2) over a drive: the 28,905 references of a simulated 35-minute open-sky drive took 5.4 s (0.9 s
here).

Here a sample's test is an interval of the scale, ``|y - s w| <= max_dev`` for ``s`` in ``[lo, hi]``,
and the sums over the samples kept at a scale ``s`` are those over ``lo <= s`` less those over ``hi < s``.
Binary indexed trees over the samples ranked by ``lo`` and by ``hi`` give them in O(log n) as samples
are added, and also count the interval ends between two scales: none there means the kept set did not
change. The iteration is the same as a direct one's, sample for sample (the tests check it against one).
"""

from __future__ import annotations

from bisect import bisect_left, bisect_right

import numpy as np


class _Tree:
    """Binary indexed tree of sums of four quantities over ranked slots (plain floats: a numpy call per
    node would cost more than the sums)."""

    def __init__(self, n: int) -> None:
        self.sums = [[0.0, 0.0, 0.0, 0.0] for _ in range(n + 1)]
        self.n = n

    def add(self, slot: int, values: tuple[float, float, float, float]) -> None:
        i = slot + 1
        while i <= self.n:
            node = self.sums[i]
            for k in range(4):
                node[k] += values[k]
            i += i & -i

    def prefix(self, count: int) -> list[float]:
        """The four sums over the first ``count`` slots."""
        out = [0.0, 0.0, 0.0, 0.0]
        i = count
        while i > 0:
            node = self.sums[i]
            for q in range(4):
                out[q] += node[q]
            i -= i & -i
        return out

    def prefix_count(self, count: int) -> float:
        """The last quantity's sum alone (the samples' count) over the first ``count`` slots."""
        total, i = 0.0, count
        while i > 0:
            total += self.sums[i][3]
            i -= i & -i
        return total


class _Stabbing:
    """The samples added so far, with the sums (w^2, w y, y^2, count) over those whose scale interval
    holds a given scale."""

    def __init__(self, lo: np.ndarray, hi: np.ndarray) -> None:
        self.lo_sorted, self.hi_sorted = np.sort(lo).tolist(), np.sort(hi).tolist()
        self.lo_slot = np.argsort(np.argsort(lo, kind="stable"), kind="stable").tolist()
        self.hi_slot = np.argsort(np.argsort(hi, kind="stable"), kind="stable").tolist()
        self.by_lo, self.by_hi = _Tree(lo.size), _Tree(hi.size)

    def add(self, i: int, values: tuple[float, float, float, float]) -> None:
        self.by_lo.add(self.lo_slot[i], values)
        self.by_hi.add(self.hi_slot[i], values)

    def sums_at(self, s: float) -> list[float]:
        """(w^2, w y, y^2, count) over the added samples with ``lo <= s <= hi``."""
        below_lo = self.by_lo.prefix(bisect_right(self.lo_sorted, s))  # lo <= s
        below_hi = self.by_hi.prefix(bisect_left(self.hi_sorted, s))  # hi < s
        return [a - b for a, b in zip(below_lo, below_hi, strict=True)]

    def same_set(self, a: float, b: float) -> bool:
        """True if no added sample's interval end lies between the scales ``a`` and ``b``: the samples
        kept at either are then the same (a sample whose whole interval lies between is kept at neither,
        but counts here; the caller then iterates once more and finds the same fit)."""
        if a == b:
            return True
        a, b = min(a, b), max(a, b)
        lo_sorted, hi_sorted = self.lo_sorted, self.hi_sorted
        by_lo, by_hi = self.by_lo, self.by_hi
        n_lo = by_lo.prefix_count(bisect_right(lo_sorted, b)) - by_lo.prefix_count(bisect_right(lo_sorted, a))
        n_hi = by_hi.prefix_count(bisect_left(hi_sorted, b)) - by_hi.prefix_count(bisect_left(hi_sorted, a))
        return n_lo == 0.0 and n_hi == 0.0


def _fit(sums) -> float:
    """The scale ``sum(w y) / sum(w^2)`` of the sums (NaN where every wheel speed is 0)."""
    return sums[1] / sums[0] if sums[0] > 0.0 else float("nan")


def scale_intervals(w: np.ndarray, y: np.ndarray, max_dev: float) -> tuple[np.ndarray, np.ndarray]:
    """Per sample, the scales ``[lo, hi]`` with ``|y - s w| <= max_dev`` (all scales, or none as
    ``[inf, inf]``, where ``w`` is 0)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        a, b = (y - max_dev) / w, (y + max_dev) / w
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    zero = w == 0.0
    always = zero & (np.abs(y) <= max_dev)
    lo[zero], hi[zero] = np.inf, np.inf
    lo[always], hi[always] = -np.inf, np.inf
    return lo, hi


def online_scale(w: np.ndarray, y: np.ndarray, min_samples: int, max_dev: float):
    """The fit of the module text after each sample of ``w``, ``y`` (n,), in order.

    Returns (scale, sigma, n_used, kept): (n,) each, ``sigma`` NaN while fewer than two samples are
    kept, and ``kept`` (n,) bool the samples the last fit keeps.
    """
    w, y = np.asarray(w, dtype=float), np.asarray(y, dtype=float)
    n = w.size
    lo, hi = scale_intervals(w, y, max_dev)
    stab = _Stabbing(lo, hi)
    total = [0.0, 0.0, 0.0, 0.0]
    scale, sigma, n_used = np.full(n, np.nan), np.full(n, np.nan), np.zeros(n, dtype=int)
    key = None
    for m in range(n):
        wm, ym = float(w[m]), float(y[m])
        row = (wm * wm, wm * ym, ym * ym, 1.0)
        stab.add(m, row)
        total = [t + r for t, r in zip(total, row, strict=True)]
        # the kept set: every sample so far (key None), or those kept at the scale ``key``
        key, sums = None, total
        s = _fit(sums)
        if m + 1 >= min_samples:
            for _ in range(m + 1):
                if np.isnan(s):  # only zero wheel speeds so far: no scale, and no sample is off it
                    break
                new = stab.sums_at(s)
                same = new[3] == m + 1 if key is None else stab.same_set(s, key)
                if same or new[3] == 0.0:
                    break
                key, sums = s, new
                s = _fit(sums)
        count = int(round(sums[3]))
        scale[m], n_used[m] = s, count
        if count > 1 and sums[0] > 0.0:
            ssr = sums[2] - 2.0 * s * sums[1] + s * s * sums[0]
            sigma[m] = np.sqrt(max(ssr, 0.0) / (count - 1) / sums[0])
    kept = np.ones(n, dtype=bool) if key is None else (lo <= key) & (key <= hi)
    return scale, sigma, n_used, kept
