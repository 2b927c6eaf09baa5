"""The front end run ahead in a child process gives exactly what it gives in line, and fails loudly."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from test_vo_scenes import rendered_drive

from dr_fg.errors import DataError
from dr_fg.vo.ahead import TracksAhead


@pytest.fixture(scope="module")
def frames():
    drive, _, _ = rendered_drive(40, 320, 240, 280.0)
    return drive


def ahead_of(frames, depth, camera=None):
    n = len(frames)
    return TracksAhead(frames.calibration, None, frames.t_s, camera or frames, np.arange(n), depth)


def all_tracks(frames, depth):
    with ahead_of(frames, depth) as ahead:
        out = [ahead.next(i) for i in range(len(frames))]
        assert ahead.busy_s > 0.0
    return out


def test_the_child_process_equals_inline(frames):
    inline, ahead = all_tracks(frames, 0), all_tracks(frames, 4)
    assert sum(t.is_keyframe for t in inline) >= 3
    for a, b in zip(inline, ahead, strict=True):
        assert (a.t_s, a.is_keyframe, a.status) == (b.t_s, b.is_keyframe, b.status)
        np.testing.assert_array_equal(a.ids, b.ids)
        np.testing.assert_array_equal(a.px, b.px)
        np.testing.assert_array_equal(a.inlier, b.inlier)


@dataclass
class BrokenFrames:
    """Frames whose sixth image cannot be read."""

    frames: object

    def image(self, i):
        if i == 5:
            raise DataError("cannot read the image", path="camera/000005.png", row=7)
        return self.frames.image(i)


def test_an_image_error_reaches_the_consumer(frames):
    with ahead_of(frames, 3, BrokenFrames(frames)) as ahead:
        for i in range(5):
            ahead.next(i)
        with pytest.raises(DataError, match="000005.png"):
            ahead.next(5)


def test_frames_must_be_asked_for_in_order(frames):
    with ahead_of(frames, 2) as ahead:
        ahead.next(0)
        with pytest.raises(ValueError, match="next of 40 frames is 1"):
            ahead.next(2)


def test_leaving_early_stops_the_child(frames):
    with ahead_of(frames, 2) as ahead:
        ahead.next(0)
        child = ahead._child
        assert child.is_alive()
    assert not child.is_alive() and child.exitcode == 0
