"""The camera renderer: projection geometry, content, trackability by OpenCV, determinism, exposure."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from dr_fg.errors import ConfigError
from dr_fg.sim import textures
from dr_fg.sim.render import Renderer, render_frame
from dr_fg.sim.world import Buildings, Road, World, facades, lay_buildings_along

CANYON = dict(
    height_range_m=(20.0, 150.0),
    block_length_range_m=(20.0, 60.0),
    depth_range_m=(15.0, 30.0),
    gap_range_m=(5.0, 15.0),
)


def intrinsics(width: int, height: int, hfov_deg: float = 50.0) -> np.ndarray:
    f = 0.5 * width / np.tan(np.radians(0.5 * hfov_deg))
    return np.array([[f, 0.0, 0.5 * width - 0.5], [0.0, f, 0.5 * height - 0.5], [0.0, 0.0, 1.0]])


def camera_pose(e_m: float, n_m: float, yaw_rad: float, up_m: float = 1.3, pitch_rad: float = 0.0):
    """R_enu_camera of a camera looking along ``yaw_rad`` (from east, CCW), tilted up by ``pitch_rad``."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    fwd = np.array([c * np.cos(pitch_rad), s * np.cos(pitch_rad), np.sin(pitch_rad)])
    right = np.array([s, -c, 0.0])
    down = np.cross(fwd, right)
    return np.column_stack([right, down, fwd]), np.array([e_m, n_m, up_m])


def one_building_world(fp, height_m) -> World:
    b = Buildings(np.array([fp], float), np.array([height_m]), np.array([12345]))
    return World(b, Road(np.array([[-100.0, 0.0], [300.0, 0.0]]), np.array([12.0, 12.0])))


def empty_world() -> World:
    b = Buildings(np.zeros((0, 4, 2)), np.zeros(0), np.zeros(0, dtype=np.int64))
    return World(b, Road(np.array([[-100.0, 0.0], [300.0, 0.0]]), np.array([12.0, 12.0])))


@pytest.fixture(scope="module")
def street_world() -> World:
    c = np.array([[0.0, 0.0], [400.0, 0.0]])
    b = lay_buildings_along(c, street_width_m=14.0, rng=np.random.default_rng(4), **CANYON)
    return World(b, Road(c, np.full(2, 14.0)))


def ray_cast(world: World, R, p, K, uv: np.ndarray, *, ground: bool):
    """Independent ray cast through pixel coordinates uv (..., 2): distance along each unit-z ray to the
    first wall (and, with ``ground``, the ground plane) in front of the camera; inf where nothing is hit."""
    f = facades(world.buildings)
    rays = np.concatenate([uv, np.ones(uv.shape[:-1] + (1,))], axis=-1) @ np.linalg.inv(K).T @ R.T
    best = np.full(uv.shape[:-1], np.inf)
    for k in range(len(f)):
        n, o = f.normal_enu[k], f.origin_enu_m[k]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((o - p) @ n) / (rays @ n)
        x = p + t[..., None] * rays - o
        a, v = x @ f.u_axis[k], x[..., 2]
        hit = (t > 0) & (a >= 0) & (a <= f.width_m[k]) & (v >= 0) & (v <= f.height_m[k])
        best = np.where(hit & (t < best), t, best)
    if ground:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -p[2] / rays[..., 2]
        best = np.where((rays[..., 2] < 0) & (t < best), t, best)
    return best, rays


def ray_hits_building(world: World, R, p, K, uv: np.ndarray) -> np.ndarray:
    return np.isfinite(ray_cast(world, R, p, K, uv, ground=False)[0])


# ---- geometry ----------------------------------------------------------------------------------


