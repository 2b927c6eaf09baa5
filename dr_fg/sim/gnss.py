"""GPS L1 C/A observations of a moving antenna in a street canyon.

Per epoch and satellite: the transmit time is solved from the light time with the Earth-rotation
(Sagnac) correction, using the same broadcast ephemeris the receiver decodes; the path is traced against
the buildings (:mod:`dr_fg.sim.raytrace`). A LOS path measures the satellite itself; an NLOS path measures
the satellite mirrored in the reflecting wall, so its pseudorange is longer by the extra path and its
Doppler is the range rate to the mirrored satellite. Measurements follow the model the estimator
assumes,

    P   = |r_sat' - r_rx| + c dt_rx - c dt_sat + noise
    prr = u . (v_sat' - v_rx) + c dt_rx_dot - c dt_sat_dot + noise,    D = -prr / lambda,

with r_sat', v_sat' the (mirrored) satellite in the ECEF frame at reception and u the unit vector from
the receiver to it. C/N0 grows with elevation and drops behind a reflection; the noise of both
measurements grows as C/N0 falls. Signals below the tracking threshold, and short random losses of lock,
give no measurement; a few Doppler values are gross outliers. No ionosphere or troposphere is simulated.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dr_fg.constants import C_MPS, GPS_L1_WAVELENGTH_M
from dr_fg.gnss.ephemeris import earth_rotation_correction, satellite_states
from dr_fg.io.containers import Ephemerides, GnssObservations
from dr_fg.sim.clock import ClockTruth
from dr_fg.sim.raytrace import PATH_LOS, PATH_NLOS, Paths, trace_paths
from dr_fg.sim.world import Facades

_LIGHT_TIME_ITERATIONS = 3


@dataclass(frozen=True)
class GnssParams:
    """Receiver and signal parameters.

    Attributes
    ----------
    period_s : observation period, s.
    antenna_lever_arm_m : antenna position in the body frame, m.
    elevation_mask_deg : satellites below are not tracked.
    cn0_horizon_dbhz, cn0_zenith_dbhz : LOS C/N0 at 0 and 90 deg elevation (``sqrt(sin el)`` between).
    nlos_loss_range_db : (min, max) reflection loss, drawn per satellite.
    cn0_noise_db : white noise of C/N0.
    tracking_threshold_dbhz : weaker signals are not tracked.
    prr_sigma_mps : pseudorange-rate noise at 45 dB-Hz, scaled by ``10**((45 - C/N0) / 20)``.
    pr_sigma_m : pseudorange noise at 45 dB-Hz, scaled likewise.
    pr_sigma_max_m : cap of the pseudorange noise.
    outlier_probability : chance of a gross Doppler error per measurement.
    outlier_range_mps : (min, max) magnitude of a gross error, random sign, m/s of range rate.
    dropout_rate_per_s : loss-of-lock events per satellite per second.
    dropout_duration_range_s : (min, max) duration of a loss of lock.
    """

    period_s: float = 0.05
    antenna_lever_arm_m: tuple[float, float, float] = (0.0, 0.0, 1.5)
    elevation_mask_deg: float = 5.0
    cn0_horizon_dbhz: float = 34.0
    cn0_zenith_dbhz: float = 49.0
    nlos_loss_range_db: tuple[float, float] = (8.0, 15.0)
    cn0_noise_db: float = 1.0
    tracking_threshold_dbhz: float = 25.0
    prr_sigma_mps: float = 0.02
    pr_sigma_m: float = 1.5
    pr_sigma_max_m: float = 6.0
    outlier_probability: float = 0.005
    outlier_range_mps: tuple[float, float] = (2.0, 10.0)
    dropout_rate_per_s: float = 0.02
    dropout_duration_range_s: tuple[float, float] = (0.2, 2.0)


@dataclass(frozen=True)
class GnssTruth:
    """What produced each observation, over epochs x satellites (same columns as the observations).

    Attributes
    ----------
    t_gps_s : (E,) epochs. prn : (S,).
    path_class : (E, S) int8, :mod:`dr_fg.sim.raytrace` path class.
    tracked : (E, S) bool, a measurement was output.
    reflector : (E, S) facade index of an NLOS path, else -1.
    excess_path_m : (E, S) extra path of an NLOS signal, m (0 for LOS, NaN otherwise).
    elevation_rad, azimuth_rad : (E, S) direction (origin ENU frame; azimuth from north, clockwise).
    range_m : (E, S) true signal path length (direct or reflected), m.
    range_rate_mps : (E, S) its true rate (direct or mirrored satellite), m/s.
    prr_mps : (E, S) noise-free pseudorange rate including both clock drifts, m/s.
    doppler_outlier : (E, S) bool, a gross error was added.
    cn0_dbhz : (E, S) C/N0 of every traced signal (also those not tracked).
    clock_bias_s, clock_drift : (E,) receiver clock truth.
    """

    t_gps_s: np.ndarray
    prn: np.ndarray
    path_class: np.ndarray
    tracked: np.ndarray
    reflector: np.ndarray
    excess_path_m: np.ndarray
    elevation_rad: np.ndarray
    azimuth_rad: np.ndarray
    range_m: np.ndarray
    range_rate_mps: np.ndarray
    prr_mps: np.ndarray
    doppler_outlier: np.ndarray
    cn0_dbhz: np.ndarray
    clock_bias_s: np.ndarray
    clock_drift: np.ndarray


def mirror(points_m: np.ndarray, plane_point_m: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Mirror points (..., 3) in the planes through ``plane_point_m`` (..., 3) with unit ``normal``."""
    return points_m - 2.0 * np.einsum("...i,...i->...", points_m - plane_point_m, normal)[..., None] * normal


