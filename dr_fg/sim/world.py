"""The simulator's 3-D world: building prisms beside a road, in the local ENU frame.

The ground is the plane u = 0 at road level. A building is a vertical prism over a convex quadrilateral
footprint (corners counter-clockwise seen from above) from the ground to its height. Its four walls are
the :class:`Facades` that the camera renderer textures; the GNSS ray tracer uses the prisms directly.
:func:`lay_buildings_along` fills both sides of a route with rectangular blocks that keep clear of the
carriageway.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from dr_fg.errors import DataError

_RESAMPLE_STEP_M = 0.5
"""Spacing of the route samples that blocks are checked against, metres."""

_CORNER_WINDOW_M = 15.0
"""Half-window over which the heading change is measured to find street corners, metres."""

_CORNER_TURN_RAD = np.radians(40.0)
"""Heading change over the corner window above which the route is taken to turn at a corner."""

_MAX_SPLITS = 3
"""How often a block that cannot be placed is halved before it is left out."""


def _check_finite(name: str, a: np.ndarray) -> None:
    if not np.all(np.isfinite(a)):
        raise DataError(f"{name} contains NaN or inf")


@dataclass(frozen=True)
class Buildings:
    """Building prisms standing on the ground plane (ENU u = 0).

    Attributes
    ----------
    footprint_enu_m
        (N, 4, 2) east/north corners of each convex footprint, counter-clockwise seen from above, m.
    height_m
        (N,) roof height above the ground, m (> 0).
    seed_id
        (N,) int, one texture seed per building (gives each building its own look).
    """

    footprint_enu_m: np.ndarray
    height_m: np.ndarray
    seed_id: np.ndarray

    def __len__(self) -> int:
        return int(np.shape(self.footprint_enu_m)[0])

    def check(self) -> None:
        """Raise :class:`~dr_fg.errors.DataError` on bad shapes, non-finite values, non-positive
        heights, or footprints that are not convex and counter-clockwise."""
        fp, h, sid = (np.asarray(a) for a in (self.footprint_enu_m, self.height_m, self.seed_id))
        if fp.ndim != 3 or fp.shape[1:] != (4, 2):
            raise DataError(f"Buildings.footprint_enu_m must have shape (N, 4, 2), got {fp.shape}")
        n = fp.shape[0]
        if h.shape != (n,):
            raise DataError(f"Buildings.height_m must have shape ({n},), got {h.shape}")
        if sid.shape != (n,) or not np.issubdtype(sid.dtype, np.integer):
            raise DataError(
                f"Buildings.seed_id must be an integer array of shape ({n},), got {sid.dtype} {sid.shape}"
            )
        _check_finite("Buildings.footprint_enu_m", fp)
        _check_finite("Buildings.height_m", h)
        bad = np.flatnonzero(h <= 0)
        if bad.size:
            raise DataError(f"building {bad[0]} has non-positive height {float(h[bad[0]])!r} m")
        edge = np.roll(fp, -1, axis=1) - fp
        nxt = np.roll(edge, -1, axis=1)
        turn = edge[:, :, 0] * nxt[:, :, 1] - edge[:, :, 1] * nxt[:, :, 0]
        bad = np.flatnonzero(~np.all(turn > 0, axis=1))
        if bad.size:
            raise DataError(
                f"building {bad[0]} footprint is not convex and counter-clockwise seen from "
                f"above: {fp[bad[0]].tolist()}"
            )


@dataclass(frozen=True)
class Facades:
    """The vertical walls of the buildings, four per building, ground to roof.

    Attributes
    ----------
    corners_enu_m
        (F, 4, 3) bottom-left, bottom-right, top-right, top-left corner seen from outside, ENU m.
    normal_enu
        (F, 3) outward unit normal (horizontal).
    origin_enu_m
        (F, 3) the bottom-left corner, origin of the facade's (u, v) coordinates, ENU m.
    u_axis
        (F, 3) horizontal unit vector along the wall, left to right seen from outside; v is ENU up.
    width_m, height_m
        (F,) wall extent along u and v, m.
    building_index
        (F,) index of the building each wall belongs to.
    """

    corners_enu_m: np.ndarray
    normal_enu: np.ndarray
    origin_enu_m: np.ndarray
    u_axis: np.ndarray
    width_m: np.ndarray
    height_m: np.ndarray
    building_index: np.ndarray

    def __len__(self) -> int:
        return int(np.shape(self.corners_enu_m)[0])

    def check(self) -> None:
        """Raise :class:`~dr_fg.errors.DataError` on bad shapes, non-finite values or empty walls."""
        f = len(self)
        shapes = {
            "corners_enu_m": (f, 4, 3),
            "normal_enu": (f, 3),
            "origin_enu_m": (f, 3),
            "u_axis": (f, 3),
            "width_m": (f,),
            "height_m": (f,),
            "building_index": (f,),
        }
        for name, shape in shapes.items():
            a = np.asarray(getattr(self, name))
            if a.shape != shape:
                raise DataError(f"Facades.{name} must have shape {shape}, got {a.shape}")
            _check_finite(f"Facades.{name}", a)
        if np.any(self.width_m <= 0) or np.any(self.height_m <= 0):
            raise DataError("Facades have a wall of non-positive width or height")


@dataclass(frozen=True)
class Road:
    """The carriageway: a centreline polyline on the ground with a width at each vertex.

    Attributes
    ----------
    centreline_enu_m
        (M, 2) east/north vertices, m, M >= 2, consecutive vertices distinct.
    width_m
        (M,) full carriageway width at each vertex, m (> 0).
    """

    centreline_enu_m: np.ndarray
    width_m: np.ndarray

    def check(self) -> None:
        """Raise :class:`~dr_fg.errors.DataError` on bad shapes, non-finite values, non-positive
        widths or repeated vertices."""
        c, w = np.asarray(self.centreline_enu_m), np.asarray(self.width_m)
        if c.ndim != 2 or c.shape[1] != 2 or c.shape[0] < 2:
            raise DataError(f"Road.centreline_enu_m must have shape (M >= 2, 2), got {c.shape}")
        if w.shape != (c.shape[0],):
            raise DataError(f"Road.width_m must have shape ({c.shape[0]},), got {w.shape}")
        _check_finite("Road.centreline_enu_m", c)
        _check_finite("Road.width_m", w)
        bad = np.flatnonzero(w <= 0)
        if bad.size:
            raise DataError(f"road vertex {bad[0]} has non-positive width {float(w[bad[0]])!r} m")
        bad = np.flatnonzero(np.linalg.norm(np.diff(c, axis=0), axis=1) <= 0)
        if bad.size:
            raise DataError(f"road vertices {bad[0]} and {bad[0] + 1} coincide")


@dataclass(frozen=True)
class World:
    """Everything static the simulated sensors see: buildings and the road."""

    buildings: Buildings
    road: Road

    def check(self) -> None:
        """Check the buildings and the road (see their ``check``)."""
        self.buildings.check()
        self.road.check()


def facades(b: Buildings) -> Facades:
    """The four vertical walls of every building prism.

    Wall i of a building runs from footprint corner i to corner i + 1; with counter-clockwise footprints
    that is left to right seen from outside, and the outward normal is the edge direction turned
    clockwise.

    Parameters
    ----------
    b
        Buildings with counter-clockwise footprints (ENU m).

    Returns
    -------
    Facades
        F = 4 N walls, ordered building by building.
    """
    fp = np.asarray(b.footprint_enu_m, dtype=float).reshape(-1, 2)
    n_b = len(b)
    start = fp
    end = np.roll(fp.reshape(n_b, 4, 2), -1, axis=1).reshape(-1, 2)
    edge = end - start
    width = np.linalg.norm(edge, axis=1)
    u2 = edge / width[:, None]
    height = np.repeat(np.asarray(b.height_m, dtype=float), 4)
    zeros = np.zeros(4 * n_b)
    u_axis = np.column_stack([u2, zeros])
    normal = np.column_stack([u2[:, 1], -u2[:, 0], zeros])
    bl = np.column_stack([start, zeros])
    br = np.column_stack([end, zeros])
    corners = np.stack([bl, br, br + np.outer(height, [0, 0, 1]), bl + np.outer(height, [0, 0, 1])], axis=1)
    return Facades(
        corners_enu_m=corners,
        normal_enu=normal,
        origin_enu_m=bl,
        u_axis=u_axis,
        width_m=width,
        height_m=height,
        building_index=np.repeat(np.arange(n_b), 4),
    )


def roof_polygons(b: Buildings) -> np.ndarray:
    """Roof corners (N, 4, 3), ENU m: each footprint lifted to its building's height."""
    fp = np.asarray(b.footprint_enu_m, dtype=float)
    h = np.broadcast_to(np.asarray(b.height_m, dtype=float)[:, None, None], fp.shape[:2] + (1,))
    return np.concatenate([fp, h], axis=2)


