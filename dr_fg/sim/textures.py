"""Procedural grey-level textures fixed in world coordinates: building facades and ground tiles.

Each texture is a pure function of the world seed and the geometry it covers, so a point of the world
looks the same in every frame, and a texture that is dropped from a cache and rebuilt is identical.
Facade textures are windows on a floor grid with frames, curtains, lit and reflecting panes, a sign band
over the ground floor and a parapet, with weathering and grain; every pane differs from its neighbours,
which keeps feature trackers from locking onto the wrong window. Ground tiles are asphalt with lane
markings and crosswalks on the carriageway, a kerb, and paving slabs beyond.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial import cKDTree

from dr_fg.sim.world import RouteSamples

SUN_DIRECTION_ENU = np.array([0.5, -0.6, 0.62]) / np.linalg.norm([0.5, -0.6, 0.62])
"""Unit vector towards the sun (south-east, about 38 deg up): walls facing it are lit brighter."""

SKY_ZENITH = 150.0
SKY_HORIZON = 215.0
"""Sky brightness (grey level) straight up and at the horizon."""

FAR_GROUND = 118.0
"""Brightness of the ground beyond the textured tiles."""

ASPHALT = 88.0
PAVEMENT = 148.0
MARKING = 222.0
"""Mean grey levels of the road surface, the pavement and the lane paint."""

_GRAIN_SIZE = 256
"""Side of the facade grain tile, texels."""

_GROUND_GRAIN_SIZES = (256, 211)
"""Sides of the two ground grain tiles, texels: co-prime, so that their sum repeats only every 54016."""

_LATTICE_M = 2.0
"""Spacing of the world-fixed lattice of the ground's low-frequency shading, m."""


def _rng(*key: int) -> np.random.Generator:
    return np.random.default_rng([int(k) & 0xFFFFFFFF for k in key])


def grain_tile(world_seed: int, size: int = _GRAIN_SIZE, salt: int = 0) -> np.ndarray:
    """Fine, slightly blurred zero-mean grain (size, size) float32 that tiles seamlessly, grey levels
    (std about 7)."""
    g = _rng(world_seed, 0x6A41, salt).standard_normal((size, size)).astype(np.float32)
    # Blur a periodically padded copy so that the tile repeats without seams.
    g = cv2.GaussianBlur(np.pad(g, 2, mode="wrap"), (3, 3), 0.8)[2:-2, 2:-2]
    return g * np.float32(14.0)


