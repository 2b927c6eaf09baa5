"""Acceptance of conventional Doppler velocity fixes as absolute headings and calibration references.

A single-epoch fix (four unknowns: velocity and clock drift) is only as good as its satellites. In a
street canyon most fixes use exactly four, so the consistency test cannot run, and a reflected (NLOS)
signal passes straight into the velocity: speed errors of metres per second and heading errors of tens
of degrees. A fix is therefore accepted only when it can be checked and is plausible for a car:

- *speed*: its horizontal speed reaches ``min_speed_mps`` (below it the direction is noise);
- *redundancy*: it used at least ``4 + min_redundancy`` satellites, so it passed the chi-square test
  with at least ``min_redundancy`` degrees of freedom;
- *vertical speed*: ``|v_up| <= vertical_speed_tolerance_mps + max_road_grade * horizontal speed``. A car
  follows the road; a faulty satellite tilts the solved velocity out of the road plane, and this test
  acts as one more (pseudo-)measurement that a fix without redundancy lacks;
- *heading sigma*: the 1-sigma of the heading from the fix's covariance (its geometry) is at most
  ``max_heading_sigma_deg``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydantic import Field

from dr_fg.gnss.velocity import DopplerVelocity
from dr_fg.staged.config import StagedConfig
from dr_fg.staged.correction import HeadingFixes

_N_UNKNOWNS = 4


class ConventionalHeadingConfig(StagedConfig):
    """Acceptance thresholds of a conventional Doppler fix (see the module text)."""

    min_speed_mps: float = Field(2.0, ge=0.0)
    min_redundancy: int = Field(1, ge=0)
    vertical_speed_tolerance_mps: float = Field(0.2, gt=0.0)
    max_road_grade: float = Field(0.02, ge=0.0)
    max_heading_sigma_deg: float = Field(1.0, gt=0.0)


@dataclass(frozen=True)
class FixQuality:
    """Per-epoch figures of a conventional fix that its acceptance looks at (all (E,)).

    ``horizontal_speed_mps`` and ``vertical_speed_mps`` (up positive) in the local ENU frame,
    ``heading_sigma_rad`` the 1-sigma of the heading from the fix covariance, ``n_used`` its satellites.
    """

    horizontal_speed_mps: np.ndarray
    vertical_speed_mps: np.ndarray
    heading_sigma_rad: np.ndarray
    n_used: np.ndarray


def fix_quality(v_enu_mps, cov_ecef, R_ecef_enu, n_used) -> FixQuality:
    """Quality figures of conventional Doppler fixes.

    Parameters
    ----------
    v_enu_mps : (E, 3) velocity in the local ENU frame, m/s (NaN where there is no fix).
    cov_ecef : (E, 4, 4) covariance of ``[v_ecef (3), c dtr_dot]``, (m/s)^2.
    R_ecef_enu : (3, 3) rotation of the ENU frame into ECEF (columns east, north, up).
    n_used : (E,) satellites in each fix.

    Returns
    -------
    FixQuality
    """
    v = np.asarray(v_enu_mps, dtype=float)
    R = np.asarray(R_ecef_enu, dtype=float)
    cov_en = np.einsum("ai,eab,bj->eij", R[:, :2], np.asarray(cov_ecef, dtype=float)[:, :3, :3], R[:, :2])
    vh2 = v[:, 0] ** 2 + v[:, 1] ** 2
    with np.errstate(invalid="ignore", divide="ignore"):
        # d heading / d (v_e, v_n) = (-v_n, v_e) / |v_h|^2
        J = np.stack([-v[:, 1], v[:, 0]], axis=1) / vh2[:, None]
        sigma = np.sqrt(np.einsum("ei,eij,ej->e", J, cov_en, J))
    return FixQuality(np.sqrt(vh2), v[:, 2], sigma, np.asarray(n_used, dtype=int))


def _failures(speed_mps, valid, cfg: ConventionalHeadingConfig, quality: FixQuality | None):
    """Per test name, (E,) bool where the fix fails it (the tests of the module text, in order)."""
    speed = np.asarray(speed_mps, dtype=float)
    with np.errstate(invalid="ignore"):
        out = {
            "invalid": ~np.asarray(valid, dtype=bool) | ~np.isfinite(speed),
            "low_speed": ~(speed >= cfg.min_speed_mps),
        }
        if quality is not None:
            q = quality
            out["redundancy"] = q.n_used < _N_UNKNOWNS + cfg.min_redundancy
            out["vertical_speed"] = ~(
                np.abs(q.vertical_speed_mps)
                <= cfg.vertical_speed_tolerance_mps + cfg.max_road_grade * q.horizontal_speed_mps
            )
            out["heading_sigma"] = ~(q.heading_sigma_rad <= np.radians(cfg.max_heading_sigma_deg))
    return out


def conventional_fixes(
    t_gps_s,
    heading_rad,
    speed_mps,
    valid,
    *,
    config: ConventionalHeadingConfig | None = None,
    quality: FixQuality | None = None,
) -> HeadingFixes:
    """Absolute headings from conventional Doppler velocity fixes (>= 4 satellites: ``valid``).

    Parameters
    ----------
    t_gps_s, heading_rad, speed_mps, valid : (E,) epoch times (GPS s), ENU heading (rad), speed (m/s)
        and whether a fix exists.
    config : acceptance thresholds.
    quality : the fixes' :class:`FixQuality`; without it only the speed test applies (for fixes whose
        redundancy, vertical speed and covariance are unknown).

    Returns
    -------
    HeadingFixes, accepted where every test of the module text passes, with the heading sigmas of
    ``quality`` (equal weights without it).
    """
    fails = _failures(speed_mps, valid, config or ConventionalHeadingConfig(), quality)
    ok = ~np.logical_or.reduce(list(fails.values()))
    sigma = None if quality is None else quality.heading_sigma_rad
    return HeadingFixes(np.asarray(t_gps_s, dtype=float), np.asarray(heading_rad, dtype=float), ok, sigma)


def rejection_counts(
    speed_mps, valid, *, config: ConventionalHeadingConfig | None = None, quality: FixQuality | None = None
) -> dict[str, int]:
    """Epochs rejected per test, each counted under the first test it fails (same inputs as
    :func:`conventional_fixes`)."""
    fails = _failures(speed_mps, valid, config or ConventionalHeadingConfig(), quality)
    earlier = np.zeros(np.shape(speed_mps), dtype=bool)
    counts = {}
    for name, bad in fails.items():
        counts[name] = int(np.count_nonzero(bad & ~earlier))
        earlier |= bad
    return counts


def velocity_quality(velocity: DopplerVelocity, R_ecef_enu) -> FixQuality:
    """:func:`fix_quality` of a :class:`~dr_fg.gnss.velocity.DopplerVelocity`."""
    return fix_quality(velocity.v_enu_mps, velocity.cov, R_ecef_enu, velocity.n_used)