@dataclass(frozen=True)
class RouteSamples:
    """A road centreline resampled at even arc length.

    Attributes
    ----------
    s_m
        (K,) arc length from the first vertex, m.
    p_enu_m
        (K, 2) east/north position, m.
    tangent_enu
        (K, 2) unit direction of travel (of the segment the sample lies on).
    half_width_m
        (K,) half the carriageway width, m.
    """

    s_m: np.ndarray
    p_enu_m: np.ndarray
    tangent_enu: np.ndarray
    half_width_m: np.ndarray


def resample_road(road: Road, step_m: float) -> RouteSamples:
    """Samples of ``road`` every ``step_m`` metres of arc length (first and last vertex included).

    The tangent at arc length s is the direction from s - 1 m to s + 1 m (clamped to the ends), so that
    a densely sampled, slightly noisy trajectory still gives a steady direction.
    """
    c, w = np.asarray(road.centreline_enu_m, dtype=float), np.asarray(road.width_m, dtype=float)
    seg = np.linalg.norm(np.diff(c, axis=0), axis=1)
    s_vert = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.linspace(0.0, s_vert[-1], int(np.ceil(s_vert[-1] / step_m)) + 1)

    def at(s_m):
        return np.column_stack([np.interp(s_m, s_vert, c[:, k]) for k in range(2)])

    ahead, behind = at(np.minimum(s + 1.0, s_vert[-1])), at(np.maximum(s - 1.0, 0.0))
    d = ahead - behind
    return RouteSamples(
        s_m=s,
        p_enu_m=at(s),
        tangent_enu=d / np.linalg.norm(d, axis=1)[:, None],
        half_width_m=0.5 * np.interp(s, s_vert, w),
    )


