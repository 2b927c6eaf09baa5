"""Grey-level pinhole camera images of a simulated world.

Every visible planar piece (a ground tile, or a part of a facade cut so that its depth varies little) is
mapped into the image with its plane-to-image homography: ``cv2.warpPerspective`` restricted to the
piece's bounding box, drawn far to near. Pixels that map outside the piece's texels keep what is behind
them (OpenCV's transparent border blends the outermost texel with it, which anti-aliases silhouettes);
a piece that crosses the camera's near plane is clipped to it and drawn under a polygon mask. Textures
come from :mod:`dr_fg.sim.textures`, are built the first time a piece is seen, kept in a bounded cache,
and down-sampled by halves (a mip pyramid) so that distant surfaces do not alias. The sky and the ground
beyond the textured tiles are smooth functions of the viewing direction. A sensor model adds exposure
gain, vignetting and seeded noise. The output is a deterministic function of its inputs.
"""

from __future__ import annotations

from collections import OrderedDict

import cv2
import numpy as np
from scipy.spatial import cKDTree

from dr_fg.errors import ConfigError
from dr_fg.sim import textures
from dr_fg.sim.world import World, facades, resample_road

FACADE_PX_PER_M = 16.0
"""Facade texture resolution at mip level 0, texels per metre."""

GROUND_PX_PER_M = 16.0
"""Ground texture resolution at mip level 0, texels per metre."""

GROUND_TILE_M = 16.0
"""Side of a square ground tile, m."""

GROUND_CORRIDOR_M = 12.0
"""Ground tiles are textured up to this far beyond the kerb; farther ground is a flat far-ground tone."""

MAX_RANGE_M = 250.0
"""Facades farther than this are not drawn."""

GROUND_RANGE_M = 100.0
"""Ground tiles farther than this are not drawn."""

NEAR_M = 0.2
"""Near clipping distance along the optical axis, m."""

MIP_LEVELS = 4
"""Levels 0..3 of each texture pyramid; texture sides are multiples of 2**(MIP_LEVELS - 1)."""

_BACKGROUND_STEP = 8
"""The sky is evaluated once per 8 x 8 pixels and interpolated."""

_NOISE_BANK = 4
_NOISE_PAD = 32


