"""Satellite signal paths through a street canyon: line of sight, a single specular reflection, or none.

Buildings are vertical prisms on the ground (ENU u = 0). Every signal path climbs (the satellites are
above the elevation mask, a mirrored direction keeps its elevation), and the antenna is outside every
building below its roof, so a path can only enter a prism through a wall: testing the walls (facades)
is enough, roofs never block. Satellites are far enough for plane waves: one direction per epoch and
satellite.

A blocked direct path is NLOS when some wall reflects the satellite specularly towards the antenna: the
satellite and the antenna are in front of the wall, the reflection point lies inside the wall, and both
legs (antenna to reflection point, reflection point to the satellite) are clear. Of several such walls
the one with the shortest extra path wins. Otherwise the satellite is blocked.

The work is vectorised over rays x walls. Per block of epochs and satellite, only the walls that the
block's rays can meet are tested: those in the corridor along the satellite's azimuth up to the distance
where the rays have climbed over the highest roof (and, for reflections, those around the antenna).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dr_fg.sim.route import segment_distance
from dr_fg.sim.world import Facades

PATH_BELOW_MASK = 0
PATH_LOS = 1
PATH_NLOS = 2
PATH_BLOCKED = 3
"""Path classes of an (epoch, satellite) pair."""

_EPOCHS_PER_BLOCK = 100
_PAIRS_PER_CHUNK = 2_000_000
_EPS_M = 1e-6
_CORRIDOR_MARGIN_M = 5.0
"""Widening of the corridor of walls tested along a block's rays (their azimuths differ slightly)."""


@dataclass(frozen=True)
class Paths:
    """Traced signal paths over epochs x satellites.

    Attributes
    ----------
    path_class : (E, S) int8, one of PATH_BELOW_MASK, PATH_LOS, PATH_NLOS, PATH_BLOCKED.
    reflector : (E, S) int, index of the reflecting facade for NLOS, else -1.
    excess_m : (E, S) extra length of the reflected path over the direct one (plane wave), m; 0 for LOS,
        NaN otherwise.
    """

    path_class: np.ndarray
    reflector: np.ndarray
    excess_m: np.ndarray


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", a, b)