def _corner_zones(smp: RouteSamples, margin_m: np.ndarray) -> np.ndarray:
    """Arc-length intervals (Z, 2) around sharp turns, where no block may stand (an intersection)."""
    d = np.diff(smp.p_enu_m, axis=0)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    s_mid = 0.5 * (smp.s_m[1:] + smp.s_m[:-1])
    s_end = smp.s_m[-1]
    ahead = np.interp(np.minimum(s_mid + _CORNER_WINDOW_M, s_end), s_mid, heading)
    behind = np.interp(np.maximum(s_mid - _CORNER_WINDOW_M, 0.0), s_mid, heading)
    sharp = np.abs(ahead - behind) > _CORNER_TURN_RAD
    if not sharp.any():
        return np.empty((0, 2))
    edges = np.diff(np.concatenate([[0], sharp.astype(int), [0]]))
    first, last = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    m = margin_m[first]
    # The sharp stretch is the turn widened by the window on both sides; its centre is the corner.
    centre = 0.5 * (s_mid[first] + s_mid[last])
    half = np.maximum(0.5 * (s_mid[last] - s_mid[first]) - _CORNER_WINDOW_M, 0.0) + m
    return np.column_stack([centre - half, centre + half])


def _block_intervals(
    s_total_m: float, zones: np.ndarray, length_range, gap_range, rng: np.random.Generator
) -> np.ndarray:
    """Arc-length intervals (B, 2) of blocks along one side, with gaps and none inside a corner zone."""
    out = []
    s = rng.uniform(0.0, gap_range[1])
    while s < s_total_m:
        inside = np.flatnonzero((zones[:, 0] <= s) & (s < zones[:, 1]))
        if inside.size:
            s = zones[inside[0], 1]
            continue
        end = min(s + rng.uniform(*length_range), s_total_m)
        ahead = zones[(zones[:, 0] > s) & (zones[:, 0] < end)]
        if ahead.size:
            end = ahead[:, 0].min()
        if end - s >= 0.5 * length_range[0]:
            out.append((s, end))
        s = end + rng.uniform(*gap_range)
    return np.array(out, dtype=float).reshape(-1, 2)


def _in_block_frame(p_m, clear_m, o, t, n, length):
    """Route samples in a block's frame: the offset y away from the street, and the clearance left over
    the block's span (the clearance disc cut at the block's ends; 0 where the disc misses the span)."""
    rel = p_m - o
    x, y = np.einsum("ij,ij->i", rel, t), np.einsum("ij,ij->i", rel, n)
    beyond = np.maximum(np.maximum(-x, x - length), 0.0)
    return y, np.sqrt(np.maximum(clear_m**2 - beyond**2, 0.0))


