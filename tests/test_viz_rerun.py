"""The rerun recording of a synthetic run, read back through rerun's own RRD reader."""

from __future__ import annotations

from collections import defaultdict

import cv2
import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader
from results_factory import FOOTPRINTS_ENU_M, HEADING_DRIFT_RADPS, HEIGHTS_M, make_run

from dr_fg.frames import wrap_angle
from dr_fg.io.results import write_tum
from dr_fg.io.results_reader import read_results
from dr_fg.sim.raytrace import PATH_LOS, PATH_NLOS
from dr_fg.viz.rerun_view import save_rrd
from dr_fg.viz.style import (
    INLIER_RGB,
    OUTLIER_RGB,
    SAT_CLASS_RGB,
    SAT_EXCLUDED,
    SAT_LOS,
    SAT_NLOS,
    SAT_UNUSED,
    SAT_USED,
)

IMAGE_STRIDE = 3


def _packed(rgb) -> int:
    """rerun's packed 0xRRGGBBAA colour of an opaque RGB triple."""
    r, g, b = rgb
    return (r << 24) | (g << 16) | (b << 8) | 255


class Recording:
    """The chunks of an .rrd file by entity path, with per-component access in time order."""

    def __init__(self, path) -> None:
        reader = RrdReader(path)
        self.n_blueprints = len(reader.blueprints())
        self.chunks = defaultdict(list)
        for chunk in reader.stream().to_chunks():
            self.chunks[chunk.entity_path].append(chunk)

    def static(self, entity: str, component: str) -> list:
        values = [
            c.to_record_batch().column(component).to_pylist()
            for c in self.chunks[entity]
            if c.is_static and component in c.to_record_batch().schema.names
        ]
        assert len(values) == 1, f"{entity}: {len(values)} static {component}"
        return values[0][0]

    def timed(self, entity: str, component: str, timeline: str = "gps_time") -> tuple[np.ndarray, list]:
        """(times, values) of every row of ``component``, sorted by time; gps_time in seconds."""
        t, v = [], []
        for c in self.chunks[entity]:
            rb = c.to_record_batch()
            if c.is_static or component not in rb.schema.names:
                continue
            col = rb.column(timeline).to_numpy()
            t.append(col.astype("timedelta64[ns]").astype(np.int64) / 1e9 if timeline == "gps_time" else col)
            v += rb.column(component).to_pylist()
        assert t, f"{entity}: no timed {component}"
        t = np.concatenate(t)
        order = np.argsort(t, kind="stable")
        return t[order], [v[i] for i in order]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    root = tmp_path_factory.mktemp("viz_rerun")
    run = make_run(root)
    results = read_results(run.results_dir)
    path = save_rrd(results, run.drive, root / "run.rrd", image_stride=IMAGE_STRIDE)
    return run, Recording(path)


def _est(m: str) -> str:
    return f"/world/est/{rr.escape_entity_path_part(m)}"


def test_blueprint_and_world_frame(recorded):
    _, rec = recorded
    assert rec.n_blueprints == 1
    assert "/world" in rec.chunks and "/world/buildings" in rec.chunks


def test_every_trajectory_is_a_static_strip_and_a_pose_per_sample(recorded):
    run, rec = recorded
    for m in run.methods:
        t_s, p, _ = run.trajectories[m]
        strip = np.array(rec.static(_est(m), "LineStrips3D:strips")[0])
        np.testing.assert_allclose(strip, p, atol=1e-3)  # float32 in the file
        t, translation = rec.timed(f"{_est(m)}/pose", "Transform3D:translation")
        assert t.size == t_s.size, m
        np.testing.assert_allclose(t, t_s, atol=1e-6)
        np.testing.assert_allclose(np.array(translation)[:, 0], p, atol=1e-3)
    ref = run.drive.reference
    t, _ = rec.timed("/world/reference/pose", "Transform3D:quaternion")
    assert t.size == ref.t_s.size
    assert len(rec.static("/world/reference", "LineStrips3D:strips")[0]) == ref.t_s.size


def test_pose_orientation_is_the_trajectory_yaw(recorded):
    run, rec = recorded
    m = "vo"
    _, _, R = run.trajectories[m]
    _, q = rec.timed(f"{_est(m)}/pose", "Transform3D:quaternion")
    q = np.array(q)[:, 0]  # (x, y, z, w), level body: rotation about up only
    yaw = 2.0 * np.arctan2(q[:, 2], q[:, 3])
    np.testing.assert_allclose(wrap_angle(yaw - np.arctan2(R[:, 1, 0], R[:, 0, 0])), 0.0, atol=1e-5)