def segments_blocked(
    start_m: np.ndarray,
    direction: np.ndarray,
    length_m: np.ndarray,
    walls: Facades,
    wall_index: np.ndarray,
    exclude: np.ndarray | None = None,
) -> np.ndarray:
    """Whether each segment ``start + t direction, 0 < t < length`` passes through one of the walls.

    Parameters
    ----------
    start_m
        (N, 3) segment starts, ENU m.
    direction
        (N, 3) unit directions.
    length_m
        (N,) segment lengths, m (``inf`` for a ray).
    walls
        All facades.
    wall_index
        (W,) indices of the facades to test.
    exclude
        (N,) index of a facade to ignore for each segment (the one it starts or ends on), or -1.

    Returns
    -------
    (N,) bool
    """
    n = start_m.shape[0]
    out = np.zeros(n, dtype=bool)
    if n == 0 or wall_index.size == 0:
        return out
    o, nrm, u = walls.origin_enu_m[wall_index], walls.normal_enu[wall_index], walls.u_axis[wall_index]
    w, h = walls.width_m[wall_index], walls.height_m[wall_index]
    on, ou = _dot(o, nrm), _dot(o, u)
    step = max(_PAIRS_PER_CHUNK // wall_index.size, 1)
    for a in range(0, n, step):
        p, d = start_m[a : a + step], direction[a : a + step]
        denom = d @ nrm.T
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (on - p @ nrm.T) / denom
        along = p @ u.T + t * (d @ u.T) - ou
        z = p[:, 2:3] + t * d[:, 2:3]
        hit = (
            (np.abs(denom) > 1e-12)
            & (t > _EPS_M)
            & (t < length_m[a : a + step, None] - _EPS_M)
            & (along >= 0.0)
            & (along <= w)
            & (z >= 0.0)
            & (z <= h)
        )
        if exclude is not None:
            hit &= wall_index[None, :] != exclude[a : a + step, None]
        out[a : a + step] = hit.any(axis=1)
    return out


def reflections(antenna_m: np.ndarray, direction: np.ndarray, walls: Facades, wall_index: np.ndarray):
    """Specular reflection candidates of plane waves arriving from ``direction`` at ``antenna_m``.

    Parameters
    ----------
    antenna_m
        (N, 3) antenna positions, ENU m.
    direction
        (N, 3) unit vectors from the antenna towards the satellite.
    walls, wall_index
        Facades and the indices of those to consider.

    Returns
    -------
    ray (K,) int, wall (K,) int (facade index), point_m (K, 3) reflection point, mirrored (K, 3) unit
    direction from the antenna to the reflection point, leg_m (K,) antenna-to-reflection distance,
    excess_m (K,) extra path length.
    """
    nrm, o = walls.normal_enu[wall_index], walls.origin_enu_m[wall_index]
    nd = direction @ nrm.T  # satellite in front: > 0
    front = antenna_m @ nrm.T - _dot(o, nrm)  # antenna in front: > 0
    ray, k = np.nonzero((nd > 1e-9) & (front > _EPS_M))
    wall = wall_index[k]
    n_k = walls.normal_enu[wall]
    mirrored = direction[ray] - 2.0 * nd[ray, k, None] * n_k
    leg = front[ray, k] / nd[ray, k]
    point = antenna_m[ray] + leg[:, None] * mirrored
    along = _dot(point - walls.origin_enu_m[wall], walls.u_axis[wall])
    inside = (
        (along >= 0.0)
        & (along <= walls.width_m[wall])
        & (point[:, 2] >= 0.0)
        & (point[:, 2] <= walls.height_m[wall])
    )
    excess = 2.0 * front[ray, k] * nd[ray, k]
    return ray[inside], wall[inside], point[inside], mirrored[inside], leg[inside], excess[inside]


def _walls_near(
    walls: Facades,
    centre_m: np.ndarray,
    radius_m: float,
    heading: np.ndarray | None = None,
    length_m: float = 0.0,
) -> np.ndarray:
    """Facades within ``radius_m`` (horizontally) of the point ``centre_m``, or of the horizontal segment
    from it along the unit ``heading`` (2,) for ``length_m``."""
    end = centre_m[:2] if heading is None else centre_m[:2] + length_m * heading
    d = segment_distance(centre_m[:2], end, walls.corners_enu_m[:, 0, :2], walls.corners_enu_m[:, 1, :2])
    return np.flatnonzero(d <= radius_m)


def _first_clear_reflection(
    cand, antenna_m, direction, walls, centre_m, radius_m, corridor_m, heading, reach_m
):
    """Per ray, the reflection candidate with the shortest extra path whose two legs are clear.

    Candidates are tried in order of extra path (the best of every ray first, then the next best of the
    rays still unresolved), so most rays need one leg test.

    Returns
    -------
    ray (R,), wall (R,), excess_m (R,) of the rays that have a clear reflection.
    """
    ray, wall, point, mirrored, leg, extra = cand
    order = np.lexsort((extra, ray))
    ray, wall, point, mirrored, leg, extra = (x[order] for x in (ray, wall, point, mirrored, leg, extra))
    first_of_ray = np.concatenate([[True], np.diff(ray) != 0]) if ray.size else np.zeros(0, dtype=bool)
    group_start = np.maximum.accumulate(np.where(first_of_ray, np.arange(ray.size), 0))
    rank = np.arange(ray.size) - group_start
    resolved = np.zeros(antenna_m.shape[0], dtype=bool)
    chosen = np.zeros(ray.size, dtype=bool)
    for r in range(int(rank.max(initial=-1)) + 1):
        try_now = np.flatnonzero((rank == r) & ~resolved[ray])
        if try_now.size == 0:
            break
        leg_h = float(np.max(leg[try_now] * np.hypot(mirrored[try_now, 0], mirrored[try_now, 1])))
        ok = ~segments_blocked(
            antenna_m[ray[try_now]],
            mirrored[try_now],
            leg[try_now],
            walls,
            _walls_near(walls, centre_m, radius_m + leg_h),
            exclude=wall[try_now],
        )
        # The second leg climbs from the reflection point along the satellite's direction.
        rest = try_now[ok]
        ok[ok] = ~segments_blocked(
            point[rest],
            direction[ray[rest]],
            np.full(rest.size, np.inf),
            walls,
            _walls_near(walls, centre_m, corridor_m + leg_h, heading, reach_m),
            exclude=wall[rest],
        )
        chosen[try_now[ok]] = True
        resolved[ray[try_now[ok]]] = True
    return ray[chosen], wall[chosen], extra[chosen]


def trace_paths(
    antenna_m: np.ndarray, direction: np.ndarray, above_mask: np.ndarray, walls: Facades | None
) -> Paths:
    """Classify every (epoch, satellite) path as LOS, NLOS (with its reflector) or blocked.

    Parameters
    ----------
    antenna_m
        (E, 3) antenna positions in the buildings' frame (ENU, ground at u = 0), m.
    direction
        (E, S, 3) unit vectors from the antenna towards each satellite (ENU).
    above_mask
        (E, S) bool, the satellites to trace (above the elevation mask, with an ephemeris).
    walls
        The building facades, or None for open sky.

    Returns
    -------
    Paths
    """
    e_n, s_n = above_mask.shape
    path_class = np.where(above_mask, PATH_LOS, PATH_BELOW_MASK).astype(np.int8)
    reflector = np.full((e_n, s_n), -1, dtype=np.int64)
    excess = np.where(above_mask, 0.0, np.nan)
    if walls is None or len(walls) == 0:
        return Paths(path_class, reflector, excess)
    for e0 in range(0, e_n, _EPOCHS_PER_BLOCK):
        block = slice(e0, min(e0 + _EPOCHS_PER_BLOCK, e_n))
        a_blk = antenna_m[block]
        lo, hi = a_blk[:, :2].min(axis=0), a_blk[:, :2].max(axis=0)
        centre = np.concatenate([0.5 * (lo + hi), [0.0]])
        radius = 0.5 * float(np.linalg.norm(hi - lo))
        z_min = float(a_blk[:, 2].min())
        h_max = float(walls.height_m.max())
        for s in range(s_n):
            rows = np.flatnonzero(above_mask[block, s])
            if rows.size == 0:
                continue
            a, d = a_blk[rows], direction[block, s][rows]
            horizontal = np.hypot(d[:, 0], d[:, 1])
            tan_el = max(float(np.min(d[:, 2] / horizontal)), 1e-3)
            # Beyond this horizontal distance every ray of the block has climbed over every roof.
            reach = max(h_max - z_min, 0.0) / tan_el
            heading = np.mean(d[:, :2] / horizontal[:, None], axis=0)
            heading /= np.linalg.norm(heading)
            # The rays of a block fan out by the satellite's motion over the block: a few metres.
            corridor = radius + _CORRIDOR_MARGIN_M
            ahead = _walls_near(walls, centre, corridor, heading, reach)
            blocked = segments_blocked(a, d, np.full(rows.size, np.inf), walls, ahead)
            if not blocked.any():
                continue
            b_rows = np.flatnonzero(blocked)
            epochs = e0 + rows[b_rows]
            path_class[epochs, s] = PATH_BLOCKED
            excess[epochs, s] = np.nan
            around = _walls_near(walls, centre, radius + reach)
            cand = reflections(a[b_rows], d[b_rows], walls, around)
            ray, wall, extra = _first_clear_reflection(
                cand, a[b_rows], d[b_rows], walls, centre, radius, corridor, heading, reach
            )
            hit = epochs[ray]
            path_class[hit, s] = PATH_NLOS
            reflector[hit, s] = wall
            excess[hit, s] = extra
    return Paths(path_class, reflector, excess)
