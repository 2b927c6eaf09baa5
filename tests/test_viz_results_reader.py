"""Reading a results folder and a drive's truth back: what was written, and one-line errors for bad files."""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pytest
from drive_factory import expect_data_error
from results_factory import FOOTPRINTS_ENU_M, HEIGHTS_M, TRUTH_PRNS, make_run

from dr_fg.errors import DataError
from dr_fg.io.results import write_toml
from dr_fg.io.results_reader import read_drive_truth, read_results


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    return make_run(tmp_path_factory.mktemp("viz_reader"))


@pytest.fixture
def copy(written, tmp_path):
    """A private copy of the results folder, to break."""
    return shutil.copytree(written.results_dir, tmp_path / "run")


def test_everything_written_is_read_back(written):
    r = read_results(written.results_dir)
    assert r.methods == written.methods
    assert r.drive_path == written.drive.path.resolve() and r.drive_name == written.drive.name
    for m in written.methods:
        t, p, R = written.trajectories[m]
        np.testing.assert_allclose(r.trajectories[m].t_s, t, atol=1e-9)
        np.testing.assert_allclose(r.trajectories[m].p_enu_m, p, atol=1e-6)
        np.testing.assert_allclose(r.trajectories[m].R_enu_body, R, atol=1e-8)
    for key, value in written.gnss.items():
        np.testing.assert_array_equal(getattr(r.gnss, key), value)
    assert r.gnss.joint_rejected is None
    assert set(r.states) == set(written.states)
    for m, series in written.states.items():
        assert set(r.states[m].series) == set(series)
        for key, value in series.items():
            np.testing.assert_array_equal(r.states[m].series[key], value)
    for key, value in written.tracks.items():
        np.testing.assert_array_equal(getattr(r.vo_tracks, key), value)
    assert r.metrics["methods"]["vo"]["n_pieces"] == written.metrics["methods"]["vo"]["n_pieces"]
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.methods = ()
    with pytest.raises(TypeError):
        r.trajectories["vo"] = None


def test_drive_truth_is_read_where_present(written, tmp_path):
    truth = read_drive_truth(written.drive.path)
    np.testing.assert_array_equal(truth.buildings.footprint_enu_m, FOOTPRINTS_ENU_M)
    np.testing.assert_array_equal(truth.buildings.height_m, HEIGHTS_M)
    np.testing.assert_array_equal(truth.gnss.prn, TRUTH_PRNS)
    assert truth.gnss.path_class.shape == (written.gnss["t_gps_s"].size, TRUTH_PRNS.size)
    empty = read_drive_truth(tmp_path)
    assert empty.buildings is None and empty.gnss is None


def test_missing_run_toml(tmp_path):
    with pytest.raises(DataError) as info:
        read_results(tmp_path)
    expect_data_error(info, tmp_path / "run.toml", "not a results folder")


def test_missing_trajectory_names_the_file(copy):
    (copy / "trajectory_vo+gps.tum").unlink()
    with pytest.raises(DataError) as info:
        read_results(copy)
    expect_data_error(info, copy / "trajectory_vo+gps.tum", "'vo+gps' is missing")


def test_run_toml_without_methods(copy):
    write_toml(copy / "run.toml", {"drive": {"path": "/x"}})
    with pytest.raises(DataError) as info:
        read_results(copy)
    expect_data_error(info, copy / "run.toml", "'methods'")


def test_relative_drive_path_is_taken_from_the_run_folder(copy, written):
    write_toml(copy / "run.toml", {"methods": list(written.methods), "drive": {"path": "../drive"}})
    r = read_results(copy)
    assert r.drive_path == copy / "../drive" and r.drive_name is None


def test_methods_from_the_resolved_configuration(copy, written):
    """The pipeline writes its configuration under [config]; a top-level list must then agree."""
    write_toml(copy / "run.toml", {"drive": {"path": "/d"}, "config": {"methods": list(written.methods)}})
    assert read_results(copy).methods == written.methods
    write_toml(copy / "run.toml", {"methods": ["vo"], "config": {"methods": list(written.methods)}})
    with pytest.raises(DataError) as info:
        read_results(copy)
    expect_data_error(info, copy / "run.toml", "disagree")


def _rewrite_npz(path, **changes):
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    arrays.update(changes)
    np.savez(path, **{k: v for k, v in arrays.items() if v is not None})


def test_gnss_series_shape_mismatch_names_the_key(copy, written):
    _rewrite_npz(copy / "gnss.npz", tc_used=written.gnss["tc_used"][:, :-1])
    with pytest.raises(DataError) as info:
        read_results(copy)
    expect_data_error(info, copy / "gnss.npz", "'tc_used'")