def mirrored_satellites(
    sat_pos_ecef_m: np.ndarray,
    sat_vel_ecef_mps: np.ndarray,
    reflector: np.ndarray,
    walls: Facades,
    rx_ecef_m: np.ndarray,
    antenna_world_m: np.ndarray,
    R_ecef_enu: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Satellite states mirrored in their reflecting walls (where ``reflector >= 0``), ECEF.

    Parameters
    ----------
    sat_pos_ecef_m, sat_vel_ecef_mps
        (E, S, 3) satellite states in the ECEF frame at reception.
    reflector
        (E, S) facade index of the reflecting wall, -1 for none (state returned unchanged).
    walls
        The facades (buildings' frame: ENU with the ground at u = 0).
    rx_ecef_m, antenna_world_m
        (E, 3) the antenna in ECEF and in the buildings' frame (they tie the two frames together).
    R_ecef_enu
        (3, 3) rotation of the ENU frame into ECEF.

    Returns
    -------
    (position (E, S, 3), velocity (E, S, 3)), ECEF.
    """
    hit = reflector >= 0
    f = np.where(hit, reflector, 0)
    n_ecef = walls.normal_enu[f] @ R_ecef_enu.T
    # A point of each wall plane in ECEF, through the antenna's known position in both frames (the walls
    # are vertical, so a height offset between the frames does not move the plane).
    plane = rx_ecef_m[:, None] + (walls.origin_enu_m[f] - antenna_world_m[:, None]) @ R_ecef_enu.T
    pos = np.where(hit[..., None], mirror(sat_pos_ecef_m, plane, n_ecef), sat_pos_ecef_m)
    vel_m = sat_vel_ecef_mps - 2.0 * np.einsum("esi,esi->es", sat_vel_ecef_mps, n_ecef)[..., None] * n_ecef
    return pos, np.where(hit[..., None], vel_m, sat_vel_ecef_mps)


def path_range_rate(
    sat_pos_m: np.ndarray, sat_vel_mps: np.ndarray, rx_pos_m: np.ndarray, rx_vel_mps: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Range (m) and range rate ``u . (v_sat - v_rx)`` (m/s) from receivers to (possibly mirrored)
    satellites; all arrays (..., 3) in one frame."""
    los = sat_pos_m - rx_pos_m
    rng_m = np.linalg.norm(los, axis=-1)
    return rng_m, np.einsum("...i,...i->...", los / rng_m[..., None], sat_vel_mps - rx_vel_mps)


def _light_time_states(eph: Ephemerides, prn: np.ndarray, t_rx: np.ndarray, rx_ecef: np.ndarray):
    """Satellite states at the transmit time of the direct signal, in the ECEF frame at reception."""
    tau = np.full((t_rx.size, prn.size), 0.075)
    for _ in range(_LIGHT_TIME_ITERATIONS):
        st = satellite_states(eph, prn, t_rx[:, None] - tau)
        pos, vel = earth_rotation_correction(st.pos_ecef_m, st.vel_ecef_mps, tau)
        tau = np.where(st.valid, np.linalg.norm(pos - rx_ecef[:, None], axis=-1) / C_MPS, 0.075)
    return st, pos, vel


def _dropouts(shape: tuple[int, int], params: GnssParams, rng: np.random.Generator) -> np.ndarray:
    """(E, S) bool: inside a loss of lock (events start at random, last a random time)."""
    e_n = shape[0]
    start = rng.random(shape) < params.dropout_rate_per_s * params.period_s
    n_epochs = rng.uniform(*params.dropout_duration_range_s, size=shape) / params.period_s
    epoch = np.arange(e_n)[:, None]
    end = np.where(start, epoch + n_epochs, -1.0)
    return epoch < np.maximum.accumulate(end, axis=0)


def simulate_gnss(
    t_gps_s: np.ndarray,
    rx_ecef_m: np.ndarray,
    rx_vel_ecef_mps: np.ndarray,
    antenna_world_m: np.ndarray,
    R_ecef_enu: np.ndarray,
    eph: Ephemerides,
    walls: Facades | None,
    clock: ClockTruth,
    params: GnssParams,
    rng: np.random.Generator,
) -> tuple[GnssObservations, GnssTruth]:
    """Observations of every GPS satellite of ``eph`` seen at least once above the mask.

    Parameters
    ----------
    t_gps_s
        (E,) epochs (true GPS time), s.
    rx_ecef_m, rx_vel_ecef_mps
        (E, 3) antenna position (m) and velocity (m/s), ECEF.
    antenna_world_m
        (E, 3) antenna in the buildings' frame (ENU, ground at u = 0), m.
    R_ecef_enu
        (3, 3) rotation of the drive's ENU frame (columns: east, north, up in ECEF).
    eph
        Broadcast ephemerides (the truth orbits and satellite clocks).
    walls
        Building facades, or None for open sky.
    clock
        Receiver clock truth at the epochs.
    params
        Receiver and signal parameters.
    rng
        Random generator.

    Returns
    -------
    (GnssObservations, GnssTruth)
    """
    t = np.asarray(t_gps_s, dtype=float)
    prn_all = np.unique(eph.prn[eph.health == 0])
    st, pos, vel = _light_time_states(eph, prn_all, t, rx_ecef_m)
    los_ecef = pos - rx_ecef_m[:, None]
    direction = np.einsum("ji,esj->esi", R_ecef_enu, los_ecef / np.linalg.norm(los_ecef, axis=-1)[..., None])
    elevation = np.arcsin(np.clip(direction[..., 2], -1.0, 1.0))
    above = st.valid & (elevation > np.radians(params.elevation_mask_deg))
    keep = above.any(axis=0)
    prn = prn_all[keep]
    direction, elevation, above = direction[:, keep], elevation[:, keep], above[:, keep]
    pos, vel = pos[:, keep], vel[:, keep]
    sat_clock, sat_drift = st.clock_bias_s[:, keep], st.clock_drift[:, keep]
    azimuth = np.mod(np.arctan2(direction[..., 0], direction[..., 1]), 2.0 * np.pi)

    paths: Paths = trace_paths(antenna_world_m, direction, above, walls)
    nlos = paths.path_class == PATH_NLOS
    visible = (paths.path_class == PATH_LOS) | nlos
    if nlos.any():
        pos, vel = mirrored_satellites(
            pos, vel, paths.reflector, walls, rx_ecef_m, antenna_world_m, R_ecef_enu
        )
    path_m, rate_mps = path_range_rate(pos, vel, rx_ecef_m[:, None], rx_vel_ecef_mps[:, None])
    prr_true = rate_mps + C_MPS * (clock.drift[:, None] - sat_drift)

    shape = above.shape
    cn0 = params.cn0_horizon_dbhz + (params.cn0_zenith_dbhz - params.cn0_horizon_dbhz) * np.sqrt(
        np.clip(np.sin(elevation), 0.0, 1.0)
    )
    cn0 = cn0 - np.where(nlos, rng.uniform(*params.nlos_loss_range_db, size=prn.size), 0.0)
    cn0 = cn0 + params.cn0_noise_db * rng.standard_normal(shape)
    tracked = visible & (cn0 >= params.tracking_threshold_dbhz) & ~_dropouts(shape, params, rng)

    gain = 10.0 ** ((45.0 - cn0) / 20.0)
    prr = prr_true + params.prr_sigma_mps * gain * rng.standard_normal(shape)
    outlier = tracked & (rng.random(shape) < params.outlier_probability)
    prr += np.where(
        outlier, rng.choice([-1.0, 1.0], size=shape) * rng.uniform(*params.outlier_range_mps, size=shape), 0.0
    )
    pr_sigma = np.minimum(params.pr_sigma_m * gain, params.pr_sigma_max_m)
    pr = path_m + C_MPS * (clock.bias_s[:, None] - sat_clock) + pr_sigma * rng.standard_normal(shape)

    def measured(a: np.ndarray) -> np.ndarray:
        return np.where(tracked, a, np.nan)

    obs = GnssObservations(
        t_gps_s=t,
        prn=prn,
        pseudorange_m=measured(pr),
        doppler_hz=measured(-prr / GPS_L1_WAVELENGTH_M),
        cn0_dbhz=measured(cn0),
    )
    truth = GnssTruth(
        t_gps_s=t,
        prn=prn,
        path_class=paths.path_class,
        tracked=tracked,
        reflector=paths.reflector,
        excess_path_m=paths.excess_m,
        elevation_rad=elevation,
        azimuth_rad=azimuth,
        range_m=np.where(visible, path_m, np.nan),
        range_rate_mps=np.where(visible, rate_mps, np.nan),
        prr_mps=np.where(visible, prr_true, np.nan),
        doppler_outlier=outlier,
        cn0_dbhz=np.where(visible, cn0, np.nan),
        clock_bias_s=clock.bias_s,
        clock_drift=clock.drift,
    )
    return obs, truth
