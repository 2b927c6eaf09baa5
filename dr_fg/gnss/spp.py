"""Single-point positioning from GPS L1 C/A pseudoranges, iterated least squares over all epochs at once.

Model: ``P_i = |r_sat_i - r_rx| + c dtr - c dts_i``, with the satellite clock correction (relativistic
term and TGD included), satellite states at the transmit time implied by the pseudorange, and the
Earth-rotation correction for the signal travel time. No ionosphere or troposphere model: expect errors
of several metres to a few tens of metres.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from dr_fg.constants import C_MPS
from dr_fg.errors import DataError
from dr_fg.gnss.ephemeris import rotate_to_reception, transmit_states
from dr_fg.gnss.geometry import elevation_azimuth
from dr_fg.io.containers import Ephemerides, GnssObservations

_N_UNKNOWNS = 4
_MASK_AFTER_STEP_M = 1_000.0  # the elevation mask applies once an epoch's position is this settled
_CONVERGED_STEP_M = 1e-3
_MAX_CONDITION = 1e10
_FIRST_FIX_BLOCK = 256  # epochs solved at a time while looking for the first fix


def single_point_positions(
    obs: GnssObservations,
    eph: Ephemerides,
    *,
    elevation_mask_deg: float = 10.0,
    max_iterations: int = 12,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Receiver position and clock bias per epoch.

    Parameters
    ----------
    obs, eph
        Observations (E epochs) and broadcast ephemerides.
    elevation_mask_deg
        Satellites below this elevation are left out once the position has settled to within 1 km.
    max_iterations
        Gauss-Newton iterations, starting from the Earth's centre.

    Returns
    -------
    (pos_ecef_m (E, 3), clock_bias_m (E,) = c dtr, valid (E,)): NaN and False on epochs with fewer than
    4 usable satellites, a singular geometry, or no convergence.
    """
    n_ep = obs.n_epochs
    sat_tx, _ = transmit_states(obs, eph)
    usable = sat_tx.valid & np.isfinite(obs.pseudorange_m)
    pos = np.zeros((n_ep, 3))
    bias = np.zeros(n_ep)
    step = np.full(n_ep, np.inf)
    ok = np.zeros(n_ep, dtype=bool)
    mask_rad = np.radians(elevation_mask_deg)
    eye = np.eye(_N_UNKNOWNS)
    for _ in range(max_iterations):
        sat = rotate_to_reception(sat_tx, pos[:, None, :])
        d = sat.pos_ecef_m - pos[:, None, :]
        rho = np.linalg.norm(d, axis=-1)
        used = usable & sat.valid
        settled = step < _MASK_AFTER_STEP_M
        if settled.any():
            with np.errstate(invalid="ignore"):
                el, _ = elevation_azimuth(pos[:, None, :], sat.pos_ecef_m)
            used &= ~settled[:, None] | (el >= mask_rad)
        H = np.concatenate([-d / rho[..., None], np.ones(rho.shape + (1,))], axis=-1)
        r = obs.pseudorange_m - (rho + bias[:, None] - C_MPS * sat.clock_bias_s)
        H = np.where(used[..., None], H, 0.0)
        r = np.where(used, r, 0.0)
        N = np.einsum("esi,esj->eij", H, H)
        ok = used.sum(axis=1) >= _N_UNKNOWNS
        N = np.where(ok[:, None, None], N, eye)
        cond = np.linalg.cond(N)
        ok &= np.isfinite(cond) & (cond < _MAX_CONDITION)
        rhs = np.einsum("esi,es->ei", H, r)[..., None]
        dx = np.linalg.solve(np.where(ok[:, None, None], N, eye), rhs)[..., 0]
        dx[~ok] = 0.0
        pos += dx[:, :3]
        bias += dx[:, 3]
        step = np.where(ok, np.linalg.norm(dx[:, :3], axis=1), np.inf)
        if np.all(step[ok] < _CONVERGED_STEP_M):
            break
    valid = ok & (step < _CONVERGED_STEP_M)
    pos[~valid] = np.nan
    bias[~valid] = np.nan
    return pos, bias, valid


def first_fix(obs: GnssObservations, eph: Ephemerides) -> np.ndarray:
    """The single-point position (3,) ECEF, m, of the first epoch that has one.

    Raises
    ------
    DataError
        No epoch has at least 4 satellites with a pseudorange and a healthy ephemeris.
    """
    for start in range(0, obs.n_epochs, _FIRST_FIX_BLOCK):
        block = slice(start, start + _FIRST_FIX_BLOCK)
        part = dataclasses.replace(
            obs,
            t_gps_s=obs.t_gps_s[block],
            pseudorange_m=obs.pseudorange_m[block],
            doppler_hz=obs.doppler_hz[block],
            cn0_dbhz=obs.cn0_dbhz[block],
        )
        pos, _, valid = single_point_positions(part, eph)
        good = np.flatnonzero(valid)
        if good.size:
            return pos[good[0]]
    raise DataError(
        "no epoch has a position fix (>= 4 GPS satellites with pseudorange and ephemeris)", obs.source
    )