def _tiled(tile: np.ndarray, rows: int, cols: int, rng: np.random.Generator) -> np.ndarray:
    """``tile`` repeated over (rows, cols), starting at a random offset."""
    n = tile.shape[0]
    dy, dx = rng.integers(0, n, size=2)
    reps = (-(-(rows + dy) // n), -(-(cols + dx) // n))
    return np.tile(tile, reps)[dy : dy + rows, dx : dx + cols]


def _tiled_at(tile: np.ndarray, row0: int, col0: int, rows: int, cols: int) -> np.ndarray:
    """``tile`` repeated over the whole plane, cut out at (row0, col0) with size (rows, cols)."""
    n = tile.shape[0]
    dy, dx = row0 % n, col0 % n
    reps = (-(-(rows + dy) // n), -(-(cols + dx) // n))
    return np.tile(tile, reps)[dy : dy + rows, dx : dx + cols]


def _hash_uniform(i: np.ndarray, j: np.ndarray, seed: int) -> np.ndarray:
    """Uniform [0, 1) values that depend only on the integer lattice coordinates and the seed."""
    with np.errstate(over="ignore"):
        x = (
            i.astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)
            ^ j.astype(np.uint64) * np.uint64(0xC2B2AE3D27D4EB4F)
            ^ np.uint64(seed & 0xFFFFFFFF) * np.uint64(0x165667B19E3779F9)
        )
        x ^= x >> np.uint64(31)
        x *= np.uint64(0xBF58476D1CE4E5B9)
        x ^= x >> np.uint64(27)
        x *= np.uint64(0x94D049BB133111EB)
        x ^= x >> np.uint64(31)
    return (x >> np.uint64(11)).astype(np.float64) / float(2**53)


def _smooth_field(rows: int, cols: int, cell_px: float, amplitude: float, rng: np.random.Generator):
    """Low-frequency random field (rows, cols) float32 of about ``amplitude`` std, features ~cell_px."""
    small = rng.standard_normal((max(2, int(rows / cell_px) + 2), max(2, int(cols / cell_px) + 2)))
    return cv2.resize(
        small.astype(np.float32) * np.float32(amplitude), (cols, rows), interpolation=cv2.INTER_CUBIC
    )


def _irregular_cells(
    x_m: np.ndarray, length_m: float, mean_m: float, joint_m: float, rng: np.random.Generator
):
    """Cells of random size (mean_m +- 30 %) along [0, length_m]: cell index of each coordinate, and
    whether it lies on a joint (within joint_m after a cell's start)."""
    sizes = mean_m * rng.uniform(0.7, 1.3, int(length_m / (0.7 * mean_m)) + 2)
    starts = np.concatenate([[0.0], np.cumsum(sizes)])
    k = np.searchsorted(starts, x_m, side="right") - 1
    return k, x_m - starts[k] < joint_m


def facade_shading(normal_enu: np.ndarray) -> float:
    """Brightness factor of a wall with outward unit normal ``normal_enu`` (sun-facing walls brighter)."""
    return float(0.72 + 0.38 * max(0.0, float(np.dot(normal_enu, SUN_DIRECTION_ENU))))


def facade_texture(
    width_m: float,
    height_m: float,
    normal_enu: np.ndarray,
    *,
    building_seed: int,
    wall: int,
    world_seed: int,
    shape: tuple[int, int],
    grain: np.ndarray,
) -> np.ndarray:
    """Texture of one facade, row 0 at the roof, column 0 at the wall's left end seen from outside.

    Parameters
    ----------
    width_m, height_m
        Wall extent, m.
    normal_enu
        Outward unit normal (ENU), for the sun shading.
    building_seed
        The building's ``seed_id``: its style (colour, floor height, window grid) derives from it.
    wall
        Wall number within the building (0..3): the panes' randomness derives from it.
    world_seed
        Seed of the whole world.
    shape
        (rows, cols) of the texture: the wall's height and width in texels.
    grain
        Shared grain tile from :func:`grain_tile`.

    Returns
    -------
    np.ndarray
        ``shape`` uint8.
    """
    st = _rng(world_seed, building_seed, 0x5717)
    wall_val = st.uniform(85.0, 185.0)
    cell_w = st.uniform(1.4, 3.2)
    floor_h = st.uniform(3.0, 4.0)
    ground_h = st.uniform(4.2, 6.0)
    win_w = cell_w * st.uniform(0.45, 0.8)
    win_h = floor_h * st.uniform(0.45, 0.72)
    frame = st.uniform(0.08, 0.18)
    frame_val = np.clip(wall_val + st.choice([-1.0, 1.0]) * st.uniform(30.0, 60.0), 10.0, 245.0)
    glass_mean, glass_std = st.uniform(35.0, 100.0), st.uniform(15.0, 35.0)
    parapet = st.uniform(0.4, 1.0)
    parapet_val = np.clip(wall_val + st.uniform(-50.0, 50.0), 10.0, 245.0)
    # Cladding: panels with dark joints, each panel a little lighter or darker than the next.
    panel_w, panel_h = st.uniform(0.7, 1.6), st.uniform(0.45, 1.1)
    joint, joint_val = st.uniform(0.06, 0.1), st.uniform(15.0, 35.0)
    panel_std = st.uniform(5.0, 12.0)
    rng = _rng(world_seed, building_seed, wall, 0xFACE)

    rows, cols = shape
    px_per_m = cols / width_m
    y_m = height_m - (np.arange(rows) + 0.5) * (height_m / rows)  # height of each texel row above ground
    x_m = (np.arange(cols) + 0.5) * (width_m / cols)

    # Window grid: columns centred on the wall, floors counted up from the ground floor.
    n_cols = max(1, int((width_m - 0.6) // cell_w))
    x0 = 0.5 * (width_m - n_cols * cell_w)
    ci = np.floor((x_m - x0) / cell_w).astype(int)
    lx = x_m - x0 - (ci + 0.5) * cell_w
    col_ok = (ci >= 0) & (ci < n_cols)
    ci = np.clip(ci, 0, n_cols - 1)
    upper = y_m >= ground_h
    fi = np.where(upper, np.floor((y_m - ground_h) / floor_h).astype(int) + 1, 0)
    n_floors = int(fi.max()) + 1
    # Upper floors: a window in the middle of each floor; ground floor: a tall shop window, sign above.
    ly = np.where(upper, y_m - ground_h - (fi - 1 + 0.5) * floor_h, y_m - 0.45 * ground_h)
    half_h = np.where(upper, 0.5 * win_h, 0.33 * ground_h)
    row_ok = y_m < height_m - parapet - 0.3

    in_glass_x = col_ok & (np.abs(lx) < 0.5 * win_w)
    in_frame_x = col_ok & (np.abs(lx) < 0.5 * win_w + frame)
    in_glass_y = row_ok & (np.abs(ly) < half_h)
    in_frame_y = row_ok & (np.abs(ly) < half_h + frame)
    sign_y = ~upper & (y_m > 0.8 * ground_h) & (y_m < 0.97 * ground_h)

    # Per pane: glass level, lit or reflecting panes, a curtain drawn down to a random depth, some
    # panes bricked up; per sign: its level.
    shape = (n_floors, n_cols)
    glass = rng.normal(glass_mean, glass_std, shape)
    special = rng.random(shape)
    glass = np.where(special < 0.08, rng.uniform(190.0, 240.0, shape), glass)
    glass = np.where((special > 0.92), rng.uniform(140.0, 200.0, shape), glass)
    curtain = np.where(rng.random(shape) < 0.45, rng.uniform(0.1, 0.9, shape), 0.0)
    curtain_val = rng.uniform(120.0, 225.0, shape)
    blank = rng.random(shape) < 0.06
    sign_val = rng.uniform(20.0, 240.0, n_cols)

    def per_pane(a):
        return a[fi][:, ci]

    # Curtains hang from the top of the pane: depth below the pane top relative to its height.
    depth = (half_h - ly) / (2.0 * half_h)
    glass_px = np.outer(in_glass_y, in_glass_x) & ~per_pane(blank)
    frame_px = np.outer(in_frame_y, in_frame_x) & ~per_pane(blank)
    # Panel sizes vary by +-30 % so that the joints do not form a regular grid a tracker could slip on.
    pr, joint_r = _irregular_cells(y_m, height_m, panel_h, joint, rng)
    pc, joint_c = _irregular_cells(x_m, width_m, panel_w, joint, rng)
    panel = rng.normal(0.0, panel_std, (pr.max() + 1, pc.max() + 1)).astype(np.float32)
    tex = wall_val + panel[pr][:, pc]
    tex += _smooth_field(rows, cols, 2.5 * px_per_m, 9.0, rng)
    tex[joint_r] -= joint_val
    tex[:, joint_c] -= joint_val
    tex[frame_px] = frame_val
    pane = np.where(depth[:, None] < per_pane(curtain), per_pane(curtain_val), per_pane(glass))
    tex[glass_px] = pane[glass_px]
    sign_px = np.outer(sign_y, col_ok)
    tex[sign_px] = np.broadcast_to(sign_val[ci][None, :], (rows, cols))[sign_px]
    tex[y_m >= height_m - parapet] = parapet_val
    tex *= np.float32(facade_shading(normal_enu))
    tex += _tiled(grain, rows, cols, rng)
    return np.clip(tex + 0.5, 0.0, 255.0).astype(np.uint8)


def crosswalk_positions(route: RouteSamples, world_seed: int) -> np.ndarray:
    """Arc lengths (C,) where a crosswalk crosses the road: every 90-220 m, m."""
    rng = _rng(world_seed, 0xC055)
    gaps = rng.uniform(90.0, 220.0, int(route.s_m[-1] // 90.0) + 2)
    s = 40.0 + np.cumsum(gaps) - gaps[0]
    return s[s < route.s_m[-1] - 10.0]


class GroundPainter:
    """Builds ground tiles: asphalt and markings on the carriageway, kerb and paving beyond.

    Parameters
    ----------
    route
        The road centreline, densely resampled (see :func:`dr_fg.sim.world.resample_road`).
    world_seed
        Seed of the whole world.
    """

    def __init__(self, route: RouteSamples, world_seed: int) -> None:
        self.route = route
        self.world_seed = world_seed
        self._grains = [
            grain_tile(world_seed, n, salt=k + 1) * np.float32(0.8) for k, n in enumerate(_GROUND_GRAIN_SIZES)
        ]
        self.tree = cKDTree(route.p_enu_m)
        self.crosswalk_s_m = crosswalk_positions(route, world_seed)

    def _street_coordinates(self, e_m: np.ndarray, n_m: np.ndarray):
        """Arc length, signed lateral offset (left positive) and half width of the nearest road sample."""
        p = np.stack([e_m.ravel(), n_m.ravel()], axis=1)
        _, k = self.tree.query(p)
        r = self.route
        rel = p - r.p_enu_m[k]
        t = r.tangent_enu[k]
        s = r.s_m[k] + np.einsum("ij,ij->i", rel, t)
        lat = t[:, 0] * rel[:, 1] - t[:, 1] * rel[:, 0]
        return (a.reshape(e_m.shape).astype(np.float32) for a in (s, lat, r.half_width_m[k]))

    def _lattice_field(self, e0_m: float, n0_m: float, size_m: float, P: int, amplitude: float):
        """World-fixed smooth shading (P, P) float32: random values on a 2 m lattice, cubic-interpolated.

        The tile corner must lie on the lattice and a lattice cell must span a whole number of texels, so
        that neighbouring tiles agree along their common edge.
        """
        f = round(_LATTICE_M * P / size_m)
        n_cells = round(size_m / _LATTICE_M)
        i0, j0 = round(e0_m / _LATTICE_M) - 1, round((n0_m + size_m) / _LATTICE_M) + 1
        jj, ii = np.meshgrid(j0 - np.arange(n_cells + 3), i0 + np.arange(n_cells + 3), indexing="ij")
        # Uniform values of the requested standard deviation.
        small = (_hash_uniform(ii, jj, self.world_seed) - 0.5) * (amplitude * np.sqrt(12.0))
        small = small.astype(np.float32)
        big = cv2.resize(small, (small.shape[1] * f, small.shape[0] * f), interpolation=cv2.INTER_CUBIC)
        # Lattice node k sits at texel f * k + f / 2 - 0.5 of ``big`` and at texel f * (k - 1) - 0.5 of the
        # tile: crop 1.5 f.
        c = f + f // 2
        return big[c : c + P, c : c + P]

    def tile(self, e0_m: float, n0_m: float, size_m: float, px_per_m: float) -> np.ndarray:
        """Texture (P, P) uint8 of the square ground tile [e0, e0 + size] x [n0, n0 + size].

        Row 0 is the tile's north edge, column 0 its west edge (so the image looks like a map). Tile
        corners must lie on a 2 m grid and ``size_m`` be a multiple of 2 m, so that tiles join seamlessly.
        """
        P = round(size_m * px_per_m)
        rng = _rng(self.world_seed, round(e0_m * 8.0), round(n0_m * 8.0), 0x6D0)
        # Street coordinates on a coarse grid (one sample per 4 texels, one beyond each edge), smooth
        # enough to interpolate; the crop keeps the tile edges exact so tiles join without seams.
        step = 4
        nc = P // step + 2
        g = (np.arange(nc) - 1) * step + 0.5 * step
        e_c, n_c = np.meshgrid(e0_m + g / px_per_m, n0_m + size_m - g / px_per_m)
        coarse = self._street_coordinates(e_c, n_c)
        s, lat, hw = (
            cv2.resize(a, (nc * step, nc * step), interpolation=cv2.INTER_LINEAR)[
                step : step + P, step : step + P
            ]
            for a in coarse
        )
        alat = np.abs(lat)
        e = e0_m + (np.arange(P, dtype=np.float32) + 0.5) / px_per_m
        n = n0_m + size_m - (np.arange(P, dtype=np.float32) + 0.5) / px_per_m

        # Coverage of a band lo < x < hi, ramped over one texel at its edges: the lines run at any angle
        # to the texel grid and would otherwise show texel-sized stairs.
        def band(x, lo, hi):
            return np.clip(np.minimum(x - lo, hi - x) * px_per_m + 0.5, 0.0, 1.0)

        road = band(alat, -np.inf, hw)
        kerb = band(alat, hw, hw + 0.25)
        slab = 0.6
        joint = np.outer(np.mod(n, slab) < 0.04, np.ones(P, bool)) | (np.mod(e, slab) < 0.04)[None, :]
        tex = ASPHALT * road + PAVEMENT * (1.0 - road)
        tex += self._lattice_field(e0_m, n0_m, size_m, P, 6.0)
        tex -= 28.0 * joint * (1.0 - road - kerb)
        tex += (PAVEMENT + 40.0 - tex) * kerb
        # Asphalt speckle: sparse bright and dark stones.
        speck = rng.random((P, P)) < 0.02
        stones = rng.choice(np.array([-35.0, 45.0], dtype=np.float32), size=(P, P))
        tex += np.where(speck, stones, 0.0) * road

        # Lane paint; dashes are cut from periodic arc lengths shifted so the cut is inside a gap.
        edge_line = band(alat, hw - 0.45, hw - 0.3)
        centre = band(lat, -0.075, 0.075) * band(np.mod(s + 3.0, 10.0) - 3.0, 0.0, 4.0)
        lane = (hw > 5.0) * band(alat - 0.5 * hw, -0.075, 0.075) * band(np.mod(s + 8.0, 9.0) - 3.0, 0.0, 3.0)
        paint = np.maximum(np.maximum(edge_line, centre), lane)
        inside = band(alat, -np.inf, hw - 0.6)
        near = self.crosswalk_s_m[(self.crosswalk_s_m > s.min() - 5.0) & (self.crosswalk_s_m < s.max() + 5.0)]
        for s_c in near:
            stripes = band(s, s_c, s_c + 4.0) * band(np.mod(lat + 0.2, 0.9) - 0.2, 0.0, 0.45)
            stop_line = band(s, s_c - 2.0, s_c - 1.6) * band(-lat, 0.1, np.inf)
            paint = np.maximum(paint, np.maximum(stripes, stop_line) * inside)
        tex += (MARKING + 0.5 * (tex - ASPHALT) - tex) * paint
        row0, col0 = -round((n0_m + size_m) * px_per_m), round(e0_m * px_per_m)
        for g in self._grains:
            tex += _tiled_at(g, row0, col0, P, P)
        return np.clip(tex + 0.5, 0.0, 255.0).astype(np.uint8)