def _place(
    smp: RouteSamples,
    tree: cKDTree,
    clear_m: np.ndarray,
    iv: np.ndarray,
    side: np.ndarray,
    bounds: np.ndarray,
    depth_m: np.ndarray,
    depth_min_m: float,
):
    """Fit one rectangle per block interval against the whole route.

    The block's front runs along the chord of its interval, set back so that every route sample of the
    interval keeps its clearance. Every route sample near the block (the same street, a cross street, a
    later pass of the route) then either caps the block's depth or, if it reaches the front itself, makes
    the block infeasible.

    ``smp`` holds the samples of all streets one after the other, with arc lengths continuing from one
    street to the next; ``bounds`` (B, 2) is the first and last sample index of each block's street.

    Returns
    -------
    corners (B, 4, 2) counter-clockwise, feasible (B,) bool.
    """
    i0 = np.minimum(np.searchsorted(smp.s_m, iv[:, 0]), bounds[:, 1] - 1)
    i1 = np.maximum(np.searchsorted(smp.s_m, iv[:, 1], side="right") - 1, i0 + 1)
    o = smp.p_enu_m[i0]
    chord = smp.p_enu_m[i1] - o
    # A stretch whose ends (nearly) meet, as in a U-turn, has no direction to build along.
    length = np.maximum(np.linalg.norm(chord, axis=1), 1e-9)
    t = chord / length[:, None]
    n = side[:, None] * np.column_stack([-t[:, 1], t[:, 0]])

    # Set-back of the front from the local stretch of street, widened by the clearance on both ends
    # (contiguous sample ranges).
    pad = int(np.ceil(clear_m.max() / _RESAMPLE_STEP_M))
    j0, j1 = np.maximum(i0 - pad, bounds[:, 0]), np.minimum(i1 + pad, bounds[:, 1])
    counts = j1 - j0 + 1
    idx = np.repeat(j0, counts) + (np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts))
    blk = np.repeat(np.arange(len(iv)), counts)
    y, r = _in_block_frame(smp.p_enu_m[idx], clear_m[idx], o[blk], t[blk], n[blk], length[blk])
    front = np.full(len(iv), -np.inf)
    np.maximum.at(front, blk, np.where(r > 0, y + r, -np.inf))

    # Every route sample near the block (a cross street, a later pass of the route), as (block, sample)
    # pairs: it either caps the block's depth or, reaching the front itself, makes the block infeasible.
    centre = o + 0.5 * length[:, None] * t + (front + 0.5 * depth_m)[:, None] * n
    radius = np.hypot(0.5 * length, 0.5 * depth_m) + clear_m.max()
    near = tree.query_ball_point(centre, radius)
    blk = np.repeat(np.arange(len(iv)), [len(q) for q in near])
    idx = np.fromiter((j for q in near for j in q), dtype=int, count=blk.size)
    y, r = _in_block_frame(smp.p_enu_m[idx], clear_m[idx], o[blk], t[blk], n[blk], length[blk])
    reach = (r > 0) & (y + r > front[blk] + 1e-6)
    blocks_front = reach & (y - r < front[blk] + depth_min_m)
    feasible = length > 1.0
    feasible[blk[blocks_front]] = False
    cap = np.full(len(iv), np.inf)
    behind = reach & ~blocks_front
    np.minimum.at(cap, blk[behind], (y - r - front[blk])[behind])
    depth = np.minimum(depth_m, cap)

    a = o + front[:, None] * n
    b = a + length[:, None] * t
    corners = np.stack([a, b, b + depth[:, None] * n, a + depth[:, None] * n], axis=1)
    # With n on the right of the street direction the order above runs clockwise: reverse it.
    right = side < 0
    corners[right] = corners[right][:, ::-1]
    return corners, feasible


