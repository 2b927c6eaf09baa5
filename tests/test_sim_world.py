"""The simulator's world model: validation, facade geometry and the procedural building layout."""

from __future__ import annotations

import numpy as np
import pymap3d
import pytest
from conftest import shared_path
from matplotlib.path import Path as MplPath

from dr_fg.errors import DataError
from dr_fg.sim.world import Buildings, Road, World, facades, lay_buildings_along, roof_polygons

CANYON = dict(
    height_range_m=(20.0, 150.0),
    block_length_range_m=(20.0, 60.0),
    depth_range_m=(15.0, 30.0),
    gap_range_m=(5.0, 15.0),
)


def box(x0, y0, x1, y1, h=10.0) -> Buildings:
    fp = np.array([[[x0, y0], [x1, y0], [x1, y1], [x0, y1]]], dtype=float)
    return Buildings(footprint_enu_m=fp, height_m=np.array([h]), seed_id=np.array([7]))


# ---- independent geometry used as the oracle -------------------------------------------------------


def dense_route(c: np.ndarray, width_m, step_m: float = 0.25):
    """Route points every ``step_m`` and the half carriageway width there."""
    seg = np.linalg.norm(np.diff(c, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-6])
    c, w = c[keep], np.broadcast_to(np.asarray(width_m, float), (len(keep),))[keep]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(c, axis=0), axis=1))])
    ss = np.arange(0.0, s[-1], step_m)
    return np.column_stack([np.interp(ss, s, c[:, 0]), np.interp(ss, s, c[:, 1])]), 0.5 * np.interp(ss, s, w)


def signed_distance(p: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance of points (P, 2) to a polygon's boundary, negative inside (matplotlib containment)."""
    d = np.full(len(p), np.inf)
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        e = b - a
        t = np.clip((p - a) @ e / (e @ e), 0.0, 1.0)
        d = np.minimum(d, np.linalg.norm(p - (a + t[:, None] * e), axis=1))
    return np.where(MplPath(poly).contains_points(p), -d, d)


def assert_clear_of_road(b: Buildings, c: np.ndarray, width_m) -> None:
    p, half_w = dense_route(c, width_m)
    for k, fp in enumerate(b.footprint_enu_m):
        near = np.linalg.norm(p - fp.mean(axis=0), axis=1) < 400.0
        margin = signed_distance(p[near], fp) - half_w[near]
        assert margin.min() > 0.0, f"building {k} intrudes {-margin.min():.2f} m into the carriageway"


def segments_cross(a0, a1, b0, b1) -> bool:
    def orient(p, q, r):
        return (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])

    o1, o2, o3, o4 = orient(a0, a1, b0), orient(a0, a1, b1), orient(b0, b1, a0), orient(b0, b1, a1)
    return o1 * o2 < -1e-9 and o3 * o4 < -1e-9


def assert_no_overlap(b: Buildings) -> None:
    fp = b.footprint_enu_m
    centre = fp.mean(axis=1)
    radius = np.linalg.norm(fp - centre[:, None], axis=2).max(axis=1)
    for i in range(len(fp)):
        for j in range(i + 1, len(fp)):
            if np.linalg.norm(centre[i] - centre[j]) >= radius[i] + radius[j]:
                continue
            # Shrink by 1 cm so that touching walls do not count.
            for p, q in ((fp[i], fp[j]), (fp[j], fp[i])):
                assert not MplPath(q).contains_points(p, radius=-0.01).any(), f"buildings {i}, {j} overlap"
            for a in range(4):
                for c in range(4):
                    assert not segments_cross(fp[i][a], fp[i][(a + 1) % 4], fp[j][c], fp[j][(c + 1) % 4]), (
                        f"walls of buildings {i} and {j} cross"
                    )


