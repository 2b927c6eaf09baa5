"""Report figures of a synthetic run: what each figure draws, and the PNGs written."""

from __future__ import annotations

import dataclasses

import matplotlib.image
import numpy as np
import pytest
from matplotlib.collections import PolyCollection
from matplotlib.patches import Rectangle
from results_factory import FOOTPRINTS_ENU_M, HEADING_DRIFT_RADPS, make_run, write_results

from dr_fg.io import load_drive
from dr_fg.io.results import write_tum
from dr_fg.io.results_reader import read_results
from dr_fg.viz.report import PAPER_ERROR_PER_100M_M, build_figures, make_report


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return make_run(tmp_path_factory.mktemp("viz_report"))


@pytest.fixture(scope="module")
def figures(run):
    return build_figures(read_results(run.results_dir), run.drive)


def _method_lines(ax) -> dict:
    return {line.get_label(): line for line in ax.get_lines() if not line.get_label().startswith("_")}


def _legend(ax) -> list[str]:
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_all_four_figures_for_a_complete_run(figures):
    assert list(figures) == [
        "fig11_availability",
        "fig12_error_vs_distance",
        "fig13_error_per_100m",
        "trajectories",
    ]


def test_fig11_counts_bands_and_availability_bars(run, figures):
    g = run.gnss
    ax_sat, ax_band, ax_bar = figures["fig11_availability"].axes
    lines = _method_lines(ax_sat)
    assert list(lines) == ["visible", "used (conventional)", "used (TC)"]
    np.testing.assert_array_equal(lines["visible"].get_ydata(), g["n_visible"])
    np.testing.assert_array_equal(lines["used (TC)"].get_ydata(), g["tc_used"].sum(axis=1))
    assert ax_sat.get_xlabel() == "time [s]" and ax_sat.get_ylabel() == "satellites [-]"
    assert sum(isinstance(c, PolyCollection) for c in ax_band.collections) == 2
    # bars: per visible count, conventional then TC, the fraction of epochs with an accepted heading
    bars = [p for p in ax_bar.patches if isinstance(p, Rectangle)]
    n = np.arange(g["n_visible"].max() + 1)
    assert len(bars) == 2 * n.size
    for accepted, group in ((g["conv_valid"], bars[: n.size]), (g["tc_accepted"], bars[n.size :])):
        for k, bar in zip(n, group, strict=True):
            sel = g["n_visible"] == k
            expected = 100.0 * accepted[sel].mean() if sel.any() else np.nan
            np.testing.assert_allclose(bar.get_height(), expected)
    assert ax_bar.get_ylabel() == "heading availability [%]"
    assert _legend(ax_bar) == ["conventional", "TC"]


def test_fig12_one_curve_per_method_with_the_known_errors(run, figures):
    ax_head, ax_pos = figures["fig12_error_vs_distance"].axes
    t_ref = run.drive.reference.t_s
    for ax in (ax_head, ax_pos):
        assert list(_method_lines(ax)) == list(run.methods)
        assert _legend(ax) == list(run.methods)
        assert ax.get_xlabel() == "distance [m]"
    assert ax_head.get_ylabel() == "heading error [deg]" and ax_pos.get_ylabel() == "position error [m]"
    heading, position = _method_lines(ax_head), _method_lines(ax_pos)
    for m in run.methods:
        expected = np.degrees(HEADING_DRIFT_RADPS[m] * (t_ref - t_ref[0]))
        np.testing.assert_allclose(heading[m].get_ydata(), expected, atol=0.02)
        # both end at the reference's last sample: the whole path length, the end-point distance
        assert heading[m].get_xdata()[-1] == pytest.approx(run.drive.reference.path_length_m)
        end_error_m = np.linalg.norm(run.trajectories[m][1][-1, :2] - run.drive.reference.p_enu_m[-1, :2])
        assert position[m].get_ydata()[-1] == pytest.approx(end_error_m, abs=1e-5)
    # the drift-free method follows the reference (to the chord error of its 4 Hz poses in the turn)
    assert np.abs(position["joint"].get_ydata()).max() < 0.01
    assert position["vo"].get_ydata()[-1] > 1.0


def test_fig13_one_bar_per_method_from_the_metrics(run, figures):
    ax = figures["fig13_error_per_100m"].axes[0]
    bars = [p for p in ax.patches if isinstance(p, Rectangle)]
    heights = [b.get_height() for b in bars]
    np.testing.assert_allclose(heights, [run.metrics["methods"][m]["error_per_100m_m"] for m in run.methods])
    assert [t.get_text() for t in ax.get_xticklabels()] == list(run.methods)
    assert ax.get_ylabel() == "error per 100 m [m]"
    paper = ax.collections[0].get_offsets()
    expected = [
        (i, PAPER_ERROR_PER_100M_M[m]) for i, m in enumerate(run.methods) if m in PAPER_ERROR_PER_100M_M
    ]
    np.testing.assert_allclose(paper, expected)