def _overlapping_pairs(corners: np.ndarray) -> np.ndarray:
    """Pairs (P, 2) of convex quads whose interiors overlap, by the separating-axis test."""
    centre = corners.mean(axis=1)
    radius = np.linalg.norm(corners - centre[:, None], axis=2).max(axis=1)
    pairs = np.array(sorted(cKDTree(centre).query_pairs(2.0 * radius.max())), dtype=int).reshape(-1, 2)
    if pairs.size == 0:
        return pairs
    i, j = pairs[:, 0], pairs[:, 1]
    pairs = pairs[np.linalg.norm(centre[i] - centre[j], axis=1) < radius[i] + radius[j]]
    i, j = pairs[:, 0], pairs[:, 1]
    separated = np.zeros(len(pairs), dtype=bool)
    for quad in (corners[i], corners[j]):
        edge = np.roll(quad, -1, axis=1) - quad
        axes = np.stack([-edge[..., 1], edge[..., 0]], axis=-1)  # (P, 4, 2)
        pa = np.einsum("pkd,pcd->pkc", axes, corners[i])
        pb = np.einsum("pkd,pcd->pkc", axes, corners[j])
        gap = np.maximum(pa.min(axis=2) - pb.max(axis=2), pb.min(axis=2) - pa.max(axis=2))
        separated |= np.any(gap >= -1e-6 * np.linalg.norm(axes, axis=2), axis=1)
    return pairs[~separated]


def _cross_streets(smp: RouteSamples, zones: np.ndarray, length_m: float) -> list[Road]:
    """Straight streets continuing the route through each sharp corner and beyond both of its ends.

    Lining them too gives a turning camera buildings to look at across the intersection.
    """
    out = []

    def street(start, direction, half_width):
        end = start + length_m * direction
        out.append(Road(np.stack([start, end]), np.full(2, 2.0 * half_width)))

    def at(s_m):
        k = int(np.clip(np.searchsorted(smp.s_m, s_m), 0, len(smp.s_m) - 1))
        return smp.p_enu_m[k], smp.tangent_enu[k], smp.half_width_m[k]

    for z0, z1 in zones:
        corner, _, hw = at(0.5 * (z0 + z1))
        street(corner, at(z0)[1], hw)
        street(corner, -at(z1)[1], hw)
    street(smp.p_enu_m[0], -smp.tangent_enu[0], smp.half_width_m[0])
    street(smp.p_enu_m[-1], smp.tangent_enu[-1], smp.half_width_m[-1])
    return out


