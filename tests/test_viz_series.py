"""Display arrays: sky-plot projection, truth matching, building outlines, distance along the reference."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from results_factory import curved_reference

from dr_fg.io.results_reader import BuildingFootprints, GnssSeries, GnssTruth
from dr_fg.sim.raytrace import PATH_BLOCKED, PATH_LOS, PATH_NLOS
from dr_fg.viz.series import building_wireframes, distance_along, satellite_classes, sky_xy, truth_path_class
from dr_fg.viz.style import SAT_EXCLUDED, SAT_LOS, SAT_NLOS, SAT_UNUSED, SAT_USED


def test_sky_projection_puts_north_up_and_east_right():
    el = np.radians([90.0, 0.0, 0.0, 0.0, 45.0])
    az = np.radians([123.0, 0.0, 90.0, 180.0, 270.0])
    np.testing.assert_allclose(sky_xy(el, az), [[0, 0], [0, -1], [1, 0], [0, 1], [-0.5, 0]], atol=1e-12)


def _gnss(t_s, prn, n_sat) -> GnssSeries:
    e = t_s.size
    f, b = np.zeros((e, n_sat)), np.zeros((e, n_sat), bool)
    return GnssSeries(t_s, prn, f, f, np.zeros(e, int), b, b, b[:, 0], f[:, 0])


def test_truth_is_matched_by_time_and_prn_and_unmatched_epochs_counted():
    gnss = _gnss(np.array([10.0, 10.2, 10.4, 10.6]), np.array([5, 9, 30]), 3)
    # truth columns in another order, PRN 30 absent; truth epoch 10.4 shifted by 5 ms (beyond tolerance)
    truth = GnssTruth(
        t_gps_s=np.array([9.8, 10.0, 10.2004, 10.405, 10.6]),
        prn=np.array([9, 5, 2]),
        path_class=np.array(
            [
                [1, 1, 1],
                [PATH_NLOS, PATH_LOS, 1],
                [PATH_LOS, PATH_BLOCKED, 1],
                [1, 1, 1],
                [PATH_LOS, PATH_NLOS, 1],
            ],
            dtype=np.int8,
        ),
        tracked=np.ones((5, 3), bool),
    )
    pc, n_unmatched = truth_path_class(gnss, truth)
    assert n_unmatched == 1
    np.testing.assert_array_equal(
        pc, [[PATH_LOS, PATH_NLOS, -1], [PATH_BLOCKED, PATH_LOS, -1], [-1, -1, -1], [PATH_NLOS, PATH_LOS, -1]]
    )
    cls, n = satellite_classes(gnss, truth)
    assert n == 1
    np.testing.assert_array_equal(cls[0], [SAT_LOS, SAT_NLOS, SAT_UNUSED])
    np.testing.assert_array_equal(cls[1], [SAT_UNUSED, SAT_LOS, SAT_UNUSED])  # blocked: not a LOS/NLOS path


def test_without_truth_a_signal_the_tc_heading_its_c_n0_or_its_pseudorange_left_out_is_excluded():
    base = _gnss(np.array([10.0, 10.2]), np.array([5, 9, 30]), 3)
    used = np.array([[True, False, False], [True, True, False]])
    excluded = np.array([[False, True, False], [False, False, False]])
    weak = np.array([[False, False, True], [False, False, False]])
    tc = replace(base, tc_used=used, tc_excluded=excluded)
    cls, n = satellite_classes(tc, None)
    assert n == 0
    np.testing.assert_array_equal(cls[0], [SAT_USED, SAT_EXCLUDED, SAT_UNUSED])
    np.testing.assert_array_equal(cls[1], [SAT_USED, SAT_USED, SAT_UNUSED])
    cls, _ = satellite_classes(replace(tc, tc_cn0_excluded=weak), None)
    np.testing.assert_array_equal(cls[0], [SAT_USED, SAT_EXCLUDED, SAT_EXCLUDED])
    long = np.array([[False, False, False], [False, False, True]])  # left out by its pseudorange
    cls, _ = satellite_classes(replace(tc, long_pseudorange=long), None)
    np.testing.assert_array_equal(cls[1], [SAT_USED, SAT_USED, SAT_EXCLUDED])


def test_building_wireframe_outlines_each_prism():
    fp = np.array(
        [[[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]], [[5.0, 5.0], [6.0, 5.0], [6.0, 7.0], [5.0, 7.0]]]
    )
    strips = building_wireframes(BuildingFootprints(fp, np.array([10.0, 3.0])))
    assert [s.shape for s in strips] == [(5, 3)] * 4 + [(2, 3)] * 8
    np.testing.assert_array_equal(strips[0][[0, -1]], [[0, 0, 0], [0, 0, 0]])  # closed ground ring
    np.testing.assert_array_equal(strips[3][:, 2], 3.0)  # second roof at its height
    np.testing.assert_array_equal(strips[4 + 4 + 2], [[6.0, 7.0, 0.0], [6.0, 7.0, 3.0]])  # a vertical edge
    total = sum(np.linalg.norm(np.diff(s, axis=0), axis=1).sum() for s in strips)
    assert total == 2 * 6 + 4 * 10 + 2 * 6 + 4 * 3  # per building: two rings of perimeter 6, four edges


def test_distance_along_is_the_reference_path_length_held_at_the_ends():
    ref = curved_reference(100.0, duration_s=10.0, speed_mps=6.0)
    d = distance_along(ref, np.array([90.0, 100.0, 105.0, 110.0, 120.0]))
    np.testing.assert_allclose(d, [0.0, 0.0, 30.0, 60.0, 60.0], atol=1e-9)