def test_distance_timeline_follows_the_reference(recorded):
    run, rec = recorded
    d_cm, _ = rec.timed("/world/reference/pose", "Transform3D:translation", timeline="distance_cm")
    assert d_cm[0] == 0
    assert np.all(np.diff(d_cm) >= 0)
    assert d_cm[-1] == pytest.approx(100.0 * run.drive.reference.path_length_m, abs=1.0)


def test_the_receiver_positions_are_static_points(recorded):
    run, rec = recorded
    points = np.array(rec.static("/world/receiver", "Points3D:positions"))
    np.testing.assert_allclose(points, read_results(run.results_dir).gnss.rx_enu_m, atol=1e-3)


def test_buildings_are_extruded_footprints(recorded):
    _, rec = recorded
    strips = rec.static("/world/buildings", "LineStrips3D:strips")
    n = HEIGHTS_M.size
    assert len(strips) == 6 * n  # ground ring, roof ring, four edges per building
    roofs = np.array(strips[n : 2 * n])
    np.testing.assert_allclose(roofs[:, :4, :2], FOOTPRINTS_ENU_M, atol=1e-4)
    np.testing.assert_allclose(roofs[:, :, 2], np.repeat(HEIGHTS_M[:, None], 5, axis=1), atol=1e-4)


def test_camera_images_are_subsampled_and_tracks_coloured(recorded):
    run, rec = recorded
    frames = run.drive.camera.t_s
    t_img, blobs = rec.timed("/camera/image", "EncodedImage:blob")
    np.testing.assert_allclose(t_img, frames[::IMAGE_STRIDE], atol=1e-6)
    for i, blob in zip(range(0, frames.size, IMAGE_STRIDE), blobs, strict=True):
        image = cv2.imdecode(np.array(blob[0], dtype=np.uint8), cv2.IMREAD_GRAYSCALE)
        assert np.abs(image.astype(float) - run.drive.camera.image(i)).mean() < 2.0  # JPEG of that frame
    t_tr, colors = rec.timed("/camera/tracks", "Points2D:colors")
    np.testing.assert_allclose(t_tr, frames, atol=1e-6)
    _, uv = rec.timed("/camera/tracks", "Points2D:positions")
    tracks = run.tracks
    for k, (c, points) in enumerate(zip(colors, uv, strict=True)):
        rows = np.flatnonzero(tracks["frame_index"] == k)  # frame k's features, in the order listed
        np.testing.assert_allclose(points, tracks["uv_px"][rows], atol=1e-5)
        assert c == [_packed(INLIER_RGB if ok else OUTLIER_RGB) for ok in tracks["inlier"][rows]]
    assert not all(tracks["inlier"])


def test_sky_plot_has_the_observed_satellites_coloured_by_truth(recorded):
    run, rec = recorded
    g = run.gnss
    t, labels = rec.timed("/sky/satellites", "Points2D:labels")
    _, colors = rec.timed("/sky/satellites", "Points2D:colors")
    _, positions = rec.timed("/sky/satellites", "Points2D:positions")
    seen = np.isfinite(g["el_rad"])
    np.testing.assert_allclose(t, g["t_gps_s"][seen.any(axis=1)], atol=1e-6)
    rows = np.flatnonzero(seen.any(axis=1))
    for k, e in enumerate(rows):
        s = np.flatnonzero(seen[e])
        assert labels[k] == [f"G{p:02d}" for p in g["prn"][s]]
        cls = run.truth_path_class[e, s]
        expected = [_packed(SAT_CLASS_RGB[SAT_LOS if c == PATH_LOS else SAT_NLOS]) for c in cls]
        assert colors[k] == expected
        # zenith distance in the plot = 1 - el / 90 deg
        r = np.hypot(*np.array(positions[k]).T)
        np.testing.assert_allclose(r, 1.0 - g["el_rad"][e, s] / (np.pi / 2), atol=1e-6)
    assert np.isin(run.truth_path_class[seen], [PATH_LOS, PATH_NLOS]).all()