def test_a_tc_reason_that_contradicts_the_acceptance_names_the_epoch(copy, written):
    reason = written.gnss["tc_reason"].copy()
    k = int(np.flatnonzero(written.gnss["tc_accepted"])[3])
    reason[k] = 8  # rejected as unreliable, yet tc_accepted says accepted
    _rewrite_npz(copy / "gnss.npz", tc_reason=reason)
    with pytest.raises(DataError) as info:
        read_results(copy)
    expect_data_error(info, copy / "gnss.npz", "tc_reason must be 0 exactly where", epoch=k)
    reason[k] = 0
    j = int(np.flatnonzero(~written.gnss["tc_accepted"])[0])
    reason[j] = -1
    _rewrite_npz(copy / "gnss.npz", tc_reason=reason)
    with pytest.raises(DataError) as info:
        read_results(copy)
    expect_data_error(info, copy / "gnss.npz", "a positive code elsewhere", epoch=j)


def test_gnss_series_unknown_and_missing_keys(copy, written):
    _rewrite_npz(copy / "gnss.npz", tc_acepted=written.gnss["tc_accepted"])
    with pytest.raises(DataError) as info:
        read_results(copy)
    expect_data_error(info, copy / "gnss.npz", "unknown arrays ['tc_acepted']")
    _rewrite_npz(copy / "gnss.npz", tc_acepted=None, conv_valid=None)
    with pytest.raises(DataError) as info:
        read_results(copy)
    expect_data_error(info, copy / "gnss.npz", "missing arrays ['conv_valid']")


def test_gnss_series_bool_as_float_is_refused(copy, written):
    _rewrite_npz(copy / "gnss.npz", conv_valid=written.gnss["conv_valid"].astype(float))
    with pytest.raises(DataError) as info:
        read_results(copy)
    expect_data_error(info, copy / "gnss.npz", "'conv_valid' has dtype float64, expected bool")


def test_gnss_time_must_increase(copy, written):
    t = written.gnss["t_gps_s"].copy()
    t[5] = t[4]
    _rewrite_npz(copy / "gnss.npz", t_gps_s=t)
    with pytest.raises(DataError) as info:
        read_results(copy)
    expect_data_error(info, copy / "gnss.npz", "t_gps_s does not increase", epoch=5)


def test_track_frame_index_out_of_range(copy, written):
    fi = written.tracks["frame_index"].copy()
    fi[3] = written.tracks["frame_t_s"].size
    _rewrite_npz(copy / "vo_tracks.npz", frame_index=fi)
    with pytest.raises(DataError) as info:
        read_results(copy)
    expect_data_error(info, copy / "vo_tracks.npz", "at row 3 is not a frame")


def test_states_with_a_misspelt_series(copy):
    _rewrite_npz(copy / "states_joint.npz", wheel_scale=None, wheelscale=np.ones(3))
    with pytest.raises(DataError) as info:
        read_results(copy)
    expect_data_error(info, copy / "states_joint.npz", "unknown arrays ['wheelscale']")


def test_not_an_npz(copy):
    (copy / "gnss.npz").write_text("hello")
    with pytest.raises(DataError) as info:
        read_results(copy)
    expect_data_error(info, copy / "gnss.npz", "not a readable numpy .npz file")


def test_metrics_of_an_unknown_method_or_not_an_object(copy):
    (copy / "metrics.json").write_text('{"methods": {"vo": {}, "lidar": {}}}')
    with pytest.raises(DataError) as info:
        read_results(copy)
    expect_data_error(info, copy / "metrics.json", "'lidar', which run.toml does not list")
    (copy / "metrics.json").write_text('{"methods": {"vo": 3}}')
    with pytest.raises(DataError) as info:
        read_results(copy)
    expect_data_error(info, copy / "metrics.json", "metrics of method 'vo' are not an object")
    (copy / "metrics.json").write_text('{"methods": \n nope}')
    with pytest.raises(DataError) as info:
        read_results(copy)
    expect_data_error(info, copy / "metrics.json", "invalid JSON", row=2)


def test_without_tc_arrays_and_with_shared_calibration_states(copy, written):
    """A run without a TC method keeps no tc_* arrays; shared calibration states have their own file."""
    tc_keys = [k for k in written.gnss if k.startswith("tc_")]
    _rewrite_npz(copy / "gnss.npz", **dict.fromkeys(tc_keys))
    t = written.trajectories["vo"][0]
    np.savez(copy / "states_calibration.npz", t_s=t, wheel_scale=np.full(t.size, 1.01))
    r = read_results(copy)
    assert all(getattr(r.gnss, k) is None for k in tc_keys)
    np.testing.assert_array_equal(r.gnss.conv_valid, written.gnss["conv_valid"])
    assert set(r.states) == {"calibration", *written.states}
    np.testing.assert_array_equal(r.states["calibration"].series["wheel_scale"], np.full(t.size, 1.01))


def test_malformed_buildings(tmp_path):
    (tmp_path / "truth").mkdir()
    (tmp_path / "truth" / "buildings.json").write_text(
        '{"footprint_enu_m": [[[0, 0], [1, 0], [1, 1], [0, 1]]], "height_m": [3, 4]}'
    )
    with pytest.raises(DataError) as info:
        read_drive_truth(tmp_path)
    expect_data_error(info, tmp_path / "truth" / "buildings.json", "1 footprints but 2 heights")
