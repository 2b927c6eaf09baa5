"""The nominal GPS constellation as broadcast ephemerides.

The slot geometry is the baseline 24-slot table of the GPS SPS Performance Standard (RAAN and argument of
latitude per slot, Greenwich hour angle 18h36m14.4s at the table's epoch), with the three expandable slots
B1, D2 and F2 split into their fore/aft pairs (27 slots) and one spare in the widest gap of planes A, C, E
and F (31 satellites). The expanded-slot angles are as remembered from the 2008 edition and may differ
from it by a few degrees; the spares are placed by this module. The geometry is anchored at 00:00 GPST of
the chosen day (the table's epoch is not propagated over the decades), so a day's sky is a realistic GPS
sky, not a replay of a real date.

Orbits are Keplerian: a = 26,559.7 km, i = 55 deg, small eccentricities, nodal regression from J2, no
harmonic corrections. Each satellite has a small clock offset, rate and group delay. Records are issued
every 2 h, each a 4 h fit, so the broadcast model *is* the true orbit.
"""

from __future__ import annotations

import numpy as np

from dr_fg.constants import GM_M3PS2, OMEGA_E_RADPS, SECONDS_PER_WEEK
from dr_fg.gnss.time import gps_seconds
from dr_fg.io.containers import Ephemerides

SEMI_MAJOR_AXIS_M = 26_559_700.0
INCLINATION_DEG = 55.0
GREENWICH_HOUR_ANGLE_DEG = (18.0 + 36.0 / 60.0 + 14.4 / 3600.0) * 15.0
"""Greenwich hour angle at the slot table's epoch; used at 00:00 GPST of the anchoring day."""

NOMINAL_DAY = (2024, 3, 4)
"""GPST calendar day of the packaged nominal navigation file (``dr_fg/data/gps_nominal.rnx``)."""
RECORD_SPACING_S = 7200.0
"""Time between two ephemeris records of one satellite, s."""

_J2 = 1.08262668e-3
_EARTH_RADIUS_M = 6_378_137.0
_ELEMENT_SEED = 1993
"""Seed of the fixed per-satellite eccentricity, perigee and clock draws (the same for every day)."""

# (slot, RAAN deg, argument of latitude deg) at the table's epoch.
_BASELINE_SLOTS = (
    ("A1", 272.847, 268.126),
    ("A2", 272.847, 161.786),
    ("A3", 272.847, 11.676),
    ("A4", 272.847, 41.806),
    ("B1", 332.847, 80.956),
    ("B2", 332.847, 173.336),
    ("B3", 332.847, 309.976),
    ("B4", 332.847, 204.376),
    ("C1", 32.847, 111.876),
    ("C2", 32.847, 11.796),
    ("C3", 32.847, 339.666),
    ("C4", 32.847, 241.556),
    ("D1", 92.847, 135.226),
    ("D2", 92.847, 265.446),
    ("D3", 92.847, 35.156),
    ("D4", 92.847, 167.356),
    ("E1", 152.847, 197.046),
    ("E2", 152.847, 302.596),
    ("E3", 152.847, 66.066),
    ("E4", 152.847, 333.686),
    ("F1", 212.847, 238.886),
    ("F2", 212.847, 345.226),
    ("F3", 212.847, 105.206),
    ("F4", 212.847, 135.346),
)
_EXPANDED_SLOTS = {
    "B1": (("B1F", 94.916), ("B1A", 66.356)),
    "D2": (("D2F", 282.676), ("D2A", 257.976)),
    "F2": (("F2F", 0.456), ("F2A", 334.016)),
}
_SPARE_PLANES = ("A", "C", "E", "F")


def nominal_slots() -> tuple[tuple[str, float, float], ...]:
    """The 31 slots: (name, RAAN deg, argument of latitude deg), PRN = position + 1.

    Returns
    -------
    tuple
        27 expanded-constellation slots in table order, then one spare per plane of
        :data:`_SPARE_PLANES`, placed mid-way in that plane's widest gap of argument of latitude.
    """
    slots: list[tuple[str, float, float]] = []
    for name, raan, lat in _BASELINE_SLOTS:
        if name in _EXPANDED_SLOTS:
            slots.extend((sub, raan, sub_lat) for sub, sub_lat in _EXPANDED_SLOTS[name])
        else:
            slots.append((name, raan, lat))
    for plane in _SPARE_PLANES:
        in_plane = [s for s in slots if s[0].startswith(plane)]
        lats = np.sort([s[2] for s in in_plane])
        gaps = np.diff(np.concatenate([lats, [lats[0] + 360.0]]))
        k = int(np.argmax(gaps))
        slots.append((f"{plane}S", in_plane[0][1], float((lats[k] + 0.5 * gaps[k]) % 360.0)))
    return tuple(slots)