def test_trajectories_over_the_reference_and_buildings(run, figures):
    ax = figures["trajectories"].axes[0]
    lines = _method_lines(ax)
    assert list(lines) == ["reference", *run.methods]
    for m in run.methods:
        np.testing.assert_allclose(lines[m].get_xydata(), run.trajectories[m][1][:, :2], atol=1e-6)
    assert ax.get_aspect() == 1.0
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("east [m]", "north [m]")
    (buildings,) = [c for c in ax.collections if isinstance(c, PolyCollection)]
    np.testing.assert_allclose([p.vertices[:4] for p in buildings.get_paths()], FOOTPRINTS_ENU_M)
    assert _legend(ax) == ["buildings", "reference", *run.methods]


def test_make_report_writes_nonblank_pngs(run, tmp_path):
    paths = make_report(read_results(run.results_dir), run.drive, tmp_path / "figs")
    assert [p.name for p in paths] == [
        "fig11_availability.png",
        "fig12_error_vs_distance.png",
        "fig13_error_per_100m.png",
        "trajectories.png",
    ]
    for p in paths:
        img = matplotlib.image.imread(p)
        assert img.shape[0] > 300 and img.shape[1] > 300
        assert img[..., :3].std() > 0.05, p  # not a blank canvas
        rgb = np.round(255 * img[..., :3]).astype(np.uint32)
        assert np.unique((rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]).size > 20, p  # many colours


def test_short_run_without_gnss_or_metrics(tmp_path):
    """The tiny on-disk drive (50 m, no complete 100 m piece), results without gnss.npz and metrics.json:
    only the figures that data supports, into <run>/figures by default."""
    from drive_factory import make_drive

    drive = load_drive(make_drive(tmp_path / "drive").root)
    run = write_results(tmp_path / "run", drive, with_gnss=False, with_metrics=False)
    paths = make_report(read_results(run.results_dir), drive)
    assert [p.relative_to(run.results_dir).as_posix() for p in paths] == [
        "figures/fig12_error_vs_distance.png",
        "figures/trajectories.png",
    ]
    no_drive = build_figures(read_results(run.results_dir))
    assert list(no_drive) == ["trajectories"]
    assert list(_method_lines(no_drive["trajectories"].axes[0])) == list(run.methods)


def test_fig13_marks_a_method_without_a_complete_piece(tmp_path):
    from drive_factory import make_drive

    drive = load_drive(make_drive(tmp_path / "drive").root)
    run = write_results(tmp_path / "run", drive)
    assert all(v["error_per_100m_m"] is None for v in run.metrics["methods"].values())
    ax = build_figures(read_results(run.results_dir), drive)["fig13_error_per_100m"].axes[0]
    bars = [p for p in ax.patches if isinstance(p, Rectangle)]
    assert len(bars) == len(run.methods) and all(np.isnan(b.get_height()) for b in bars)
    assert [t.get_text() for t in ax.texts] == ["n/a"] * len(run.methods)
    assert dataclasses.is_dataclass(drive)


def test_without_tc_arrays_and_a_trajectory_outside_the_reference(tmp_path):
    run = make_run(tmp_path)
    gnss = dict(np.load(run.results_dir / "gnss.npz"))
    for key in [k for k in gnss if k.startswith("tc_")]:
        del gnss[key]
    np.savez(run.results_dir / "gnss.npz", **gnss)
    t, p, R = run.trajectories["vo+gps"]
    write_tum(run.results_dir / "trajectory_vo+gps.tum", t + 1000.0, p, R)
    figs = build_figures(read_results(run.results_dir), run.drive)

    ax_sat, ax_band, ax_bar = figs["fig11_availability"].axes
    assert list(_method_lines(ax_sat)) == ["visible", "used (conventional)"]
    assert _legend(ax_bar) == ["conventional"] and len(ax_band.collections) == 1
    assert [t.get_text() for t in ax_band.get_yticklabels()] == ["conventional"]
    ax_head, _ = figs["fig12_error_vs_distance"].axes
    lines = _method_lines(ax_head)
    assert len(lines) == len(run.methods)
    (label,) = [k for k in lines if k.startswith("vo+gps ")]
    assert "not compared" in label and lines[label].get_xydata().size == 0
