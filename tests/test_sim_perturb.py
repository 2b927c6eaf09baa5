"""Nudged frames (dr_fg.sim.perturb) and the cached drive's fingerprint of the libraries it depends on."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from drive_factory import make_drive

from dr_fg.errors import ConfigError
from dr_fg.io import load_drive
from dr_fg.sim.perturb import nudged_drive
from dr_fg.sim.writer import source_fingerprint


@pytest.fixture
def drive(tmp_path):
    make_drive(tmp_path / "drive")
    return load_drive(tmp_path / "drive")


@pytest.mark.parametrize("n_pixels", [0, 1, 5])
def test_nudge_moves_at_most_n_pixels_by_one_grey_level(drive, n_pixels):
    nudged = nudged_drive(drive, seed=3, n_pixels=n_pixels).camera
    for i in range(len(drive.camera)):
        plain = drive.camera.image(i).astype(int)
        diff = nudged.image(i).astype(int) - plain
        assert np.abs(diff).max(initial=0) <= 1
        # Drawn pixels may repeat, and a pixel at 0 or 255 clips: at most n change.
        assert 0 < np.count_nonzero(diff) <= n_pixels or n_pixels == 0 and not diff.any()


def test_nudge_is_fixed_by_seed_and_frame_not_by_read_order(drive):
    a = nudged_drive(drive, seed=7, n_pixels=20).camera
    b = nudged_drive(drive, seed=7, n_pixels=20).camera
    first = [a.image(i) for i in range(len(a))]
    backwards = [b.image(i) for i in reversed(range(len(b)))][::-1]
    for x, y in zip(first, backwards, strict=True):
        np.testing.assert_array_equal(x, y)
    other = nudged_drive(drive, seed=8, n_pixels=20).camera
    assert not np.array_equal(other.image(0), first[0])


def test_nudged_drive_keeps_every_other_stream(drive):
    nudged = nudged_drive(drive, seed=1)
    assert nudged.can is drive.can and nudged.gnss is drive.gnss and nudged.reference is drive.reference
    np.testing.assert_array_equal(nudged.camera.t_s, drive.camera.t_s)
    assert nudged.camera.calibration is drive.camera.calibration


def test_nudged_drive_refuses_what_it_cannot_do(drive, tmp_path):
    make_drive(tmp_path / "blind", camera=False)
    with pytest.raises(ConfigError, match="no camera"):
        nudged_drive(load_drive(tmp_path / "blind"), seed=1)
    with pytest.raises(ConfigError, match=">= 0"):
        nudged_drive(drive, seed=-1)


def test_cached_drive_fingerprint_follows_the_opencv_version(monkeypatch):
    # The frames depend on the OpenCV build (5.0.0.93 and 5.1.0.95 render the demo drive differently):
    # a drive cached under one must not be reused under another.
    before = source_fingerprint()
    assert source_fingerprint() == before
    monkeypatch.setattr(cv2, "__version__", "0.0.0-test")
    assert source_fingerprint() != before