def nodal_regression_radps(a_m: float = SEMI_MAJOR_AXIS_M, inc_deg: float = INCLINATION_DEG) -> float:
    """Secular J2 regression of the ascending node, rad/s (about -7.9e-9 for GPS orbits)."""
    n = np.sqrt(GM_M3PS2 / a_m**3)
    return float(-1.5 * _J2 * n * (_EARTH_RADIUS_M / a_m) ** 2 * np.cos(np.radians(inc_deg)))


def day_start_gps_s(year: int, month: int, day: int) -> float:
    """00:00:00 GPST of a calendar day, GPS seconds."""
    return float(gps_seconds(year, month, day, 0, 0, 0.0))


def nominal_ephemerides(anchor_gps_s: float, first_toe_gps_s: float, n_records: int) -> Ephemerides:
    """Broadcast records of the nominal constellation.

    Parameters
    ----------
    anchor_gps_s
        GPS time at which the slot table's geometry holds (00:00 GPST of a day), s.
    first_toe_gps_s
        Reference time of the first record of every satellite, GPS seconds.
    n_records
        Records per satellite, :data:`RECORD_SPACING_S` apart.

    Returns
    -------
    Ephemerides
        ``31 * n_records`` healthy records, ordered by time then PRN.
    """
    slots = nominal_slots()
    n_sat = len(slots)
    rng = np.random.default_rng(_ELEMENT_SEED)
    ecc = rng.uniform(0.001, 0.012, n_sat)
    perigee = rng.uniform(-np.pi, np.pi, n_sat)
    af0_anchor = rng.uniform(-3e-4, 3e-4, n_sat)
    af1 = rng.uniform(-5e-12, 5e-12, n_sat)
    tgd = rng.uniform(-1.2e-8, 2e-9, n_sat)

    raan = np.radians([s[1] for s in slots])
    arg_lat = np.radians([s[2] for s in slots])
    n_motion = np.sqrt(GM_M3PS2 / SEMI_MAJOR_AXIS_M**3)
    omega_dot = nodal_regression_radps()
    gha = np.radians(GREENWICH_HOUR_ANGLE_DEG)

    toe = first_toe_gps_s + RECORD_SPACING_S * np.arange(n_records)
    toe_g, slot = (a.ravel() for a in np.meshgrid(toe, np.arange(n_sat), indexing="ij"))
    dt = toe_g - anchor_gps_s
    # Longitude of the node at toe (inertial node minus Greenwich angle), then the broadcast Omega0,
    # which refers it back to the start of the GPS week: Omega(t) = Omega0 + (Omega_dot - w_e) tk - w_e toe.
    node_lon = raan[slot] + omega_dot * dt - (gha + OMEGA_E_RADPS * dt)
    toe_sow = toe_g - np.floor(toe_g / SECONDS_PER_WEEK) * SECONDS_PER_WEEK
    omega0 = _wrap(node_lon + OMEGA_E_RADPS * toe_sow)
    m0 = _wrap(arg_lat[slot] + n_motion * dt - perigee[slot])
    zeros = np.zeros(toe_g.size)
    return Ephemerides(
        prn=slot.astype(np.int64) + 1,
        toc_s=toe_g.copy(),
        af0_s=af0_anchor[slot] + af1[slot] * dt,
        af1=af1[slot],
        af2_per_s=zeros.copy(),
        toe_s=toe_g,
        sqrt_a_sqrtm=np.full(toe_g.size, np.sqrt(SEMI_MAJOR_AXIS_M)),
        e=ecc[slot],
        i0_rad=np.full(toe_g.size, np.radians(INCLINATION_DEG)),
        omega0_rad=omega0,
        omega_rad=perigee[slot],
        m0_rad=m0,
        delta_n_radps=zeros.copy(),
        idot_radps=zeros.copy(),
        omega_dot_radps=np.full(toe_g.size, omega_dot),
        cuc_rad=zeros.copy(),
        cus_rad=zeros.copy(),
        crc_m=zeros.copy(),
        crs_m=zeros.copy(),
        cic_rad=zeros.copy(),
        cis_rad=zeros.copy(),
        tgd_s=tgd[slot],
        health=np.zeros(toe_g.size, dtype=np.int64),
        iode=(np.repeat(np.arange(n_records), n_sat) % 256).astype(np.int64),
    )


def nominal_day_ephemerides(year: int, month: int, day: int) -> Ephemerides:
    """The nominal constellation over one GPST day: records at 00:00, 02:00, ..., 24:00 (13 per satellite),
    anchored at 00:00 of that day."""
    start = day_start_gps_s(year, month, day)
    return nominal_ephemerides(start, start, 13)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi
