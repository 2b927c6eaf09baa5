"""Conventional GPS Doppler velocity (one weighted least-squares fix per epoch) with RAIM-style
fault exclusion.

Measurement of satellite i: the pseudorange rate ``prr_i = -lambda D_i``. Model (ECEF, satellite states
in the frame at reception)::

    prr_i = u_i . (v_sat_i - v_rx) + c dtr_dot - c dts_dot_i

with ``u_i`` the unit line of sight receiver -> satellite. With the satellite states rotated into the
frame at reception, the Earth-rotation effect on the range rate is inside ``u . v_sat``; the model
neglects only the ``(1 - range rate / c)`` scaling of the satellite velocity (below 3 mm/s). Unknowns
per epoch: ``v_rx`` (3) and ``c dtr_dot`` (1, m/s). All epochs are solved together as a batch of 4x4
normal equations; fault exclusion proceeds in rounds, each round treating every epoch that still fails
its test.

Weights: ``sigma_i^2 = sigma_floor^2 + cn0_coeff * 10^(-cn0_i / 10)`` ((m/s)^2, C/N0 in dB-Hz), the usual
form in which tracking noise variance is inversely proportional to the linear C/N0 (Hz) on top of a
floor for the remaining (model, multipath) errors. With ``weighting="equal"`` every sigma is the floor.

Exclusion: the weighted sum of squared residuals is chi-square with n - 4 degrees of freedom when the
sigmas are right; while it exceeds the ``1 - false_alarm_probability`` quantile and at least 5
satellites remain, the satellite with the largest standardised residual ``|r_i| / sqrt(var r_i)`` is
excluded and the epoch re-solved.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.stats import chi2

from dr_fg.constants import C_MPS, GPS_L1_WAVELENGTH_M
from dr_fg.errors import ConfigError
from dr_fg.gnss.ephemeris import SatStates
from dr_fg.gnss.geometry import R_enu_ecef, apply_rotation, elevation_azimuth_of_los, line_of_sight
from dr_fg.io.containers import GnssObservations

_N_UNKNOWNS = 4


@dataclass(frozen=True)
class DopplerVelocityConfig:
    """Settings of :func:`doppler_velocity` (defaults suit a geodetic or automotive L1 receiver).

    Attributes
    ----------
    elevation_mask_deg : satellites below this elevation are not used, degrees.
    sigma_floor_mps : floor of the range-rate sigma, m/s.
    cn0_coeff_m2hz_ps2 : C/N0 term of the variance, (m/s)^2 Hz: sigma^2 = floor^2 + coeff * 10^(-cn0/10).
    weighting : ``"cn0"`` (the model above) or ``"equal"`` (every sigma is the floor; C/N0 not needed).
    false_alarm_probability : of the chi-square consistency test, per epoch and round.
    max_condition : 1-norm condition number of the normal matrix above which the geometry counts as
        singular.
    """

    elevation_mask_deg: float = 10.0
    sigma_floor_mps: float = 0.02
    cn0_coeff_m2hz_ps2: float = 10.0
    weighting: str = "cn0"
    false_alarm_probability: float = 1e-3
    max_condition: float = 1e10

    def __post_init__(self) -> None:
        if not -90.0 <= self.elevation_mask_deg < 90.0:
            raise ConfigError(f"elevation_mask_deg must lie in [-90, 90), got {self.elevation_mask_deg}")
        if not self.sigma_floor_mps > 0.0:
            raise ConfigError(f"sigma_floor_mps must be > 0, got {self.sigma_floor_mps}")
        if not self.cn0_coeff_m2hz_ps2 >= 0.0:
            raise ConfigError(f"cn0_coeff_m2hz_ps2 must be >= 0, got {self.cn0_coeff_m2hz_ps2}")
        if self.weighting not in ("cn0", "equal"):
            raise ConfigError(f"weighting must be 'cn0' or 'equal', got {self.weighting!r}")
        if not 0.0 < self.false_alarm_probability < 1.0:
            raise ConfigError(
                f"false_alarm_probability must lie in (0, 1), got {self.false_alarm_probability}"
            )
        if not self.max_condition > 1.0:
            raise ConfigError(f"max_condition must be > 1, got {self.max_condition}")


@dataclass(frozen=True)
class DopplerVelocity:
    """Per-epoch Doppler velocity fixes (E epochs, S satellite columns).

    Attributes
    ----------
    t_gps_s : (E,) epoch times, GPS seconds.
    v_ecef_mps : (E, 3) receiver velocity, ECEF, m/s (NaN where not valid).
    clock_drift_mps : (E,) receiver clock drift ``c dtr_dot``, m/s.
    cov : (E, 4, 4) covariance of ``[v_ecef (3), c dtr_dot]`` from the a-priori sigmas, (m/s)^2.
    v_enu_mps : (E, 3) velocity in the local east-north-up frame at the receiver, m/s.
    speed_mps : (E,) norm of the 3-D velocity, m/s.
    heading_rad : (E,) direction of the horizontal velocity from east, counter-clockwise, rad.
    n_used : (E,) satellites in the final fix.
    n_excluded : (E,) satellites excluded by the consistency test.
    n_below_mask : (E,) satellites with Doppler below the elevation mask (not used, not excluded).
    n_unusable : (E,) satellites with Doppler but no valid satellite state (pseudorange or ephemeris
        missing) or, with C/N0 weighting, no C/N0 (not used, not excluded).
    used : (E, S) the satellites of the final fix (on an invalid epoch: those that were available).
    excluded : (E, S) the satellites the consistency test excluded.
    residual_mps : (E, S) measured minus modelled pseudorange rate of the used satellites, m/s.
    valid : (E,) a fix exists: at least 4 used satellites and a well-conditioned geometry.
    """

    t_gps_s: np.ndarray
    v_ecef_mps: np.ndarray
    clock_drift_mps: np.ndarray
    cov: np.ndarray
    v_enu_mps: np.ndarray
    speed_mps: np.ndarray
    heading_rad: np.ndarray
    n_used: np.ndarray
    n_excluded: np.ndarray
    n_below_mask: np.ndarray
    n_unusable: np.ndarray
    used: np.ndarray
    excluded: np.ndarray
    residual_mps: np.ndarray
    valid: np.ndarray


def range_rate_mps(
    rx_pos_ecef_m: np.ndarray, v_rx_ecef_mps: np.ndarray, clock_drift_mps: np.ndarray, sat: SatStates
) -> np.ndarray:
    """Modelled pseudorange rate ``u . (v_sat - v_rx) + c dtr_dot - c dts_dot``, m/s.

    Parameters
    ----------
    rx_pos_ecef_m, v_rx_ecef_mps
        (..., 3) receiver position (m) and velocity (m/s), ECEF, broadcast against ``sat``.
    clock_drift_mps
        (...) receiver clock drift ``c dtr_dot``, m/s.
    sat
        Satellite states in the ECEF frame at reception.

    Notes
    -----
    ``gtsam.DopplerFactor`` given the same satellite states, receiver position and velocity, clock
    biases ``b_prev = 0``, ``b_curr = clock_drift_mps / c * dt`` (seconds) and the satellite clock drift
    (s/s), has the error ``range_rate_mps(...) - prr_measured - (omega_e / c) (v_sat,y x_rx + y_sat v_rx,x
    - v_sat,x y_rx - x_sat v_rx,y)``: its last term is the Earth-rotation range rate for satellite states
    that were *not* rotated to the reception frame.
    """
    u = line_of_sight(rx_pos_ecef_m, sat.pos_ecef_m)
    rel_v = sat.vel_ecef_mps - np.asarray(v_rx_ecef_mps)
    return np.sum(u * rel_v, axis=-1) + np.asarray(clock_drift_mps) - C_MPS * sat.clock_drift


def cn0_variance(cn0_dbhz, sigma_floor, cn0_coeff):
    """The measurement variance of the module text, ``sigma_floor^2 + cn0_coeff * 10^(-C/N0 / 10)``,
    for C/N0 in dB-Hz: in (m/s)^2 for range rates (coefficient in (m/s)^2 Hz), m^2 for ranges (m^2 Hz).
    The one C/N0 weighting of the Doppler models and of the pseudorange shift."""
    return sigma_floor**2 + cn0_coeff * 10.0 ** (-np.asarray(cn0_dbhz) / 10.0)


def _variances(cn0_dbhz: np.ndarray, config: DopplerVelocityConfig) -> np.ndarray:
    if config.weighting == "equal":
        return np.full(cn0_dbhz.shape, config.sigma_floor_mps**2)
    return cn0_variance(cn0_dbhz, config.sigma_floor_mps, config.cn0_coeff_m2hz_ps2)


@lru_cache(maxsize=64)
def _chi2_thresholds(false_alarm_probability: float, max_dof: int) -> np.ndarray:
    """Upper quantiles of chi-square for 0..max_dof degrees of freedom (index 0 is unused: +inf)."""
    return np.concatenate([[np.inf], chi2.isf(false_alarm_probability, np.arange(1, max_dof + 1))])


def _solve(H: np.ndarray, y: np.ndarray, var: np.ndarray, used: np.ndarray, max_condition: float):
    """Batched WLS. Returns (x (m,4), P (m,4,4), residual (m,S), ok (m,)).

    Geometry is rejected when the 1-norm condition number of the normal matrix exceeds
    ``max_condition`` (or it is exactly singular)."""
    w = np.where(used, 1.0 / np.where(used, var, 1.0), 0.0)
    Hu = np.where(used[..., None], H, 0.0)
    yu = np.where(used, y, 0.0)
    Hw = Hu * w[..., None]
    HwT = np.swapaxes(Hw, 1, 2)
    N = HwT @ Hu
    b = (HwT @ yu[..., None])[..., 0]
    ok = used.sum(axis=1) >= _N_UNKNOWNS
    eye = np.eye(_N_UNKNOWNS)
    N = np.where(ok[:, None, None], N, eye)
    det = np.linalg.det(N)
    ok &= np.isfinite(det) & (det > 0.0)
    N = np.where(ok[:, None, None], N, eye)
    P = np.linalg.inv(N)
    cond = np.abs(N).sum(axis=1).max(axis=1) * np.abs(P).sum(axis=1).max(axis=1)
    ok &= cond < max_condition
    x = (P @ b[..., None])[..., 0]
    r = np.where(used, yu - (Hu @ x[..., None])[..., 0], 0.0)
    return x, P, r, ok


def doppler_velocity(
    obs: GnssObservations,
    sat: SatStates,
    rx_pos_ecef_m: np.ndarray,
    *,
    config: DopplerVelocityConfig | None = None,
) -> DopplerVelocity:
    """Receiver velocity and clock drift per epoch from GPS L1 Doppler.

    Parameters
    ----------
    obs
        Observations (E epochs, S satellites); Doppler in Hz, C/N0 in dB-Hz.
    sat
        (E, S) satellite states in the ECEF frame at reception
        (:func:`~dr_fg.gnss.ephemeris.satellite_states_at_reception`).
    rx_pos_ecef_m
        (E, 3) or (3,) receiver position, m, ECEF (for the line of sight and the elevation).
    config
        Mask, weights and test settings; defaults when None.

    Returns
    -------
    DopplerVelocity
        NaN solution and ``valid`` False on epochs with fewer than 4 usable satellites or a singular
        geometry; never raises for such epochs.
    """
    config = config or DopplerVelocityConfig()
    n_ep = obs.n_epochs
    rx = np.asarray(rx_pos_ecef_m, dtype=np.float64)
    rx = np.broadcast_to(rx, (n_ep, 3)) if rx.ndim == 1 else rx
    rx_b = rx[:, None, :]

    prr = -GPS_L1_WAVELENGTH_M * obs.doppler_hz
    R_enu = R_enu_ecef(rx)
    with np.errstate(invalid="ignore"):
        u = line_of_sight(rx_b, sat.pos_ecef_m)
        el, _ = elevation_azimuth_of_los(R_enu[:, None], u)
    # y = prr - u.v_sat + c dts_dot = -u.v_rx + c dtr_dot
    y = prr - np.sum(u * sat.vel_ecef_mps, axis=-1) + C_MPS * sat.clock_drift
    H = np.concatenate([-u, np.ones(u.shape[:-1] + (1,))], axis=-1)
    var = _variances(obs.cn0_dbhz, config)

    has_doppler = np.isfinite(obs.doppler_hz)
    available = has_doppler & sat.valid & np.isfinite(y) & np.isfinite(var) & np.isfinite(rx).all(-1)[:, None]
    above = el >= np.radians(config.elevation_mask_deg)
    used = available & above
    n_below = (available & ~above).sum(axis=1)
    n_unusable = (has_doppler & ~available).sum(axis=1)

    x = np.full((n_ep, _N_UNKNOWNS), np.nan)
    P = np.full((n_ep, _N_UNKNOWNS, _N_UNKNOWNS), np.nan)
    r = np.zeros(used.shape)
    ok = np.zeros(n_ep, dtype=bool)
    excluded = np.zeros_like(used)
    thresholds = _chi2_thresholds(config.false_alarm_probability, max(obs.prn.size, 1))
    todo = np.arange(n_ep)
    while todo.size:
        x[todo], P[todo], r[todo], ok[todo] = _solve(
            H[todo], y[todo], var[todo], used[todo], config.max_condition
        )
        u_t = used[todo]
        n = u_t.sum(axis=1)
        dof = n - _N_UNKNOWNS
        stat = np.sum(np.where(u_t, r[todo] ** 2 / np.where(u_t, var[todo], 1.0), 0.0), axis=1)
        fail = ok[todo] & (n >= _N_UNKNOWNS + 1) & (stat > thresholds[np.maximum(dof, 0)])
        todo = todo[fail]
        if not todo.size:
            break
        # Standardised residuals: var(r_i) = sigma_i^2 - h_i P h_i^T.
        Ht = H[todo]
        leverage = np.einsum("msi,mij,msj->ms", Ht, P[todo], Ht)
        var_r = np.maximum(var[todo] - leverage, 1e-12 * var[todo])
        z = np.where(used[todo], np.abs(r[todo]) / np.sqrt(var_r), -np.inf)
        worst = np.argmax(z, axis=1)
        used[todo, worst] = False
        excluded[todo, worst] = True

    x[~ok] = np.nan
    P[~ok] = np.nan
    v = x[:, :3]
    v_enu = apply_rotation(R_enu, v)
    return DopplerVelocity(
        t_gps_s=obs.t_gps_s,
        v_ecef_mps=v,
        clock_drift_mps=x[:, 3],
        cov=P,
        v_enu_mps=v_enu,
        speed_mps=np.linalg.norm(v_enu, axis=-1),
        heading_rad=np.arctan2(v_enu[:, 1], v_enu[:, 0]),
        n_used=used.sum(axis=1),
        n_excluded=excluded.sum(axis=1),
        n_below_mask=n_below,
        n_unusable=n_unusable,
        used=used,
        excluded=excluded,
        residual_mps=np.where(used & ok[:, None], r, np.nan),
        valid=ok,
    )
