"""GNSS products of a drive, computed once and shared by every method.

From the observations and the broadcast ephemeris: receiver positions for the line of sight, satellite
states at reception, the line of sight in the drive's ENU frame, measured pseudorange rates (their
Doppler checked against the orbits, :mod:`dr_fg.gnss.doppler_check`), and the conventional Doppler
velocity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import median_filter

from dr_fg.constants import C_MPS, GPS_L1_WAVELENGTH_M
from dr_fg.errors import DataError
from dr_fg.frames import R_ecef_enu, ecef_to_enu
from dr_fg.gnss.doppler_check import DopplerFit, check_doppler, fit_doppler
from dr_fg.gnss.ephemeris import SatStates, satellite_states_at_reception
from dr_fg.gnss.geometry import elevation_azimuth, line_of_sight
from dr_fg.gnss.spp import single_point_positions
from dr_fg.gnss.velocity import DopplerVelocity, DopplerVelocityConfig, doppler_velocity
from dr_fg.io.containers import Ephemerides, GnssObservations, Origin


@dataclass(frozen=True)
class ReceiverPositions:
    """Receiver positions used for the line of sight, (E, 3) ECEF m.

    ``source`` per epoch: 0 = the file's static APPROX POSITION, 1 = the robust track through this
    epoch's own single-point fix, 2 = the track where this epoch has no fix (fewer than 4 pseudoranges),
    3 = the track where this epoch's fix was rejected as an outlier (NLOS pseudoranges in a canyon put
    single fixes hundreds of metres off), 4 = a dead-reckoned track moved onto the fixes
    (:mod:`dr_fg.receiver_track`). The position matters: the line of sight turns by
    ``error / 20,000 km``, which times a satellite speed of ~3.9 km/s is 0.02 m/s of range rate per 100 m.
    ``fix_ecef_m`` (E, 3) holds the single-point fixes themselves (NaN where an epoch has none; None for
    a static receiver).
    """

    pos_ecef_m: np.ndarray
    source: np.ndarray
    fix_ecef_m: np.ndarray | None = None

    @property
    def n_held(self) -> int:
        return int(np.count_nonzero(self.source == 2))

    @property
    def n_rejected(self) -> int:
        return int(np.count_nonzero(self.source == 3))

    def first_fix_enu_m(self, origin: Origin) -> np.ndarray:
        """(3,) the track's position at the first epoch it does not merely hold, ENU m about ``origin``:
        the estimators' default start (the static file position where the track begins with it)."""
        first = int(np.flatnonzero(self.source != 2)[0])
        return ecef_to_enu(self.pos_ecef_m[first], origin)


TRACK_WINDOW_S = 10.0
"""Span of the running median of the single-point fixes (:func:`receiver_positions`), s."""
TRACK_MAX_DEVIATION_M = 30.0
"""Fixes farther than this from the running median are rejected as outliers, m."""


def receiver_positions(
    obs: GnssObservations,
    eph: Ephemerides,
    *,
    window_s: float = TRACK_WINDOW_S,
    max_deviation_m: float = TRACK_MAX_DEVIATION_M,
) -> ReceiverPositions:
    """Positions for the line of sight: the static header position, else a robust track through the
    per-epoch single-point fixes.

    The track is the running median of the fixes over ``window_s`` (per ECEF axis); fixes farther than
    ``max_deviation_m`` from it are rejected and counted, and the track is interpolated in time through
    the remaining medians, so epochs without a fix get the track too.

    Raises DataError when no epoch has a fix.
    """
    E = obs.n_epochs
    if obs.approx_position_ecef_m is not None:
        return ReceiverPositions(np.broadcast_to(obs.approx_position_ecef_m, (E, 3)).copy(), np.zeros(E, int))
    pos, _, valid = single_point_positions(obs, eph)
    if not valid.any():
        raise DataError("no epoch has the 4 pseudoranges a position fix needs", obs.source)
    t, tv, pv = obs.t_gps_s, obs.t_gps_s[valid], pos[valid]
    step_s = float(np.median(np.diff(tv))) if tv.size > 1 else window_s
    size = max(1, int(round(window_s / step_s)) | 1)  # odd, in fixes
    med = median_filter(pv, size=(size, 1), mode="nearest")
    inlier = np.linalg.norm(pv - med, axis=1) <= max_deviation_m
    if not inlier.any():
        inlier[:] = True
    track = np.column_stack([np.interp(t, tv[inlier], med[inlier, k]) for k in range(3)])
    source = np.full(E, 2)
    source[np.flatnonzero(valid)] = np.where(inlier, 1, 3)
    return ReceiverPositions(track, source, np.where(valid[:, None], pos, np.nan))