def assert_rectangles_in_ranges(b: Buildings) -> None:
    edge = np.linalg.norm(np.roll(b.footprint_enu_m, -1, axis=1) - b.footprint_enu_m, axis=2)
    np.testing.assert_allclose(edge[:, 0], edge[:, 2], atol=1e-9)
    np.testing.assert_allclose(edge[:, 1], edge[:, 3], atol=1e-9)
    e = np.roll(b.footprint_enu_m, -1, axis=1) - b.footprint_enu_m
    np.testing.assert_allclose(np.einsum("nkd,nkd->nk", e, np.roll(e, -1, axis=1)), 0.0, atol=1e-6)
    lo, hi = CANYON["height_range_m"]
    assert np.all((b.height_m >= lo) & (b.height_m <= hi))
    # Along the street a block is at most the longest block (its chord); its depth at most the deepest.
    assert np.all(edge.min(axis=1) <= CANYON["depth_range_m"][1] + 1e-9)
    longest = max(CANYON["block_length_range_m"][1], CANYON["depth_range_m"][1])
    assert np.all(edge.max(axis=1) <= longest + 1e-9)


# ---- containers --------------------------------------------------------------------------------


def test_facades_of_a_box_face_outwards_left_to_right():
    f = facades(box(0.0, 0.0, 4.0, 2.0, h=12.0))
    f.check()
    assert len(f) == 4
    np.testing.assert_allclose(f.normal_enu, [[0, -1, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0]], atol=1e-12)
    np.testing.assert_allclose(f.width_m, [4, 2, 4, 2])
    np.testing.assert_allclose(f.height_m, 12.0)
    np.testing.assert_array_equal(f.building_index, 0)
    # South wall: seen from the south, bottom-left is the west end.
    np.testing.assert_allclose(f.corners_enu_m[0], [[0, 0, 0], [4, 0, 0], [4, 0, 12], [0, 0, 12]])
    np.testing.assert_allclose(f.origin_enu_m, f.corners_enu_m[:, 0])
    # Seen from outside (looking along -normal, up = +u), the right-hand direction is u_axis.
    right = np.cross(-f.normal_enu, [0.0, 0.0, 1.0])
    np.testing.assert_allclose(right, f.u_axis, atol=1e-12)
    np.testing.assert_allclose(f.corners_enu_m[:, 1] - f.corners_enu_m[:, 0], f.u_axis * f.width_m[:, None])


def test_facades_of_laid_buildings_point_away_from_their_building():
    c = np.array([[0.0, 0.0], [300.0, 0.0]])
    b = lay_buildings_along(c, street_width_m=10.0, rng=np.random.default_rng(3), **CANYON)
    f = facades(b)
    f.check()
    centroid = b.footprint_enu_m.mean(axis=1)[f.building_index]
    wall_mid = f.corners_enu_m[:, :2, :2].mean(axis=1)
    assert np.all(np.einsum("fd,fd->f", wall_mid - centroid, f.normal_enu[:, :2]) > 0)
    np.testing.assert_allclose(np.linalg.norm(f.normal_enu, axis=1), 1.0)
    np.testing.assert_allclose(f.normal_enu[:, 2], 0.0)


def test_roof_polygons_lift_footprints():
    b = box(1.0, 2.0, 3.0, 5.0, h=33.0)
    roof = roof_polygons(b)
    assert roof.shape == (1, 4, 3)
    np.testing.assert_allclose(roof[..., :2], b.footprint_enu_m)
    np.testing.assert_allclose(roof[..., 2], 33.0)


@pytest.mark.parametrize(
    ("footprint", "height", "seed", "match"),
    [
        ([[[0, 0], [0, 1], [1, 1], [1, 0]]], [5.0], [1], "counter-clockwise"),
        ([[[0, 0], [1, 0], [1, 1], [0, 1]]], [0.0], [1], "non-positive height"),
        ([[[0, 0], [1, 0], [1, 1], [0, 1]]], [-3.0], [1], "non-positive height"),
        ([[[0, 0], [1, 0], [1, np.nan], [0, 1]]], [5.0], [1], "NaN"),
        ([[[0, 0], [1, 0], [1, 1], [0, 1]]], [np.inf], [1], "NaN or inf"),
        ([[[0, 0], [1, 0], [1, 1]]], [5.0], [1], r"\(N, 4, 2\)"),
        ([[[0, 0], [1, 0], [1, 1], [0, 1]]], [5.0, 6.0], [1], "height_m"),
        ([[[0, 0], [1, 0], [1, 1], [0, 1]]], [5.0], [1.5], "integer"),
        ([[[0, 0], [2, 0], [0.5, 0.5], [0, 2]]], [5.0], [1], "convex"),
    ],
)
def test_buildings_check_rejects_bad_input(footprint, height, seed, match):
    b = Buildings(np.array(footprint, float), np.array(height, float), np.array(seed))
    with pytest.raises(DataError, match=match):
        b.check()