def test_a_facade_corner_projects_where_K_R_t_puts_it():
    world = one_building_world([[30.0, -10.0], [40.0, -10.0], [40.0, 10.0], [30.0, 10.0]], 8.0)
    W, H = 640, 480
    K = intrinsics(W, H)
    R, p = camera_pose(0.0, 2.0, 0.0)
    img = Renderer(world, K, W, H, seed=1, noise_sigma=0.0, vignetting=0.0).render(R, p, 0)
    bg = Renderer(empty_world(), K, W, H, seed=1, noise_sigma=0.0, vignetting=0.0).render(R, p, 0)
    # The west wall's top-left corner seen from the camera: world (30, 10, 8).
    xc = R.T @ (np.array([30.0, 10.0, 8.0]) - p)
    u, v = (K @ xc)[:2] / xc[2]
    iu, iv = round(u), round(v)
    assert 20 < iu < W - 20 and 20 < iv < H - 20
    # Just inside the corner the wall is drawn, just outside (above, left) the background remains.
    changed = img != bg
    assert changed[iv + 3 : iv + 8, iu + 3 : iu + 8].mean() > 0.8
    assert not changed[iv - 8 : iv - 2, iu - 8 : iu + 8].any()
    assert not changed[iv - 8 : iv + 8, iu - 8 : iu - 2].any()


@pytest.mark.parametrize(
    ("pose", "size"),
    [
        ((0.0, 2.0, 0.0, 1.3, 0.0), (640, 480)),  # the front wall of a building ahead
        ((25.0, -2.0, 0.15, 1.3, 0.1), (640, 480)),  # beside a long wall that extends behind the camera
        ((10.0, -3.0, 0.6, 1.6, -0.05), (320, 240)),  # oblique view of two walls and the corner between
    ],
)
def test_drawn_region_matches_an_independent_ray_cast(pose, size):
    world = one_building_world([[20.0, 8.0], [60.0, 8.0], [60.0, 30.0], [20.0, 30.0]], 40.0)
    W, H = size
    K = intrinsics(W, H)
    R, p = camera_pose(*pose)
    img = Renderer(world, K, W, H, seed=2, noise_sigma=0.0, vignetting=0.0).render(R, p, 0)
    bg = Renderer(empty_world(), K, W, H, seed=2, noise_sigma=0.0, vignetting=0.0).render(R, p, 0)
    v, u = np.mgrid[0:H, 0:W].astype(float)
    uv = np.stack([u, v], axis=-1)
    hit = ray_hits_building(world, R, p, K, uv)
    # Silhouettes are anti-aliased over one texel (16 per metre), under 3 pixels at the >= 12 m these
    # walls are seen from: pixels within 4 pixels of a silhouette may go either way.
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (9, 9))
    m = hit.astype(np.uint8)
    edge = cv2.dilate(m, disk) != cv2.erode(m, disk)
    inside, outside = hit & ~edge, ~hit & ~edge
    assert inside.sum() > 2000
    changed = img != bg
    assert not changed[outside].any()
    # Inside, the facade texture replaces the background (a texel may match the background by chance).
    assert changed[inside].mean() > 0.9


@pytest.mark.parametrize(("dist_m", "shift_px"), [(10.0, 1.6), (20.0, 0.5), (30.0, 0.37), (45.0, 3.3)])
def test_sub_pixel_motion_is_rendered_faithfully(dist_m, shift_px):
    """A sideways step in front of a wall parallel to the image shifts its image by f * step / depth."""
    world = one_building_world([[40.0, -20.0], [60.0, -20.0], [60.0, 20.0], [40.0, 20.0]], 30.0)
    W, H = 640, 480
    K = intrinsics(W, H)
    r = Renderer(world, K, W, H, seed=5, noise_sigma=0.0, vignetting=0.0)
    R, p = camera_pose(40.0 - dist_m, 0.0, 0.0, up_m=8.0)
    a = r.render(R, p, 0).astype(np.float32)
    # A step to the left (north) moves the image to the right.
    b = r.render(R, p + [0.0, shift_px * dist_m / K[0, 0], 0.0], 0).astype(np.float32)
    crop = (slice(140, 340), slice(220, 420))
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 200, 1e-6)
    _, warp = cv2.findTransformECC(
        a[crop], b[crop], np.eye(2, 3, dtype=np.float32), cv2.MOTION_TRANSLATION, criteria, None, 1
    )
    assert warp[0, 2] == pytest.approx(shift_px, abs=0.05)
    assert warp[1, 2] == pytest.approx(0.0, abs=0.02)