def lay_buildings_along(
    centreline_enu_m: np.ndarray,
    *,
    street_width_m: float | np.ndarray,
    height_range_m: tuple[float, float],
    block_length_range_m: tuple[float, float],
    depth_range_m: tuple[float, float],
    gap_range_m: tuple[float, float],
    rng: np.random.Generator,
    sidewalk_m: float = 3.0,
    cross_street_m: float = 120.0,
) -> Buildings:
    """Rectangular building blocks along both sides of a route, clear of the carriageway.

    Each side of the route is cut into blocks of random length separated by random gaps (side streets);
    sharp turns get an intersection with no block. A block is a rectangle whose front follows the chord
    of its stretch of street, set back so that the whole route (including cross streets and any later pass
    of the route) keeps ``street_width_m / 2 + sidewalk_m`` of clearance from it. Straight cross streets
    through the sharp corners and beyond the ends are lined the same way. A block that cannot be
    placed is halved (up to three times) and otherwise left out; blocks that would overlap an earlier one
    are left out, so the result is a layout of non-overlapping prisms.

    Parameters
    ----------
    centreline_enu_m
        (M, 2) route vertices, east/north in m (any polyline: straight streets, 90 deg corners, a real
        trajectory).
    street_width_m
        Carriageway width, m: a scalar or one value per vertex (M,).
    height_range_m, block_length_range_m, depth_range_m, gap_range_m
        (min, max) of the uniform distributions of building height, block length along the street,
        block depth away from the street, and gap between blocks, all in m.
    rng
        Random generator (the layout is a pure function of its state and the arguments).
    sidewalk_m
        Extra clearance between the carriageway edge and the building fronts, m.
    cross_street_m
        Length of the straight streets, also lined with blocks, that continue the route through each
        sharp corner and beyond its two ends, m (0: none).

    Returns
    -------
    Buildings
        Checked buildings: along the route (left side, then right side), then along each cross street.
    """
    c = np.asarray(centreline_enu_m, dtype=float)
    if c.ndim != 2 or c.shape[1] != 2 or c.shape[0] < 2:
        raise DataError(f"centreline_enu_m must have shape (M >= 2, 2), got {c.shape}")
    w = np.broadcast_to(np.asarray(street_width_m, dtype=float), (c.shape[0],))
    for name, rg in (
        ("height_range_m", height_range_m),
        ("block_length_range_m", block_length_range_m),
        ("depth_range_m", depth_range_m),
        ("gap_range_m", gap_range_m),
    ):
        if len(rg) != 2 or not (0 < rg[0] <= rg[1]) or not np.all(np.isfinite(rg)):
            raise DataError(f"{name} must be (min, max) with 0 < min <= max, got {rg!r}")
    if not (sidewalk_m >= 0) or not (cross_street_m >= 0):
        raise DataError(f"sidewalk_m and cross_street_m must be >= 0, got {sidewalk_m!r}, {cross_street_m!r}")
    # Drop repeated vertices (a stopped vehicle's trajectory repeats its position).
    keep = np.concatenate([[True], np.linalg.norm(np.diff(c, axis=0), axis=1) > 1e-6])
    road = Road(c[keep], w[keep])
    road.check()
    route = resample_road(road, _RESAMPLE_STEP_M)
    zones = _corner_zones(route, route.half_width_m + sidewalk_m + 2.0)
    streets = [route]
    if cross_street_m > 0:
        streets += [resample_road(r, _RESAMPLE_STEP_M) for r in _cross_streets(route, zones, cross_street_m)]

    # All streets in one sample set, each street's arc length continuing 10 m after the previous one's.
    offsets = np.cumsum([0.0] + [st.s_m[-1] + 10.0 for st in streets[:-1]])
    firsts = np.cumsum([0] + [len(st.s_m) for st in streets[:-1]])
    ivs, sides, bounds = [], [], []
    for k, (st, offset, first) in enumerate(zip(streets, offsets, firsts, strict=True)):
        # A cross street starts inside the route's carriageway: keep its first stretch free.
        keep_free = zones if k == 0 else np.array([[-1.0, st.half_width_m[0] + sidewalk_m + 2.0]])
        for side in (1.0, -1.0):
            iv = _block_intervals(st.s_m[-1], keep_free, block_length_range_m, gap_range_m, rng) + offset
            ivs.append(iv)
            sides.append(np.full(len(iv), side))
            bounds.append(np.tile([first, first + len(st.s_m) - 1], (len(iv), 1)))
    smp = RouteSamples(
        s_m=np.concatenate([st.s_m + o for st, o in zip(streets, offsets, strict=True)]),
        p_enu_m=np.concatenate([st.p_enu_m for st in streets]),
        tangent_enu=np.concatenate([st.tangent_enu for st in streets]),
        half_width_m=np.concatenate([st.half_width_m for st in streets]),
    )
    clear = smp.half_width_m + sidewalk_m
    tree = cKDTree(smp.p_enu_m)
    iv, side, bounds = np.concatenate(ivs), np.concatenate(sides), np.concatenate(bounds)
    order = np.arange(len(iv))  # the block's rank, so that halves keep their place in the layout

    placed, placed_rank = [], []
    for attempt in range(_MAX_SPLITS + 1):
        if len(iv) == 0:
            break
        depth = rng.uniform(*depth_range_m, size=len(iv))
        corners, ok = _place(smp, tree, clear, iv, side, bounds, depth, depth_range_m[0])
        placed.append(corners[ok])
        placed_rank.append(order[ok])
        if attempt == _MAX_SPLITS:
            break
        iv, side, order, bounds = iv[~ok], side[~ok], order[~ok], bounds[~ok]
        # Halve each failed block, leaving the smallest gap between the halves.
        mid = 0.5 * (iv[:, 0] + iv[:, 1])
        g = 0.5 * gap_range_m[0]
        halves = np.concatenate([np.column_stack([iv[:, 0], mid - g]), np.column_stack([mid + g, iv[:, 1]])])
        side, order, bounds = np.tile(side, 2), np.tile(order, 2), np.tile(bounds, (2, 1))
        keep = halves[:, 1] - halves[:, 0] >= 0.5 * block_length_range_m[0]
        iv, side, order, bounds = halves[keep], side[keep], order[keep], bounds[keep]

    corners = np.concatenate(placed) if placed else np.empty((0, 4, 2))
    rank = np.concatenate(placed_rank) if placed_rank else np.empty(0, dtype=int)
    first = np.argsort(rank, kind="stable")
    corners = corners[first]
    # Keep blocks in route order; a block overlapping one kept before it is left out.
    dropped = np.zeros(len(corners), dtype=bool)
    for i, j in _overlapping_pairs(corners):
        if not dropped[min(i, j)]:
            dropped[max(i, j)] = True
    corners = corners[~dropped]
    b = Buildings(
        footprint_enu_m=corners,
        height_m=rng.uniform(*height_range_m, size=len(corners)),
        seed_id=rng.integers(0, 2**31 - 1, size=len(corners), dtype=np.int64),
    )
    b.check()
    return b