def test_road_and_world_check():
    good = Road(np.array([[0.0, 0.0], [10.0, 0.0]]), np.array([8.0, 8.0]))
    World(box(0, 5, 1, 6), good).check()
    for road, match in [
        (Road(np.array([[0.0, 0.0]]), np.array([8.0])), "M >= 2"),
        (Road(np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([8.0])), "width_m"),
        (Road(np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([8.0, 0.0])), "non-positive width"),
        (Road(np.array([[0.0, 0.0], [0.0, 0.0]]), np.array([8.0, 8.0])), "coincide"),
        (Road(np.array([[0.0, 0.0], [np.nan, 0.0]]), np.array([8.0, 8.0])), "NaN"),
    ]:
        with pytest.raises(DataError, match=match):
            World(box(0, 5, 1, 6), road).check()


# ---- procedural layout ---------------------------------------------------------------------------


def test_straight_street_is_lined_on_both_sides_and_clear():
    c = np.array([[0.0, 0.0], [500.0, 0.0]])
    b = lay_buildings_along(c, street_width_m=14.0, rng=np.random.default_rng(0), **CANYON)
    assert_clear_of_road(b, c, 14.0)
    assert_no_overlap(b)
    assert_rectangles_in_ranges(b)
    north = b.footprint_enu_m[:, :, 1].min(axis=1) > 0
    south = b.footprint_enu_m[:, :, 1].max(axis=1) < 0
    assert np.all(north | south)
    # Blocks of 20-60 m with 5-15 m gaps cover 500 m with about 12 blocks per side.
    assert 8 <= north.sum() <= 18 and 8 <= south.sum() <= 18
    # The fronts stand at the carriageway edge plus the sidewalk (7 m + 3 m), facing the street.
    np.testing.assert_allclose(b.footprint_enu_m[north, :, 1].min(axis=1), 10.0, atol=1e-9)
    np.testing.assert_allclose(b.footprint_enu_m[south, :, 1].max(axis=1), -10.0, atol=1e-9)


def test_square_loop_with_right_angle_corners():
    c = np.array([[0.0, 0.0], [200.0, 0.0], [200.0, 200.0], [0.0, 200.0], [0.0, 0.0]])
    b = lay_buildings_along(c, street_width_m=12.0, rng=np.random.default_rng(5), **CANYON)
    assert len(b) > 20
    assert_clear_of_road(b, c, 12.0)
    assert_no_overlap(b)
    assert_rectangles_in_ranges(b)


def test_varying_width_and_curves():
    s = np.linspace(0.0, 1500.0, 600)
    c = np.column_stack([s, 60.0 * np.sin(s / 90.0)])
    width = 8.0 + 10.0 * (s / s[-1])
    b = lay_buildings_along(c, street_width_m=width, rng=np.random.default_rng(11), **CANYON)
    assert len(b) > 30
    assert_clear_of_road(b, c, width)
    assert_no_overlap(b)


def test_layout_is_a_function_of_the_seed():
    c = np.array([[0.0, 0.0], [300.0, 0.0], [300.0, 300.0]])
    a = lay_buildings_along(c, street_width_m=12.0, rng=np.random.default_rng(9), **CANYON)
    b = lay_buildings_along(c, street_width_m=12.0, rng=np.random.default_rng(9), **CANYON)
    d = lay_buildings_along(c, street_width_m=12.0, rng=np.random.default_rng(10), **CANYON)
    np.testing.assert_array_equal(a.footprint_enu_m, b.footprint_enu_m)
    np.testing.assert_array_equal(a.seed_id, b.seed_id)
    assert a.footprint_enu_m.shape != d.footprint_enu_m.shape or not np.array_equal(a.height_m, d.height_m)


