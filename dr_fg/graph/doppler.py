"""Which pseudorange rates the joint graph uses, their noise, and the clock-free part of the model.

A measurement is used where its pseudorange rate, line of sight, elevation and C/N0 are finite, above
the elevation mask and the C/N0 threshold. Its standard deviation, in m/s, is
``sqrt(floor^2 + coeff 10^(-cn0/10) + (sigma_speed cos el)^2)``: receiver noise that grows as C/N0 falls,
plus the wheel-speed error seen along the horizontal line of sight.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dr_fg.gnss.velocity import cn0_variance
from dr_fg.graph.config import DopplerConfig
from dr_fg.products import GnssProducts


@dataclass(frozen=True)
class DopplerRows:
    """Per epoch x satellite (E, S): ``usable`` measurements and their ``sigma_mps``; ``y_mps`` is
    ``prr - u . v_sat + c dts_dot`` (= ``-u . v_rx + c dtr_dot`` by the model; 0 where not usable).
    ``n_excluded`` counts measured pseudorange rates left out by the mask, the C/N0 threshold or missing
    satellite geometry."""

    usable: np.ndarray
    sigma_mps: np.ndarray
    y_mps: np.ndarray
    n_excluded: int


def doppler_rows(gnss: GnssProducts, config: DopplerConfig) -> DopplerRows:
    """Select the usable pseudorange rates of every epoch and give their noise (see module text)."""
    prr, el, cn0 = gnss.prr_mps, gnss.el_rad, gnss.obs.cn0_dbhz
    with np.errstate(invalid="ignore"):
        usable = (
            np.isfinite(prr)
            & np.isfinite(gnss.los_ecef).all(-1)
            & np.isfinite(gnss.sat.vel_ecef_mps).all(-1)
            & np.isfinite(gnss.sat_clock_drift_mps)
            & np.isfinite(el)
            & np.isfinite(cn0)
            & (el >= np.radians(config.elevation_mask_deg))
            & (cn0 >= config.min_cn0_dbhz)
        )
    var = (
        cn0_variance(np.nan_to_num(cn0), config.sigma_floor_mps, config.cn0_coeff_m2hz_ps2)
        + (config.sigma_speed_mps * np.cos(np.nan_to_num(el))) ** 2
    )
    y = np.where(usable, prr - gnss.los_dot_sat_vel_mps + gnss.sat_clock_drift_mps, 0.0)
    n_excluded = int(np.count_nonzero(np.isfinite(prr) & ~usable))
    return DopplerRows(usable=usable, sigma_mps=np.sqrt(var), y_mps=y, n_excluded=n_excluded)
