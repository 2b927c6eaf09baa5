"""Seeded synthetic drives with known truth for the staged method's tests, and checks of the generator.

The truth is analytic (yaw rate ``A sin(w t)``, speed ``V0 + dV sin(v t)``), positions are integrated on a
fine 1 kHz grid independent of the library. GPS Doppler follows the model of DESIGN.md,
``prr = u.(v_sat - v_rx) + c dtr_dot - c dts_dot``, with the receiver velocity along the body heading.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from dr_fg.frames import rot_zyx, wrap_angle
from dr_fg.trajectory import Trajectory

T0_GPS_S = 1_400_000_000.0


@dataclass(frozen=True)
class Truth:
    """Analytic motion: yaw rate amplitude/frequency, speed mean/amplitude/frequency, initial pose."""

    yaw0_rad: float = np.radians(170.0)
    yaw_rate_amp_radps: float = 0.12
    yaw_rate_freq_radps: float = 2 * np.pi / 40.0
    speed_mps: float = 10.0
    speed_amp_mps: float = 2.0
    speed_freq_radps: float = 2 * np.pi / 60.0
    p0_enu_m: tuple[float, float, float] = (50.0, -20.0, 1.0)

    def yaw_rate(self, tau):
        return self.yaw_rate_amp_radps * np.sin(self.yaw_rate_freq_radps * tau)

    def yaw(self, tau):
        w = self.yaw_rate_freq_radps
        return self.yaw0_rad + self.yaw_rate_amp_radps / w * (1.0 - np.cos(w * tau))

    def speed(self, tau):
        return self.speed_mps + self.speed_amp_mps * np.sin(self.speed_freq_radps * tau)

    def trajectory(self, duration_s: float, rate_hz: float = 1000.0) -> Trajectory:
        """Fine-grid truth (rectangle rule on 1 kHz is accurate to < 1 mm over a minute)."""
        tau = np.arange(0.0, duration_s + 0.5 / rate_hz, 1.0 / rate_hz)
        tau_mid = tau[:-1] + 0.5 / rate_hz
        step = self.speed(tau_mid) / rate_hz
        yaw_mid = self.yaw(tau_mid)
        p = np.zeros((tau.size, 3)) + np.asarray(self.p0_enu_m)
        p[1:, 0] += np.cumsum(step * np.cos(yaw_mid))
        p[1:, 1] += np.cumsum(step * np.sin(yaw_mid))
        return Trajectory.from_yaw(T0_GPS_S + tau, p, self.yaw(tau))


@dataclass(frozen=True)
class Gnss:
    """Epoch arrays in the argument order of :func:`dr_fg.staged.tc_heading.tc_heading`, plus truth."""

    t_gps_s: np.ndarray
    prr_mps: np.ndarray
    los_enu: np.ndarray
    los_dot_sat_vel_mps: np.ndarray
    sat_clock_drift_mps: np.ndarray
    cn0_dbhz: np.ndarray
    el_rad: np.ndarray
    true_yaw_rad: np.ndarray
    true_speed_mps: np.ndarray
    true_drift_mps: np.ndarray

    def inputs(self, speed_mps, gyro_heading_rad) -> dict:
        return dict(
            t_gps_s=self.t_gps_s,
            prr_mps=self.prr_mps,
            los_enu=self.los_enu,
            los_dot_sat_vel_mps=self.los_dot_sat_vel_mps,
            sat_clock_drift_mps=self.sat_clock_drift_mps,
            speed_mps=speed_mps,
            gyro_heading_rad=gyro_heading_rad,
            cn0_dbhz=self.cn0_dbhz,
            el_rad=self.el_rad,
        )


def simulate_gnss(
    truth: Truth,
    duration_s: float,
    *,
    seed: int,
    rate_hz: float = 20.0,
    n_sats: int = 8,
    noise_mps: float = 0.05,
    drift0_mps: float = 60.0,
    drift_slope_mps2: float = 0.03,
    az_rad=None,
    el_rad=None,
    lever_arm_m=(0.0, 0.0, 1.5),
) -> Gnss:
    """Doppler pseudorange rates of ``n_sats`` satellites over a slowly turning sky (azimuths from
    north clockwise and elevations drawn at random, or the given (n_sats,) arrays, rad), measured by an
    antenna at ``lever_arm_m`` in the body frame (it moves at ``(V - omega l_y, omega l_x)`` there)."""
    rng = np.random.default_rng(seed)
    tau = np.arange(0.0, duration_s, 1.0 / rate_hz)
    E = tau.size
    az0 = rng.uniform(0.0, 2 * np.pi, n_sats) if az_rad is None else np.asarray(az_rad, dtype=float)
    el0 = rng.uniform(np.radians(15.0), np.radians(75.0), n_sats) if el_rad is None else np.asarray(el_rad)
    az = az0[None, :] + 2e-4 * tau[:, None]
    el = np.broadcast_to(el0, (E, n_sats)).copy()
    los = np.stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)], axis=-1)
    udv = rng.uniform(-700.0, 700.0, n_sats)[None, :] + rng.uniform(-0.2, 0.2, n_sats)[None, :] * tau[:, None]
    clk = np.broadcast_to(rng.uniform(-2.0, 2.0, n_sats), (E, n_sats)).copy()
    yaw, V, w = truth.yaw(tau), truth.speed(tau), truth.yaw_rate(tau)
    fwd, left = V - w * lever_arm_m[1], w * lever_arm_m[0]
    c, s = np.cos(yaw), np.sin(yaw)
    v_rx = np.stack([c * fwd - s * left, s * fwd + c * left, np.zeros(E)], axis=-1)
    drift = drift0_mps + drift_slope_mps2 * tau
    prr = (
        udv
        - np.einsum("esk,ek->es", los, v_rx)
        + drift[:, None]
        - clk
        + noise_mps * rng.standard_normal((E, n_sats))
    )
    cn0 = np.broadcast_to(rng.uniform(42.0, 50.0, n_sats), (E, n_sats)).copy()
    return Gnss(T0_GPS_S + tau, prr, los, udv, clk, cn0, el, yaw, V, drift)


def keep_satellites(g: Gnss, keep: np.ndarray) -> Gnss:
    """The same epochs with the measurements where ``keep`` (E, S) is False set to NaN."""
    return replace(g, prr_mps=np.where(keep, g.prr_mps, np.nan))


def drifting_vo(truth_traj: Trajectory, t_s: np.ndarray, drift_radps: float) -> Trajectory:
    """A VO-like relative trajectory: the true steps turned by a yaw error growing at ``drift_radps``,
    expressed in the frame of its own first pose (first pose = identity)."""
    tr = truth_traj.interpolate(t_s)
    delta = drift_radps * (t_s - t_s[0])
    steps = np.diff(tr.p_enu_m, axis=0)
    Rz = rot_zyx(delta[1:], 0.0, 0.0)
    p = np.vstack([tr.p_enu_m[:1], tr.p_enu_m[:1] + np.cumsum(np.einsum("nij,nj->ni", Rz, steps), axis=0)])
    R = rot_zyx(tr.yaw_rad + delta, 0.0, 0.0)
    R0_inv = R[0].T
    return Trajectory(t_s.copy(), (p - p[0]) @ R0_inv.T, np.einsum("ij,njk->nik", R0_inv, R))


def test_truth_trajectory_matches_its_analytic_yaw_and_speed():
    truth = Truth()
    tr = truth.trajectory(60.0)
    tau = tr.t_s - T0_GPS_S  # carries the rounding of GPS seconds (2.4e-7 s), hence the 1e-6 bounds
    assert np.abs(wrap_angle(tr.yaw_rad - truth.yaw(tau))).max() < 1e-6
    step_speed = np.linalg.norm(np.diff(tr.p_enu_m, axis=0), axis=1) * 1000.0
    assert np.abs(step_speed - truth.speed(tau[:-1] + 5e-4)).max() < 1e-6
    # heading of each step is the mid-step yaw
    d = np.diff(tr.p_enu_m[:, :2], axis=0)
    assert np.abs(wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - truth.yaw(tau[:-1] + 5e-4))).max() < 1e-6


def test_noise_free_doppler_satisfies_the_measurement_model_in_ecef_form():
    """Rotate the ENU geometry into an arbitrary ECEF-like frame: u.(v_sat - v_rx) is frame-free."""
    truth = Truth()
    g = simulate_gnss(truth, 5.0, seed=3, noise_mps=0.0)
    rng = np.random.default_rng(9)
    Q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    u_ecef = g.los_enu @ Q.T
    v_rx_enu = np.stack(
        [
            g.true_speed_mps * np.cos(g.true_yaw_rad),
            g.true_speed_mps * np.sin(g.true_yaw_rad),
            np.zeros_like(g.t_gps_s),
        ],
        axis=-1,
    )
    v_rx_ecef = v_rx_enu @ Q.T
    predicted = (
        g.los_dot_sat_vel_mps
        - np.einsum("esk,ek->es", u_ecef, v_rx_ecef)
        + g.true_drift_mps[:, None]
        - g.sat_clock_drift_mps
    )
    assert np.abs(predicted - g.prr_mps).max() < 1e-9


def test_drifting_vo_has_the_prescribed_heading_error_and_step_lengths():
    truth = Truth()
    tr = truth.trajectory(30.0)
    t = T0_GPS_S + np.arange(0.0, 30.0, 1 / 15)
    vo = drifting_vo(tr, t, np.radians(0.1))
    ref = tr.interpolate(t)
    yaw_err = np.unwrap(vo.yaw_rad) - np.unwrap(ref.yaw_rad)
    assert np.allclose(yaw_err - yaw_err[0], np.radians(0.1) * (t - t[0]), atol=1e-9)
    assert np.allclose(
        np.linalg.norm(np.diff(vo.p_enu_m, axis=0), axis=1),
        np.linalg.norm(np.diff(ref.p_enu_m, axis=0), axis=1),
        atol=1e-9,
    )
    assert np.allclose(vo.R_enu_body[0], np.eye(3)) and np.allclose(vo.p_enu_m[0], 0.0)
