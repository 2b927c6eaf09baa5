"""Whether the CAN log's units and signs are the data format's, judged against the Doppler references.

A yaw rate logged clockwise-positive, or in deg/s, and a wheel speed logged in km/h are the most common
faults of a converted log, and each passes every per-row check. They show against the Doppler fixes:

- *yaw rate*: each reference is paired with the last one at most ``max_pair_s`` later; over the pairs
  between which the integrated CAN yaw rate turns by at least ``min_turn_rad``, the median of
  ``wrap(phi_j - phi_i) / (H(t_j) - H(t_i))`` is 1 for a rate in rad/s counter-clockwise positive, -1
  for a negated one and ``pi / 180`` for one in deg/s (the gyro bias moves it by its share of the turn,
  a few per cent);
- *wheel speed*: the median of ``reference speed / wheel speed`` while moving is 1 within a tyre's scale
  error, and ``1 / 3.6`` for km/h.

On straights a deg/s log's bias alone turns the integral by radians, so its pairs scatter about 0;
a deg/s log is also told by its magnitude: 1 % of its samples above ``MAX_YAW_RATE_RADPS``.

A reflected fix can pass every acceptance test tens of degrees off, and in a canyon few fixes fall in
the turns, so a fault is called only where at least ``MIN_SAMPLES`` ratios were formed and two thirds
of them lie within 25 % of the faulty value. :func:`check_can_units` raises
:class:`~dr_fg.errors.DataError` for those three faults; anything else is left to the calibration, which
estimates the wheel scale and the gyro bias (and optionally its scale).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dr_fg.errors import DataError
from dr_fg.frames import wrap_angle
from dr_fg.staged.dead_reckoning import integrate_yaw_rate

_KMH = 1.0 / 3.6
_DEG = np.pi / 180.0
_MATCH = 0.25  # a ratio within 25 % of a faulty unit's is taken for it
_MAJORITY = 2.0 / 3.0
MIN_SAMPLES = 20
MAX_YAW_RATE_RADPS = 2.0  # 115 deg/s; a car parks at under 1


@dataclass(frozen=True)
class CanUnits:
    """The Doppler-to-CAN ratios of turn (over pairs of references) and of speed (over references), and
    their medians (NaN where there were none)."""

    yaw_ratios: np.ndarray
    speed_ratios: np.ndarray
    yaw_rate_p99_radps: float  # 99th percentile of |yaw rate| as logged

    @property
    def yaw_ratio(self) -> float:
        return float(np.median(self.yaw_ratios)) if self.yaw_ratios.size else float("nan")

    @property
    def speed_ratio(self) -> float:
        return float(np.median(self.speed_ratios)) if self.speed_ratios.size else float("nan")


def can_unit_ratios(
    can_t_s,
    wheel_speed_mps,
    yaw_rate_radps,
    ref_t_s,
    ref_speed_mps,
    ref_heading_rad,
    *,
    min_speed_mps: float = 2.0,
    max_pair_s: float = 4.0,
    min_turn_rad: float = 0.2,
) -> CanUnits:
    """The ratios of the module text.

    Parameters
    ----------
    can_t_s, wheel_speed_mps, yaw_rate_radps : (N,) the CAN log as written (s, and its own units).
    ref_t_s, ref_speed_mps, ref_heading_rad : (R,) reference times (s), speeds (m/s) and body headings
        (ENU yaw, rad), NaN where there is none.
    min_speed_mps, max_pair_s, min_turn_rad : which references and pairs count.
    """
    t = np.asarray(can_t_s, dtype=float)
    rt = np.asarray(ref_t_s, dtype=float)
    speed = np.asarray(ref_speed_mps, dtype=float)
    heading = np.asarray(ref_heading_rad, dtype=float)
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(speed) & (speed >= min_speed_mps) & (rt >= t[0]) & (rt <= t[-1])
    wheel = np.interp(rt[ok], t, np.asarray(wheel_speed_mps, dtype=float))
    moving = np.abs(wheel) > 0.1 * min_speed_mps
    speed_ratios = speed[ok][moving] / wheel[moving]
    ok &= np.isfinite(heading)
    rt, heading = rt[ok], heading[ok]
    rate = np.asarray(yaw_rate_radps, dtype=float)
    H = np.interp(rt, t, integrate_yaw_rate(t, rate))
    # each reference paired with the one max_pair_s later (or the last before that)
    j = np.searchsorted(rt, rt + max_pair_s, side="right") - 1
    i = np.flatnonzero(j > np.arange(rt.size))
    j = j[i]
    turned = H[j] - H[i]
    big = np.abs(turned) >= min_turn_rad
    return CanUnits(
        wrap_angle(heading[j[big]] - heading[i[big]]) / turned[big],
        speed_ratios,
        float(np.percentile(np.abs(rate), 99.0)),
    )


def check_can_units(units: CanUnits, source: str = "can.csv") -> None:
    """Raise DataError where the ratios show a negated or deg/s yaw rate or a km/h wheel speed (module
    text; a yaw rate in deg/s turns the integrated heading 57 times too far, so its ratio is ``pi /
    180``). With fewer than ``MIN_SAMPLES`` ratios nothing is judged."""

    def near(ratios: np.ndarray, target: float) -> bool:
        close = np.abs(ratios - target) <= _MATCH * abs(target)
        return ratios.size >= MIN_SAMPLES and close.mean() >= _MAJORITY

    yaw, n = units.yaw_ratio, units.yaw_ratios.size
    if near(units.yaw_ratios, -1.0):
        raise DataError(
            f"yaw_rate_radps turns the opposite way to the Doppler headings (median ratio {yaw:+.2f} over "
            f"{n} turning pairs): a left turn must be positive (counter-clockwise about body z, up)",
            source,
        )
    if near(units.yaw_ratios, _DEG) or near(units.yaw_ratios, -_DEG):
        raise DataError(
            f"yaw_rate_radps looks like deg/s: the Doppler headings turn {yaw:+.4f} rad per unit of its "
            f"integral over {n} turning pairs (rad/s gives 1)",
            source,
        )
    if units.yaw_rate_p99_radps > MAX_YAW_RATE_RADPS:
        raise DataError(
            f"yaw_rate_radps looks like deg/s: 1 % of its samples exceed {units.yaw_rate_p99_radps:.1f}, "
            f"and a car does not turn at more than {MAX_YAW_RATE_RADPS:g} rad/s",
            source,
        )
    if near(units.speed_ratios, _KMH):
        raise DataError(
            f"wheel_speed_mps looks like km/h: the Doppler speed is {units.speed_ratio:.3f} times it over "
            f"{units.speed_ratios.size} references (m/s gives about 1)",
            source,
        )