@dataclass(frozen=True)
class GnssProducts:
    """Per-epoch GNSS quantities on the (E, S) grid of the observations.

    Attributes
    ----------
    obs : the observations.
    rx : receiver positions used for the geometry.
    sat : satellite states at reception, ECEF.
    R_ecef_enu : (3, 3) rotation of the drive's ENU frame into ECEF.
    los_ecef, los_enu : (E, S, 3) unit line of sight receiver -> satellite.
    el_rad, az_rad : (E, S) elevation and azimuth (from north, clockwise) at the receiver.
    prr_mps : (E, S) measured pseudorange rate ``-lambda D``, m/s; NaN where no Doppler or no valid
        satellite state.
    sat_clock_drift_mps : (E, S) ``c * dts_dot``, m/s.
    los_dot_sat_vel_mps : (E, S) ``u . v_sat``, m/s.
    velocity : the conventional Doppler velocity fixes.
    doppler_fit : the pseudorange rates against the satellites' own range rates (slope 1 expected).
    long_pseudorange : (E, S) the signals whose Dopplers were left out of ``prr_mps`` as their
        pseudoranges are too long for the dead-reckoned receiver track (``exclude_long_pseudoranges``),
        or None.
    """

    obs: GnssObservations
    rx: ReceiverPositions
    sat: SatStates
    R_ecef_enu: np.ndarray
    los_ecef: np.ndarray
    los_enu: np.ndarray
    el_rad: np.ndarray
    az_rad: np.ndarray
    prr_mps: np.ndarray
    sat_clock_drift_mps: np.ndarray
    los_dot_sat_vel_mps: np.ndarray
    velocity: DopplerVelocity
    doppler_fit: DopplerFit
    long_pseudorange: np.ndarray | None = None

    @property
    def t_gps_s(self) -> np.ndarray:
        return self.obs.t_gps_s

    def n_visible(self, elevation_mask_deg: float) -> np.ndarray:
        """(E,) satellites with a usable pseudorange rate at or above the mask."""
        ok = np.isfinite(self.prr_mps) & (self.el_rad >= np.radians(elevation_mask_deg))
        return ok.sum(axis=1)


def gnss_products(
    obs: GnssObservations,
    eph: Ephemerides,
    origin: Origin,
    *,
    velocity_config: DopplerVelocityConfig | None = None,
    rx: ReceiverPositions | None = None,
) -> GnssProducts:
    """Compute :class:`GnssProducts` for a drive whose ENU frame sits at ``origin``, on the receiver
    positions ``rx`` (default: :func:`receiver_positions`, the robust track through the fixes).

    Raises DataError where the Doppler is negated or holds a range rate in m/s
    (:func:`~dr_fg.gnss.doppler_check.check_doppler`)."""
    if rx is None:
        rx = receiver_positions(obs, eph)
    elif rx.pos_ecef_m.shape != (obs.n_epochs, 3):
        raise DataError(
            f"receiver positions of shape {rx.pos_ecef_m.shape} for {obs.n_epochs} epochs", obs.source
        )
    sat = satellite_states_at_reception(obs, eph, rx.pos_ecef_m)
    los = line_of_sight(rx.pos_ecef_m[:, None, :], sat.pos_ecef_m)
    el, az = elevation_azimuth(rx.pos_ecef_m[:, None, :], sat.pos_ecef_m)
    R = R_ecef_enu(origin.lat_deg, origin.lon_deg)
    prr, los_dot_sat_vel, sat_clock_drift, fit = _checked_range_rates(obs, sat, los)
    return GnssProducts(
        obs=obs,
        rx=rx,
        sat=sat,
        R_ecef_enu=R,
        los_ecef=los,
        los_enu=los @ R,
        el_rad=np.where(sat.valid, el, np.nan),
        az_rad=np.where(sat.valid, az, np.nan),
        prr_mps=prr,
        sat_clock_drift_mps=sat_clock_drift,
        los_dot_sat_vel_mps=los_dot_sat_vel,
        velocity=doppler_velocity(obs, sat, rx.pos_ecef_m, config=velocity_config),
        doppler_fit=fit,
    )


def _checked_range_rates(obs: GnssObservations, sat: SatStates, los: np.ndarray):
    """(E, S) measured pseudorange rates ``-lambda D``, ``u . v_sat`` and ``c dts_dot`` (m/s), and the
    fit of the first to the satellites' range rates, after :func:`check_doppler` passed it."""
    prr = np.where(sat.valid, -GPS_L1_WAVELENGTH_M * obs.doppler_hz, np.nan)
    los_dot_sat_vel = np.einsum("esk,esk->es", los, sat.vel_ecef_mps)
    sat_clock_drift = C_MPS * sat.clock_drift
    fit = fit_doppler(prr, los_dot_sat_vel - sat_clock_drift)
    check_doppler(fit, obs.source)
    return prr, los_dot_sat_vel, sat_clock_drift, fit


def conventional_velocity(
    obs: GnssObservations, eph: Ephemerides, *, config: DopplerVelocityConfig | None = None
) -> DopplerVelocity:
    """The conventional Doppler velocity of every epoch (``dr-fg gnss-velocity``); DataError where the
    Doppler is negated or in m/s."""
    rx = receiver_positions(obs, eph)
    sat = satellite_states_at_reception(obs, eph, rx.pos_ecef_m)
    _checked_range_rates(obs, sat, line_of_sight(rx.pos_ecef_m[:, None, :], sat.pos_ecef_m))
    return doppler_velocity(obs, sat, rx.pos_ecef_m, config=config)