class _TextureCache:
    """Mip pyramids built on demand, the least recently used dropped above a byte budget."""

    def __init__(self, build, budget_bytes: int) -> None:
        self._build = build
        self._budget = budget_bytes
        self._bytes = 0
        self._store: OrderedDict[int, list[np.ndarray]] = OrderedDict()

    def get(self, key: int, level: int) -> np.ndarray:
        pyr = self._store.get(key)
        if pyr is None:
            pyr = [self._build(key)]
            self._store[key] = pyr
            self._bytes += pyr[0].nbytes
        else:
            self._store.move_to_end(key)
        while len(pyr) <= level:
            # Exact 2 x 2 box averages keep every level aligned with level 0 (sides are even).
            prev = pyr[-1]
            half = (prev.shape[1] // 2, prev.shape[0] // 2)
            pyr.append(cv2.resize(prev, half, interpolation=cv2.INTER_AREA))
            self._bytes += pyr[-1].nbytes
        while self._bytes > self._budget and len(self._store) > 1:
            _, old = self._store.popitem(last=False)
            self._bytes -= sum(a.nbytes for a in old)
        return pyr[level]


def _ceil_to(x: np.ndarray, m: int) -> np.ndarray:
    return (np.maximum(np.ceil(x / m), 1) * m).astype(int)


def _clip_near(q: np.ndarray, near: float) -> tuple[np.ndarray, np.ndarray]:
    """Clip convex polygons (Q, 4, 3) in camera coordinates to z >= near.

    Returns
    -------
    points (Q, 8, 3) and valid (Q, 8): the clipped polygon's vertices in order, packed to the front.
    """
    a, b = q, np.roll(q, -1, axis=1)
    za, zb = a[..., 2] - near, b[..., 2] - near
    ina, inb = za >= 0, zb >= 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(ina != inb, za / (za - zb), 0.0)
    cross = a + t[..., None] * (b - a)
    pts = np.stack([a, cross], axis=2).reshape(len(q), 8, 3)
    valid = np.stack([ina, ina != inb], axis=2).reshape(len(q), 8)
    order = np.argsort(~valid, axis=1, kind="stable")
    return np.take_along_axis(pts, order[..., None], axis=1), np.take_along_axis(valid, order, axis=1)


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from point p (2,) to segments a -> b (..., 2)."""
    d = b - a
    t = np.clip(
        np.einsum("...i,...i->...", p - a, d) / np.maximum(np.einsum("...i,...i->...", d, d), 1e-12), 0.0, 1.0
    )
    return np.linalg.norm(a + t[..., None] * d - p, axis=-1)


_GROWTH = 2.0 ** np.arange(9) - 1.0
"""Offsets, in units of the distance to a surface, of the cuts that split it into pieces."""


def _split(owner: np.ndarray, centre: np.ndarray, scale: np.ndarray, length: np.ndarray):
    """Cut intervals [0, length] at centre +- scale * (0, 1, 3, 7, ...), clipped to the interval.

    Returns
    -------
    owner (P,) of each piece, and its ends lo (P,), hi (P,).
    """
    offs = scale[:, None] * _GROWTH[None, :]
    cuts = np.concatenate(
        [centre[:, None] - offs, centre[:, None] + offs[:, 1:], np.zeros((len(owner), 1)), length[:, None]],
        axis=1,
    )
    cuts = np.sort(np.clip(cuts, 0.0, length[:, None]), axis=1)
    lo, hi = cuts[:, :-1], cuts[:, 1:]
    piece = hi - lo > 1e-6
    rows = np.nonzero(piece)[0]
    return owner[rows], lo[piece], hi[piece]


class Renderer:
    """Renders many frames of one world with one camera.

    Parameters
    ----------
    world
        The world (ENU, ground at u = 0).
    K
        (3, 3) pinhole intrinsics, pixels (no distortion).
    width, height
        Image size, pixels.
    seed
        Seed of the textures and of the sensor noise.
    noise_sigma
        Standard deviation of the additive sensor noise, grey levels.
    vignetting
        Relative brightness loss in the image corners (0 = none).
    cache_mb
        Budget of the texture cache, MB.
    """

    def __init__(
        self,
        world: World,
        K: np.ndarray,
        width: int,
        height: int,
        seed: int,
        *,
        noise_sigma: float = 2.0,
        vignetting: float = 0.12,
        cache_mb: float = 256.0,
    ) -> None:
        K = np.asarray(K, dtype=float)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ConfigError(f"K must be a finite (3, 3) intrinsic matrix with fx, fy > 0, got {K.tolist()}")
        if width < 8 or height < 8:
            raise ConfigError(f"image size must be at least 8 x 8 pixels, got {width} x {height}")
        if not (noise_sigma >= 0) or not (0 <= vignetting < 1):
            raise ConfigError(
                f"need noise_sigma >= 0 and 0 <= vignetting < 1, got {noise_sigma}, {vignetting}"
            )
        world.check()
        self.world, self.K, self.width, self.height, self.seed = world, K, int(width), int(height), int(seed)
        self.K_inv = np.linalg.inv(K)
        self.noise_sigma = float(noise_sigma)
        self._grain = textures.grain_tile(seed)
        self._init_facades()
        self._init_ground()
        budget = int(cache_mb * 1e6)
        self._facade_tex = _TextureCache(self._build_facade, budget // 2)
        self._ground_tex = _TextureCache(self._build_tile, budget // 2)
        self._init_sensor(vignetting)
        self._warp_buf = np.empty((self.height, self.width), np.uint8)
        self._mask_buf = np.empty((self.height, self.width), np.uint8)

    # ---- world-fixed set-up --------------------------------------------------------------------

    def _init_facades(self) -> None:
        f = facades(self.world.buildings)
        self.facades = f
        step = 2 ** (MIP_LEVELS - 1)
        self._f_cols = _ceil_to(f.width_m * FACADE_PX_PER_M, step)
        self._f_rows = _ceil_to(f.height_m * FACADE_PX_PER_M, step)
        up = np.array([0.0, 0.0, 1.0])
        # Texture frame: origin at the top-left corner, one level-0 texel along each axis.
        self._f_origin = f.corners_enu_m[:, 3]
        self._f_col_axis = f.u_axis * (f.width_m / self._f_cols)[:, None]
        self._f_row_axis = -up[None, :] * (f.height_m / self._f_rows)[:, None]
        fp = np.asarray(self.world.buildings.footprint_enu_m, dtype=float)
        self._edges = (fp, np.roll(fp, -1, axis=1))

    def _init_ground(self) -> None:
        route = resample_road(self.world.road, 0.5)
        self._ground = textures.GroundPainter(route, self.seed)
        reach = route.half_width_m.max() + GROUND_CORRIDOR_M + GROUND_TILE_M / np.sqrt(2.0)
        lo = np.floor((route.p_enu_m.min(axis=0) - reach) / GROUND_TILE_M).astype(int)
        hi = np.ceil((route.p_enu_m.max(axis=0) + reach) / GROUND_TILE_M).astype(int)
        ie, jn = np.meshgrid(np.arange(lo[0], hi[0]), np.arange(lo[1], hi[1]), indexing="ij")
        origin = np.column_stack([ie.ravel(), jn.ravel()]) * GROUND_TILE_M
        dist, _ = self._ground.tree.query(origin + 0.5 * GROUND_TILE_M)
        self._tile_origin = origin[dist < reach]
        self._tile_tree = cKDTree(self._tile_origin + 0.5 * GROUND_TILE_M)
        self._tile_px = round(GROUND_TILE_M * GROUND_PX_PER_M)

    def _init_sensor(self, vignetting: float) -> None:
        h, w = self.height, self.width
        y, x = np.mgrid[0:h, 0:w].astype(np.float32)
        cx, cy = self.K[0, 2], self.K[1, 2]
        r2 = ((x - cx) ** 2 + (y - cy) ** 2) / np.float32(max(cx, w - cx) ** 2 + max(cy, h - cy) ** 2)
        self._vignette = (1.0 - np.float32(vignetting) * r2).astype(np.float32)
        rng = np.random.default_rng([self.seed, 0x401])
        shape = (_NOISE_BANK, h + _NOISE_PAD, w + _NOISE_PAD)
        self._noise = rng.standard_normal(shape, dtype=np.float32) * np.float32(self.noise_sigma)
        sx = np.arange(0, w, _BACKGROUND_STEP) + 0.5 * (_BACKGROUND_STEP - 1)
        sy = np.arange(0, h, _BACKGROUND_STEP) + 0.5 * (_BACKGROUND_STEP - 1)
        gx, gy = np.meshgrid(sx, sy)
        self._bg_rays = np.stack([gx, gy, np.ones_like(gx)], axis=-1) @ self.K_inv.T

    def _build_facade(self, i: int) -> np.ndarray:
        f, b = self.facades, self.world.buildings
        k = int(f.building_index[i])
        return textures.facade_texture(
            float(f.width_m[i]),
            float(f.height_m[i]),
            f.normal_enu[i],
            building_seed=int(b.seed_id[k]),
            wall=i % 4,
            world_seed=self.seed,
            shape=(int(self._f_rows[i]), int(self._f_cols[i])),
            grain=self._grain,
        )

    def _build_tile(self, i: int) -> np.ndarray:
        e0, n0 = self._tile_origin[i]
        return self._ground.tile(float(e0), float(n0), GROUND_TILE_M, GROUND_PX_PER_M)

    # ---- per frame ---------------------------------------------------------------------------------

    def _background(self, R_enu_camera: np.ndarray) -> np.ndarray:
        """Sky above the horizon, hazy far ground below it: evaluated on a coarse grid, interpolated."""
        rays = self._bg_rays @ R_enu_camera.T
        sin_el = rays[..., 2] / np.sqrt(np.einsum("...i,...i->...", rays, rays))
        up = np.clip(sin_el, 0.0, 1.0) ** 0.6
        sky = textures.SKY_HORIZON + (textures.SKY_ZENITH - textures.SKY_HORIZON) * up
        haze = np.exp(np.minimum(sin_el, 0.0) * 25.0)
        ground = textures.FAR_GROUND + (textures.SKY_HORIZON - textures.FAR_GROUND) * 0.6 * haze
        small = (np.where(sin_el >= 0, sky, ground) + 0.5).astype(np.uint8)
        full = cv2.resize(
            small,
            (small.shape[1] * _BACKGROUND_STEP, small.shape[0] * _BACKGROUND_STEP),
            interpolation=cv2.INTER_LINEAR,
        )
        return np.ascontiguousarray(full[: self.height, : self.width])

    def _frustum_out(self, pc: np.ndarray) -> np.ndarray:
        """(Q,) True where all corners (Q, C, 3) in camera coordinates lie outside one frustum plane."""
        x, y, z = pc[..., 0], pc[..., 1], pc[..., 2]
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        m = 2.0  # pixels of margin
        tx0, tx1 = (-0.5 - m - cx) / fx, (self.width - 0.5 + m - cx) / fx
        ty0, ty1 = (-0.5 - m - cy) / fy, (self.height - 0.5 + m - cy) / fy
        outside = [z < NEAR_M, x < tx0 * z, x > tx1 * z, y < ty0 * z, y > ty1 * z]
        return np.any([o.all(axis=1) for o in outside], axis=0)

    def _visible_facade_pieces(self, R: np.ndarray, p: np.ndarray):
        """Facade pieces that may be visible: (facade index (P,), corners (P, 4, 3) ENU).

        Each facade is cut into vertical slices, and each slice into height bands, whose edges lie at
        geometrically growing offsets from the camera (0, d, 3d, 7d, ... with d the distance to the wall
        or slice), so that the depth across one piece varies by about a factor of two at most and one mip
        level suits all of it.
        """
        f = self.facades
        if len(f) == 0:
            return None
        front = np.einsum("fi,fi->f", p[None, :] - f.origin_enu_m, f.normal_enu) > 0
        dist = _segment_distance(p[:2], f.corners_enu_m[:, 0, :2], f.corners_enu_m[:, 1, :2])
        idx = np.flatnonzero(front & (dist < MAX_RANGE_M))
        idx = idx[~self._frustum_out((f.corners_enu_m[idx] - p) @ R)]
        if idx.size == 0:
            return None
        rel = p - f.origin_enu_m[idx]
        a_cam = np.einsum("fi,fi->f", rel, f.u_axis[idx])
        d_wall = np.maximum(np.einsum("fi,fi->f", rel, f.normal_enu[idx]), 1.0)
        fi, a0, a1 = _split(idx, a_cam, d_wall, f.width_m[idx])
        # Horizontal distance from the camera to each slice.
        o, u = f.origin_enu_m[fi], f.u_axis[fi]
        d_slice = _segment_distance(p[:2], (o + a0[:, None] * u)[:, :2], (o + a1[:, None] * u)[:, :2])
        k, z0, z1 = _split(
            np.arange(len(fi)), np.full(len(fi), p[2]), np.maximum(d_slice, 1.0), f.height_m[fi]
        )
        fi, a0, a1, o, u = fi[k], a0[k], a1[k], o[k], u[k]
        up = np.array([0.0, 0.0, 1.0])
        bl, br = o + a0[:, None] * u, o + a1[:, None] * u
        quads = np.stack(
            [bl + np.outer(z0, up), br + np.outer(z0, up), br + np.outer(z1, up), bl + np.outer(z1, up)],
            axis=1,
        )
        keep = ~self._frustum_out((quads - p) @ R)
        return fi[keep], quads[keep]

    def _visible_tiles(self, R: np.ndarray, p: np.ndarray):
        if p[2] <= 0:
            return None
        idx = np.array(self._tile_tree.query_ball_point(p[:2], GROUND_RANGE_M + GROUND_TILE_M), dtype=int)
        if idx.size == 0:
            return None
        o = self._tile_origin[idx]
        s = GROUND_TILE_M
        corners = np.stack([o + [0.0, s], o + [s, s], o + [s, 0.0], o], axis=1)
        quads = np.concatenate([corners, np.zeros(corners.shape[:2] + (1,))], axis=2)
        keep = ~self._frustum_out((quads - p) @ R)
        return idx[keep], quads[keep]

    def render(
        self,
        R_enu_camera: np.ndarray,
        p_enu_camera_m: np.ndarray,
        frame_index: int,
        exposure_gain: float = 1.0,
    ) -> np.ndarray:
        """Render one frame.

        Parameters
        ----------
        R_enu_camera
            (3, 3) rotation taking camera-frame vectors (OpenCV: x right, y down, z forward) to ENU.
        p_enu_camera_m
            (3,) camera centre in ENU, m (above the ground: u > 0).
        frame_index
            Frame number: selects the frame's sensor noise.
        exposure_gain
            Multiplies the scene brightness (1 = nominal exposure).

        Returns
        -------
        np.ndarray
            (height, width) uint8 grey image.
        """
        R = np.asarray(R_enu_camera, dtype=float)
        p = np.asarray(p_enu_camera_m, dtype=float)
        if R.shape != (3, 3) or p.shape != (3,) or not (np.all(np.isfinite(R)) and np.all(np.isfinite(p))):
            raise ConfigError("R_enu_camera must be a finite (3, 3) rotation, p_enu_camera_m a finite (3,)")
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
            raise ConfigError(f"R_enu_camera is not a rotation: {R.tolist()}")
        if not (np.isfinite(exposure_gain) and exposure_gain > 0):
            raise ConfigError(f"exposure_gain must be > 0, got {exposure_gain!r}")
        img = self._background(R)
        tiles = self._visible_tiles(R, p)
        if tiles is not None:
            idx, quads = tiles
            s = GROUND_TILE_M / self._tile_px
            origin = np.column_stack([self._tile_origin[idx] + [0.0, GROUND_TILE_M], np.zeros(len(idx))])
            self._draw(
                img,
                R,
                p,
                quads,
                origin,
                np.tile([s, 0.0, 0.0], (len(idx), 1)),
                np.tile([0.0, -s, 0.0], (len(idx), 1)),
                np.tile([0.0, 0.0, 1.0], (len(idx), 1)),
                GROUND_PX_PER_M,
                idx,
                self._ground_tex,
                np.arange(len(idx)),
            )
        pieces = self._visible_facade_pieces(R, p)
        if pieces is not None:
            fi, quads = pieces
            f = self.facades
            bi = f.building_index[fi]
            a, b = self._edges
            d_building = _segment_distance(p[:2], a, b).min(axis=1)
            order = np.lexsort((fi, -d_building[bi]))
            self._draw(
                img,
                R,
                p,
                quads,
                self._f_origin[fi],
                self._f_col_axis[fi],
                self._f_row_axis[fi],
                f.normal_enu[fi],
                FACADE_PX_PER_M,
                fi,
                self._facade_tex,
                order,
            )
        return self._sensor(img, frame_index, exposure_gain)

    def _draw(self, img, R, p, quads, origin, col_axis, row_axis, normal, px_per_m, tex_key, cache, order):
        """Warp the textures of quads (Q, 4, 3) into ``img`` in the given drawing order."""
        pc = (quads - p) @ R
        pts, valid = _clip_near(pc, NEAR_M)
        z = np.where(valid, pts[..., 2], np.inf)
        nearest = np.argmin(z, axis=1)
        q = np.arange(len(pts))
        has = valid.any(axis=1)
        proj = pts @ self.K.T
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = proj[..., :2] / proj[..., 2:3]
        uv = np.where(valid[..., None], uv, np.nan)
        lo = np.floor(np.nanmin(np.where(has[:, None, None], uv, 0.0), axis=1)).astype(np.int64)
        hi = np.ceil(np.nanmax(np.where(has[:, None, None], uv, 0.0), axis=1)).astype(np.int64) + 1
        lo = np.clip(lo, 0, [self.width, self.height])
        hi = np.clip(hi, 0, [self.width, self.height])
        draw = has & np.all(hi > lo, axis=1)

        # Mip level from the texel's footprint in pixels at the quad's nearest visible point.
        near_pt = pts[q, nearest]
        z_near = np.maximum(near_pt[:, 2], NEAR_M)
        dist = np.maximum(np.linalg.norm(near_pt, axis=1), 1e-9)
        cos = np.abs(np.einsum("qi,qi->q", near_pt, normal @ R)) / dist
        px_per_texel = self.K[0, 0] / z_near * np.sqrt(np.maximum(cos, 1e-6)) / px_per_m
        level = np.floor(np.log2(1.0 / np.maximum(px_per_texel, 1e-9)))
        level = np.clip(level, 0, MIP_LEVELS - 1).astype(int)

        # Texture-to-camera map for texel centres at each level, then image-to-texture homographies.
        scale = (2.0**level)[:, None]
        M = np.stack(
            [
                (col_axis * scale) @ R,
                (row_axis * scale) @ R,
                (origin + 0.5 * scale * (col_axis + row_axis) - p) @ R,
            ],
            axis=2,
        )
        T = np.tile(np.eye(3), (len(pts), 1, 1))
        T[:, :2, 2] = lo
        H_inv = np.linalg.inv(np.where(draw[:, None, None], self.K @ M, np.eye(3))) @ T
        # Polygons in 1/16 pixel fixed point relative to their boxes, valid vertices first.
        poly = np.round((np.nan_to_num(uv) - lo[:, None, :]) * 16.0).astype(np.int32)
        n_vert = valid.sum(axis=1)
        clipped = (pc[..., 2] < NEAR_M).any(axis=1)
        # The texels each quad covers, one texel wider on every side (so that neighbouring pieces of a
        # texture overlap and leave no crack), at the quad's level; the homography then maps into them.
        span = np.stack(
            [
                np.einsum("qci,qi->qc", quads - origin[:, None], axis)
                / np.einsum("qi,qi->q", axis, axis)[:, None]
                for axis in (col_axis, row_axis)
            ],
            axis=2,
        )
        t_lo = np.maximum(np.floor(span.min(axis=1) / scale).astype(int) - 1, 0)
        t_hi = np.ceil(span.max(axis=1) / scale).astype(int) + 1
        H_inv[:, :2, :] -= t_lo[:, :, None] * H_inv[:, 2:3, :]
        flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
        # Plain Python numbers: indexing numpy arrays element by element costs more than the warps.
        boxes = np.concatenate([lo, hi, t_lo, t_hi], axis=1).tolist()
        keys, levels, clip_list = tex_key.tolist(), level.tolist(), clipped.tolist()
        for i in order[draw[order]].tolist():
            x0, y0, x1, y1, c0, r0, c1, r1 = boxes[i]
            w, h = x1 - x0, y1 - y0
            src = cache.get(keys[i], levels[i])[r0:r1, c0:c1]
            H = H_inv[i]
            roi = img[y0:y1, x0:x1]
            if not clip_list[i]:
                # The whole piece lies in front of the camera: pixels that map outside its texels keep
                # what is behind them, no mask needed.
                cv2.warpPerspective(src, H, (w, h), dst=roi, flags=flags, borderMode=cv2.BORDER_TRANSPARENT)
                continue
            # The piece crosses the near plane: image pixels may map to the part of its plane behind the
            # camera, so a polygon mask of its clipped outline decides what is drawn.
            warped = self._warp_buf[:h, :w]
            np.copyto(warped, roi)
            cv2.warpPerspective(src, H, (w, h), dst=warped, flags=flags, borderMode=cv2.BORDER_TRANSPARENT)
            mask = self._mask_buf[:h, :w]
            mask.fill(0)
            cv2.fillConvexPoly(mask, poly[i, : n_vert[i]], 255, cv2.LINE_8, 4)
            cv2.copyTo(warped, mask, roi)

    def _sensor(self, img: np.ndarray, frame_index: int, gain: float) -> np.ndarray:
        lit = cv2.multiply(img, self._vignette, scale=float(gain), dtype=cv2.CV_32F)
        if self.noise_sigma == 0:
            return cv2.add(lit, 0.0, dtype=cv2.CV_8U)
        rng = np.random.default_rng([self.seed, int(frame_index) & 0xFFFFFFFF, 0x5E])
        k = int(rng.integers(_NOISE_BANK))
        dy, dx = (int(v) for v in rng.integers(0, _NOISE_PAD, size=2))
        noise = self._noise[k, dy : dy + self.height, dx : dx + self.width]
        return cv2.add(lit, noise, dtype=cv2.CV_8U)


def render_frame(
    world: World,
    R_enu_camera: np.ndarray,
    p_enu_camera_m: np.ndarray,
    K: np.ndarray,
    width: int,
    height: int,
    *,
    frame_index: int,
    seed: int,
    exposure_gain: float = 1.0,
    noise_sigma: float = 2.0,
) -> np.ndarray:
    """Render one frame of ``world`` (see :class:`Renderer`, which amortises the set-up over many frames).

    Parameters
    ----------
    world
        The world (ENU, ground at u = 0).
    R_enu_camera
        (3, 3) rotation taking camera-frame vectors (OpenCV: x right, y down, z forward) to ENU.
    p_enu_camera_m
        (3,) camera centre in ENU, m.
    K
        (3, 3) pinhole intrinsics, pixels.
    width, height
        Image size, pixels.
    frame_index
        Frame number: selects the frame's sensor noise.
    seed
        Seed of the textures and of the sensor noise.
    exposure_gain
        Multiplies the scene brightness.
    noise_sigma
        Standard deviation of the sensor noise, grey levels.

    Returns
    -------
    np.ndarray
        (height, width) uint8 grey image.
    """
    r = Renderer(world, K, width, height, seed, noise_sigma=noise_sigma)
    return r.render(R_enu_camera, p_enu_camera_m, frame_index, exposure_gain)