def test_nagoya_reference_path_is_lined_and_clear():
    ref = np.genfromtxt(
        shared_path("trajectories", "nagoya_taroz", "reference.csv"), delimiter=",", skip_header=1
    )
    e, n, _ = pymap3d.geodetic2enu(ref[:, 2], ref[:, 3], ref[:, 4], ref[0, 2], ref[0, 3], ref[0, 4])
    c = np.column_stack([e, n])
    b = lay_buildings_along(c, street_width_m=12.0, rng=np.random.default_rng(2), **CANYON)
    # 4.4 km with both sides lined: well over a hundred blocks.
    assert len(b) > 120
    assert_clear_of_road(b, c, 12.0)
    assert_no_overlap(b)
    assert_rectangles_in_ranges(b)


def test_layout_rejects_bad_arguments():
    c = np.array([[0.0, 0.0], [100.0, 0.0]])
    with pytest.raises(DataError, match="height_range_m"):
        lay_buildings_along(
            c, street_width_m=10.0, rng=np.random.default_rng(0), **{**CANYON, "height_range_m": (50.0, 20.0)}
        )
    with pytest.raises(DataError, match="centreline"):
        lay_buildings_along(c[:1], street_width_m=10.0, rng=np.random.default_rng(0), **CANYON)
    with pytest.raises(DataError, match="non-positive width"):
        lay_buildings_along(c, street_width_m=np.array([10.0, -1.0]), rng=np.random.default_rng(0), **CANYON)


def test_streets_continue_through_a_corner_and_past_the_ends():
    c = np.array([[0.0, 0.0], [200.0, 0.0], [200.0, 200.0]])
    b = lay_buildings_along(c, street_width_m=12.0, rng=np.random.default_rng(8), **CANYON)
    assert_clear_of_road(b, c, 12.0)
    assert_no_overlap(b)
    # The continuation of the first street east of the corner, and the one before its start, are kept
    # clear too, and lined on both sides.
    for street, region in (
        (np.array([[200.0, 0.0], [320.0, 0.0]]), lambda e, n: e > 240.0),
        (np.array([[-120.0, 0.0], [0.0, 0.0]]), lambda e, n: e < -10.0),
        (np.array([[200.0, -120.0], [200.0, 0.0]]), lambda e, n: n < -10.0),
    ):
        assert_clear_of_road(b, street, 12.0)
        e, n = b.footprint_enu_m.mean(axis=1).T
        along = street[1] - street[0]
        # Signed distance from the street's line, left positive.
        lateral = (along[0] * (n - street[0, 1]) - along[1] * (e - street[0, 0])) / np.linalg.norm(along)
        side = np.sign(lateral)
        mine = region(e, n) & (np.abs(lateral) < 45.0)
        assert (side[mine] > 0).any() and (side[mine] < 0).any()
    plain = lay_buildings_along(
        c, street_width_m=12.0, rng=np.random.default_rng(8), cross_street_m=0.0, **CANYON
    )
    e, n = plain.footprint_enu_m.mean(axis=1).T
    assert not np.any((e > 240.0) & (np.abs(n) < 45.0))
    assert not np.any(e < -10.0)


def test_hairpin_leaves_the_narrow_strip_between_the_passes_empty_or_shallow():
    # Two passes 30 m apart: between them only 30 - 2 * (6 + 3) = 12 m are free, less than the
    # shallowest block (15 m), so no block may stand there.
    c = np.array([[0.0, 0.0], [200.0, 0.0], [200.0, 30.0], [0.0, 30.0]])
    b = lay_buildings_along(c, street_width_m=12.0, rng=np.random.default_rng(1), **CANYON)
    assert_clear_of_road(b, c, 12.0)
    assert_no_overlap(b)
    n = b.footprint_enu_m[:, :, 1]
    e = b.footprint_enu_m[:, :, 0]
    between = (n.min(axis=1) > 0.0) & (n.max(axis=1) < 30.0) & (e.max(axis=1) < 190.0)
    assert not between.any()
    assert len(b) > 10
