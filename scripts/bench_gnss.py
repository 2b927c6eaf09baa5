"""Benchmark of the GNSS core and the RINEX observation reader.

1. Satellite states at reception + conventional Doppler velocity for the real ESBC00DNK hour (GPS L1),
   vectorised library path against a per-satellite, per-epoch scalar Python loop written here as the
   baseline; both run in this process and must agree.
2. Load of a synthetic 10-minute 20 Hz observation file (12,000 epochs, ~10 satellites) written by the
   library's RINEX writer: fast reader (first load, stores the cache), cached load, and georinex on a
   subset (extrapolated; pass --full-georinex to run it on the whole file).

Usage: python scripts/bench_gnss.py [--repeats N] [--full-georinex]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import statistics
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
import pymap3d
from scipy.stats import chi2

from dr_fg.constants import C_MPS, F_REL_S_PER_SQRT_M, GM_M3PS2, GPS_L1_WAVELENGTH_M, OMEGA_E_RADPS
from dr_fg.gnss.ephemeris import MAX_EPHEMERIS_AGE_S, satellite_states_at_reception
from dr_fg.gnss.velocity import DopplerVelocityConfig, doppler_velocity
from dr_fg.io.containers import GnssObservations
from dr_fg.io.rinex_nav import read_nav
from dr_fg.io.rinex_obs import read_obs
from dr_fg.io.rinex_write import write_obs

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "gnss" / "esbc00dnk_2020177"
OBS_FILE = DATA / "ESBC00DNK_R_20201770000_01D_30S_MO_first1h.rnx"
NAV_FILE = DATA / "ESBC00DNK_R_20201770000_01D_MN.rnx.gz"


# ---------------------------------------------------------------- scalar baseline (one satellite at a time)
def _scalar_state(eph, i: int, t: float):
    """IS-GPS-200 position, velocity, clock bias and drift of record i at GPS time t, scalar math."""
    a = eph.sqrt_a_sqrtm[i] ** 2
    e = eph.e[i]
    n = math.sqrt(GM_M3PS2 / a**3) + eph.delta_n_radps[i]
    tk = t - eph.toe_s[i]
    m = eph.m0_rad[i] + n * tk
    ecc = m
    for _ in range(20):
        step = (ecc - e * math.sin(ecc) - m) / (1.0 - e * math.cos(ecc))
        ecc -= step
        if abs(step) < 1e-13:
            break
    se, ce = math.sin(ecc), math.cos(ecc)
    ecc_dot = n / (1.0 - e * ce)
    root = math.sqrt(1.0 - e * e)
    nu = math.atan2(root * se, ce - e)
    nu_dot = ecc_dot * root / (1.0 - e * ce)
    phi = nu + eph.omega_rad[i]
    s2, c2 = math.sin(2 * phi), math.cos(2 * phi)
    u = phi + eph.cus_rad[i] * s2 + eph.cuc_rad[i] * c2
    r = a * (1.0 - e * ce) + eph.crs_m[i] * s2 + eph.crc_m[i] * c2
    inc = eph.i0_rad[i] + eph.idot_radps[i] * tk + eph.cis_rad[i] * s2 + eph.cic_rad[i] * c2
    u_dot = nu_dot * (1 + 2 * (eph.cus_rad[i] * c2 - eph.cuc_rad[i] * s2))
    r_dot = a * e * se * ecc_dot + 2 * nu_dot * (eph.crs_m[i] * c2 - eph.crc_m[i] * s2)
    inc_dot = eph.idot_radps[i] + 2 * nu_dot * (eph.cis_rad[i] * c2 - eph.cic_rad[i] * s2)
    toe_sow = eph.toe_s[i] % 604800.0
    om_dot = eph.omega_dot_radps[i] - OMEGA_E_RADPS
    om = eph.omega0_rad[i] + om_dot * tk - OMEGA_E_RADPS * toe_sow
    xp, yp = r * math.cos(u), r * math.sin(u)
    xpd = r_dot * math.cos(u) - r * u_dot * math.sin(u)
    ypd = r_dot * math.sin(u) + r * u_dot * math.cos(u)
    co, so, ci, si = math.cos(om), math.sin(om), math.cos(inc), math.sin(inc)
    x = xp * co - yp * ci * so
    y = xp * so + yp * ci * co
    z = yp * si
    vx = xpd * co - ypd * ci * so + yp * si * inc_dot * so - y * om_dot
    vy = xpd * so + ypd * ci * co - yp * si * inc_dot * co + x * om_dot
    vz = ypd * si + yp * ci * inc_dot
    dt = t - eph.toc_s[i]
    rel = F_REL_S_PER_SQRT_M * e * eph.sqrt_a_sqrtm[i]
    bias = eph.af0_s[i] + eph.af1[i] * dt + eph.af2_per_s[i] * dt * dt + rel * se - eph.tgd_s[i]
    drift = eph.af1[i] + 2 * eph.af2_per_s[i] * dt + rel * ce * ecc_dot
    return (x, y, z), (vx, vy, vz), bias, drift


def _nearest_record(eph, rows: list[int], t: float):
    best, best_age = None, MAX_EPHEMERIS_AGE_S
    for i in rows:
        age = abs(t - eph.toe_s[i])
        if age <= best_age:
            best, best_age = i, age
    return best


def _rotate(p, theta):
    c, s = math.cos(theta), math.sin(theta)
    return (c * p[0] + s * p[1], -s * p[0] + c * p[1], p[2])


def loop_states_and_velocity(obs, eph, rx, config: DopplerVelocityConfig):
    """Per-epoch, per-satellite baseline: returns (v_ecef (E,3), drift (E,), number of sat states)."""
    rows = {
        int(p): [i for i in range(eph.n_records) if eph.prn[i] == p and eph.health[i] == 0] for p in obs.prn
    }
    lat, lon, _ = pymap3d.ecef2geodetic(*rx, deg=False)
    east = (-math.sin(lon), math.cos(lon), 0.0)
    north = (-math.sin(lat) * math.cos(lon), -math.sin(lat) * math.sin(lon), math.cos(lat))
    up = (math.cos(lat) * math.cos(lon), math.cos(lat) * math.sin(lon), math.sin(lat))
    mask = math.radians(config.elevation_mask_deg)
    v_out = np.full((obs.n_epochs, 3), np.nan)
    d_out = np.full(obs.n_epochs, np.nan)
    n_states = 0
    for e in range(obs.n_epochs):
        H, y, var = [], [], []
        for s in range(obs.prn.size):
            pr = obs.pseudorange_m[e, s]
            if math.isnan(pr):
                continue
            t_sv = obs.t_gps_s[e] - pr / C_MPS
            i = _nearest_record(eph, rows[int(obs.prn[s])], t_sv)
            if i is None:
                continue
            clock = _scalar_state(eph, i, t_sv)[2]
            pos, vel, _, drift = _scalar_state(eph, i, t_sv - clock)
            tau = math.dist(pos, rx) / C_MPS
            for _ in range(2):
                tau = math.dist(_rotate(pos, OMEGA_E_RADPS * tau), rx) / C_MPS
            pos, vel = _rotate(pos, OMEGA_E_RADPS * tau), _rotate(vel, OMEGA_E_RADPS * tau)
            n_states += 1
            dop, cn0 = obs.doppler_hz[e, s], obs.cn0_dbhz[e, s]
            if math.isnan(dop) or math.isnan(cn0):
                continue
            rho = math.dist(pos, rx)
            los = [(pos[k] - rx[k]) / rho for k in range(3)]
            el = math.asin(
                sum(los[k] * up[k] for k in range(3))
                / math.hypot(
                    sum(los[k] * east[k] for k in range(3)),
                    sum(los[k] * north[k] for k in range(3)),
                    sum(los[k] * up[k] for k in range(3)),
                )
            )
            if el < mask:
                continue
            prr = -GPS_L1_WAVELENGTH_M * dop
            y.append(prr - sum(los[k] * vel[k] for k in range(3)) + C_MPS * drift)
            H.append([-los[0], -los[1], -los[2], 1.0])
            var.append(config.sigma_floor_mps**2 + config.cn0_coeff_m2hz_ps2 * 10 ** (-cn0 / 10))
        H, y, var = np.array(H), np.array(y), np.array(var)
        while len(y) >= 4:
            W = 1.0 / var
            N = (H * W[:, None]).T @ H
            P = np.linalg.inv(N)
            x = P @ ((H * W[:, None]).T @ y)
            r = y - H @ x
            dof = len(y) - 4
            if len(y) < 5 or np.sum(W * r * r) <= chi2.isf(config.false_alarm_probability, max(dof, 1)):
                v_out[e], d_out[e] = x[:3], x[3]
                break
            z = np.abs(r) / np.sqrt(np.maximum(var - np.einsum("si,ij,sj->s", H, P, H), 1e-12 * var))
            k = int(np.argmax(z))
            H, y, var = np.delete(H, k, 0), np.delete(y, k), np.delete(var, k)
    return v_out, d_out, n_states


# ---------------------------------------------------------------- vectorised library path
def vector_states_and_velocity(obs, eph, rx, config):
    sat = satellite_states_at_reception(obs, eph, rx)
    vel = doppler_velocity(obs, sat, rx, config=config)
    return vel.v_ecef_mps, vel.clock_drift_mps, int(sat.valid.sum())


def _timed(fn, repeats: int):
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def _tile(obs: GnssObservations, k: int) -> GnssObservations:
    """The hour k times over, as one batch (times repeat: the GNSS functions do not require order)."""
    return dataclasses.replace(
        obs,
        t_gps_s=np.tile(obs.t_gps_s, k),
        pseudorange_m=np.tile(obs.pseudorange_m, (k, 1)),
        doppler_hz=np.tile(obs.doppler_hz, (k, 1)),
        cn0_dbhz=np.tile(obs.cn0_dbhz, (k, 1)),
    )


def bench_core(repeats: int) -> None:
    obs = read_obs(OBS_FILE)
    eph = read_nav(NAV_FILE)
    rx = obs.approx_position_ecef_m
    config = DopplerVelocityConfig()
    t_loop, (v_loop, d_loop, n_loop) = _timed(
        lambda: loop_states_and_velocity(obs, eph, rx, config), max(1, repeats // 10)
    )
    t_vec, (v_vec, d_vec, n_vec) = _timed(lambda: vector_states_and_velocity(obs, eph, rx, config), repeats)
    assert n_loop == n_vec, (n_loop, n_vec)
    np.testing.assert_allclose(v_vec, v_loop, rtol=0, atol=1e-9)
    np.testing.assert_allclose(d_vec, d_loop, rtol=0, atol=1e-9)
    k = 50
    big = _tile(obs, k)
    t_big, (_, _, n_big) = _timed(
        lambda: vector_states_and_velocity(big, eph, rx, config), max(3, repeats // 10)
    )
    print(
        f"ESBC00DNK hour: {obs.n_epochs} epochs x {obs.prn.size} GPS columns, {n_vec} satellite states "
        "(states at reception + Doppler velocity with exclusion)"
    )
    print(f"  scalar loop baseline : {t_loop * 1e3:9.2f} ms/hour  {n_loop / t_loop:12,.0f} sat-states/s")
    print(
        f"  vectorised (1 hour)  : {t_vec * 1e3:9.2f} ms/hour  {n_vec / t_vec:12,.0f} sat-states/s"
        f"  speed-up {t_loop / t_vec:6.1f}x"
    )
    print(
        f"  vectorised ({k} hours): {t_big * 1e3:9.2f} ms/batch {n_big / t_big:12,.0f} sat-states/s"
        f"  speed-up {(n_big / t_big) / (n_loop / t_loop):6.1f}x"
    )
    print(f"  results agree: |v_vec - v_loop| max {np.nanmax(np.abs(v_vec - v_loop)):.1e} m/s")


def _synthetic_20hz(n_epochs: int, n_sats: int, seed: int) -> GnssObservations:
    rng = np.random.default_rng(seed)
    t0 = 2111 * 604800.0 + 4 * 86400.0  # 2020-06-25 00:00 GPST
    t = t0 + 0.05 * np.arange(n_epochs)
    shape = (n_epochs, n_sats)
    pr = rng.uniform(2.0e7, 2.6e7, n_sats) + rng.uniform(-800.0, 800.0, n_sats) * (t - t0)[:, None]
    dop = np.broadcast_to(rng.uniform(-4000.0, 4000.0, n_sats), shape) + rng.normal(0.0, 0.5, shape)
    cn0 = np.broadcast_to(rng.uniform(28.0, 50.0, n_sats), shape) + rng.normal(0.0, 1.0, shape)
    gone = rng.random(shape) < 0.03  # brief outages
    return GnssObservations(
        t_gps_s=t,
        prn=np.sort(rng.choice(np.arange(1, 33), n_sats, replace=False)),
        pseudorange_m=np.where(gone, np.nan, pr),
        doppler_hz=np.where(gone, np.nan, dop),
        cn0_dbhz=np.where(gone, np.nan, cn0),
    )


def bench_load(full_georinex: bool) -> None:
    import georinex

    with tempfile.TemporaryDirectory() as tmp:
        obs = _synthetic_20hz(12_000, 10, seed=1)
        path = Path(tmp) / "obs_20hz.rnx"
        t0 = time.perf_counter()
        write_obs(path, obs, marker_name="SIM", moving=True)
        t_write = time.perf_counter() - t0
        t0 = time.perf_counter()
        first = read_obs(path)
        t_first = time.perf_counter() - t0
        t_cached, cached = _timed(lambda: read_obs(path), 5)
        t_fast, _ = _timed(lambda: read_obs(path, use_cache=False), 3)
        np.testing.assert_array_equal(cached.doppler_hz, first.doppler_hz)
        n_sub = 12_000 if full_georinex else 1_200
        sub = path if full_georinex else Path(tmp) / "obs_20hz_subset.rnx"
        if not full_georinex:
            head = dataclasses.replace(
                obs,
                t_gps_s=obs.t_gps_s[:n_sub],
                pseudorange_m=obs.pseudorange_m[:n_sub],
                doppler_hz=obs.doppler_hz[:n_sub],
                cn0_dbhz=obs.cn0_dbhz[:n_sub],
            )
            write_obs(sub, head, marker_name="SIM", moving=True)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ds = georinex.load(sub, use="G", meas=["C1C", "D1C", "S1C"])
        t_geo = time.perf_counter() - t0
        np.testing.assert_allclose(ds["D1C"].values, first.doppler_hz[:n_sub], rtol=0, atol=0)
        size_mb = path.stat().st_size / 1e6
        print(
            f"10 min at 20 Hz: {obs.n_epochs} epochs x {obs.prn.size} satellites, {size_mb:.1f} MB RINEX 3.04"
        )
        print(f"  write (rinex_write.write_obs)      : {t_write:7.3f} s")
        print(f"  first load (fast reader + store)   : {t_first:7.3f} s")
        print(f"  cached load (hash + npz)           : {t_cached:7.3f} s")
        print(f"  fast reader, no cache              : {t_fast:7.3f} s")
        scale = 12_000 / n_sub
        what = "whole file" if full_georinex else f"{n_sub} epochs, x{scale:.0f} extrapolated"
        print(
            f"  georinex ({what}) : {t_geo * scale:7.3f} s  ({t_geo / n_sub * 1e3:.2f} ms/epoch; "
            f"fast reader {t_geo * scale / t_fast:.0f}x faster, cache {t_geo * scale / t_cached:.0f}x)"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30, help="timed runs of the vectorised hour")
    parser.add_argument("--full-georinex", action="store_true", help="run georinex on all 12,000 epochs")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as cache:
        os.environ["DR_FG_CACHE_DIR"] = cache  # measure a cold cache, leave the user's alone
        bench_core(args.repeats)
        bench_load(args.full_georinex)


if __name__ == "__main__":
    main()