def test_heading_error_series_is_the_known_drift(recorded):
    run, rec = recorded
    t0 = run.drive.reference.t_s[0]
    for m in run.methods:
        t, err = rec.timed(f"/plots/heading_error/{rr.escape_entity_path_part(m)}", "Scalars:scalars")
        assert t.size == run.drive.reference.t_s.size
        expected = np.degrees(HEADING_DRIFT_RADPS[m] * (t - t0))
        np.testing.assert_allclose(np.array(err)[:, 0], expected, atol=0.02)


def test_satellite_counts_and_states(recorded):
    run, rec = recorded
    g = run.gnss
    for name, expected in (
        ("visible", g["n_visible"]),
        ("used", g["conv_used"].sum(axis=1)),
        ("used_tc", g["tc_used"].sum(axis=1)),
    ):
        t, v = rec.timed(f"/plots/satellites/{name}", "Scalars:scalars")
        np.testing.assert_allclose(t, g["t_gps_s"], atol=1e-6)
        np.testing.assert_array_equal(np.array(v)[:, 0], expected)
    for m, states in run.states.items():
        part = rr.escape_entity_path_part(m)
        _, ws = rec.timed(f"/plots/wheel_scale/{part}", "Scalars:scalars")
        np.testing.assert_allclose(np.array(ws)[:, 0], states["wheel_scale"], rtol=1e-12)
        _, gb = rec.timed(f"/plots/gyro_bias/{part}", "Scalars:scalars")
        np.testing.assert_allclose(np.array(gb)[:, 0], np.degrees(states["gyro_bias_radps"]), rtol=1e-12)
        if "clock_drift_mps" in states:
            _, cd = rec.timed(f"/plots/clock_drift/{part}", "Scalars:scalars")
            np.testing.assert_allclose(np.array(cd)[:, 0], states["clock_drift_mps"], rtol=1e-12)
    assert "/plots/clock_drift/vo\\+gps-tc" not in rec.chunks  # that method estimates no clock
    acc = g["tc_accepted"]
    for group, key, factor in (
        ("tc_sigma", "tc_sigma_rad", np.degrees(1.0)),
        ("tc_scale_error", "tc_speed_scale_error", 100.0),
    ):
        t, v = rec.timed(f"/plots/{group}/tc", "Scalars:scalars")
        np.testing.assert_allclose(t, g["t_gps_s"][acc], atol=1e-6)
        np.testing.assert_allclose(np.array(v)[:, 0], factor * g[key][acc], rtol=1e-12)


def test_run_without_tc_arrays_or_truth(tmp_path):
    """No truth: satellites coloured by the estimator (conventional, as no TC choices were kept); shared
    calibration states get their own series; a trajectory outside the reference gets a note instead of a
    heading-error series."""
    run = make_run(tmp_path, with_truth=False)
    gnss = dict(np.load(run.results_dir / "gnss.npz"))
    for key in [k for k in gnss if k.startswith("tc_")]:
        del gnss[key]
    np.savez(run.results_dir / "gnss.npz", **gnss)
    t = run.trajectories["vo"][0]
    np.savez(run.results_dir / "states_calibration.npz", t_s=t, wheel_scale=np.full(t.size, 1.01))
    _, p, R = run.trajectories["vo+gps"]
    write_tum(run.results_dir / "trajectory_vo+gps.tum", t[: p.shape[0]] + 1000.0, p, R)
    rec = Recording(save_rrd(read_results(run.results_dir), run.drive, tmp_path / "r.rrd"))

    assert "/world/buildings" not in rec.chunks and "/plots/satellites/used_tc" not in rec.chunks
    assert "/plots/tc_sigma/tc" not in rec.chunks and "/plots/tc_scale_error/tc" not in rec.chunks
    _, colors = rec.timed("/sky/satellites", "Points2D:colors")
    seen = np.isfinite(gnss["el_rad"])
    expected = np.select([gnss["conv_excluded"], gnss["conv_used"]], [SAT_EXCLUDED, SAT_USED], SAT_UNUSED)
    flat = [c for row in colors for c in row]
    assert flat == [_packed(SAT_CLASS_RGB[k]) for k in expected[seen]]
    _, ws = rec.timed("/plots/wheel_scale/calibration", "Scalars:scalars")
    np.testing.assert_array_equal(np.array(ws)[:, 0], 1.01)
    (note,) = rec.static("/notes/vo\\+gps", "TextLog:text")
    assert note.startswith("vo+gps: no heading error") and "share fewer than two samples" in note
    assert "/plots/heading_error/vo\\+gps" not in rec.chunks and "/plots/heading_error/vo" in rec.chunks