def test_content_sky_facade_and_road():
    world = one_building_world([[40.0, -13.0], [60.0, -13.0], [60.0, 13.0], [40.0, 13.0]], 12.0)
    W, H = 640, 480
    K = intrinsics(W, H)
    R, p = camera_pose(0.0, -3.5, 0.0)  # in the right-hand lane, between the centre and edge lines
    img = Renderer(world, K, W, H, seed=5, noise_sigma=0.0, vignetting=0.0).render(R, p, 0).astype(float)

    # Sky at the top of the image: the gradient for that pixel's elevation.
    top = np.array([W / 2, 2.0])
    xc = top[1] - K[1, 2]
    sin_el = -xc / np.hypot(K[1, 1], xc)
    assert img[0:4, 300:340].mean() == pytest.approx(
        textures.SKY_HORIZON + (textures.SKY_ZENITH - textures.SKY_HORIZON) * sin_el**0.6, abs=2.0
    )
    # The west wall, seen head on at 40 m (about 1 texel per pixel): its mean is its texture's mean.
    f = facades(world.buildings)
    k = int(np.flatnonzero(f.normal_enu[:, 0] < -0.9)[0])
    tex = textures.facade_texture(
        f.width_m[k],
        f.height_m[k],
        f.normal_enu[k],
        building_seed=12345,
        wall=k,
        world_seed=5,
        shape=(round(f.height_m[k] * 16 / 8) * 8, round(f.width_m[k] * 16 / 8) * 8),
        grain=textures.grain_tile(5),
    )
    corners = f.corners_enu_m[k]
    xc = (corners - p) @ R
    uv = (xc @ K.T)[:, :2] / xc[:, 2:]
    u0, u1 = int(uv[:, 0].min()) + 3, int(uv[:, 0].max()) - 3
    v0, v1 = int(uv[:, 1].min()) + 3, int(uv[:, 1].max()) - 3
    assert 0 < u0 < u1 < W and 0 < v0 < v1 < H
    assert img[v0:v1, u0:u1].mean() == pytest.approx(tex[3:-3, 3:-3].mean(), abs=4.0)
    # The road surface in front of the car: asphalt, darker than the sky.
    road = img[H - 60 : H - 20, W // 2 - 40 : W // 2 + 40]
    assert road.mean() == pytest.approx(textures.ASPHALT, abs=12.0)


# ---- trackable by OpenCV --------------------------------------------------------------------------


@pytest.mark.parametrize(("W", "H"), [(640, 480), (1280, 960)])
def test_klt_tracks_most_corners_between_consecutive_frames(street_world, W, H):
    K = intrinsics(W, H)
    r = Renderer(street_world, K, W, H, seed=7)
    R, p0 = camera_pose(120.0, -2.0, 0.0)
    img0 = r.render(R, p0, 0)
    img1 = r.render(R, p0 + [0.5, 0.0, 0.0], 1)
    pts = cv2.goodFeaturesToTrack(img0, maxCorners=1000, qualityLevel=0.01, minDistance=7)
    assert pts is not None and len(pts) >= 300
    fwd, st, _ = cv2.calcOpticalFlowPyrLK(img0, img1, pts, None)
    back, st_b, _ = cv2.calcOpticalFlowPyrLK(img1, img0, fwd, None)
    fb = np.linalg.norm((back - pts).reshape(-1, 2), axis=1)
    ok = (st.ravel() == 1) & (st_b.ravel() == 1) & (fb < 1.0)
    assert ok.mean() >= 0.8
    # The tracks follow the true motion: ray-cast each corner into the world, project it into frame 1.
    uv0 = pts.reshape(-1, 2)[ok]
    t, rays = ray_cast(street_world, R, p0, K, uv0, ground=True)
    seen = np.isfinite(t)
    x1 = (p0 + t[seen, None] * rays[seen] - (p0 + [0.5, 0.0, 0.0])) @ R @ K.T
    err = np.linalg.norm(x1[:, :2] / x1[:, 2:] - fwd.reshape(-1, 2)[ok][seen], axis=1)
    assert seen.mean() > 0.9
    # (Corners on occlusion edges and patches sheared by the forward motion track less well.)
    assert np.median(err) < 0.3 and np.mean(err < 1.0) > 0.85


# ---- sensor model ----------------------------------------------------------------------------------


def test_output_is_deterministic_and_seeded(street_world):
    W, H = 320, 240
    K = intrinsics(W, H)
    R, p = camera_pose(150.0, 1.0, 0.05)
    a = render_frame(street_world, R, p, K, W, H, frame_index=3, seed=11)
    r = Renderer(street_world, K, W, H, seed=11)
    r.render(*camera_pose(300.0, -2.0, 3.0), 0)  # other textures in the cache first
    b = r.render(R, p, 3)
    assert a.dtype == np.uint8 and a.shape == (H, W)
    np.testing.assert_array_equal(a, b)
    other_seed = render_frame(street_world, R, p, K, W, H, frame_index=3, seed=12)
    assert not np.array_equal(a, other_seed)
    # Another frame of the same view differs only by the sensor noise: std sqrt(2) * 2 grey levels.
    c = r.render(R, p, 4).astype(float)
    diff = c - a
    assert 0.0 < np.abs(diff).mean() and np.std(diff) == pytest.approx(2.0 * np.sqrt(2.0), rel=0.2)


def test_noise_sigma_sets_the_noise_level(street_world):
    W, H = 320, 240
    K = intrinsics(W, H)
    R, p = camera_pose(150.0, 1.0, 0.0)
    clean = render_frame(street_world, R, p, K, W, H, frame_index=0, seed=3, noise_sigma=0.0).astype(float)
    noisy = render_frame(street_world, R, p, K, W, H, frame_index=0, seed=3, noise_sigma=4.0).astype(float)
    unclipped = (clean > 20) & (clean < 235)
    assert np.std((noisy - clean)[unclipped]) == pytest.approx(4.0, rel=0.1)


def test_exposure_gain_scales_brightness(street_world):
    W, H = 320, 240
    K = intrinsics(W, H)
    r = Renderer(street_world, K, W, H, seed=3, noise_sigma=0.0)
    R, p = camera_pose(150.0, 1.0, 0.0)
    base, dark, bright = (r.render(R, p, 0, exposure_gain=g).astype(float) for g in (1.0, 0.7, 1.2))
    assert dark.mean() < base.mean() < bright.mean()
    unsat = base < 200
    assert dark[unsat].mean() / base[unsat].mean() == pytest.approx(0.7, abs=0.01)
    assert bright[unsat].mean() / base[unsat].mean() == pytest.approx(1.2, abs=0.01)


def test_bad_camera_input_is_rejected(street_world):
    K = intrinsics(64, 48)
    r = Renderer(street_world, K, 64, 48, seed=0)
    R, p = camera_pose(10.0, 0.0, 0.0)
    with pytest.raises(ConfigError, match="not a rotation"):
        r.render(2.0 * R, p, 0)
    with pytest.raises(ConfigError, match="finite"):
        r.render(R, np.array([np.nan, 0.0, 1.0]), 0)
    with pytest.raises(ConfigError, match="exposure_gain"):
        r.render(R, p, 0, exposure_gain=0.0)
    with pytest.raises(ConfigError, match="fx, fy"):
        Renderer(street_world, np.eye(3) * [0.0, 1.0, 1.0], 64, 48, seed=0)
