"""The front end run ahead in a thread gives exactly what it gives in line, and fails loudly."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from test_vo_scenes import rendered_drive

from dr_fg.vo.ahead import TracksAhead
from dr_fg.vo.frontend import FrontEnd


@pytest.fixture(scope="module")
def frames():
    drive, _, _ = rendered_drive(40, 320, 240, 280.0)
    return drive


def all_tracks(frames, depth):
    with TracksAhead(FrontEnd(frames.calibration), frames.t_s, frames.image, depth) as ahead:
        out = [ahead.next(i) for i in range(len(frames))]
        assert ahead.busy_s > 0.0
    return out


def test_threaded_equals_inline(frames):
    inline, threaded = all_tracks(frames, 0), all_tracks(frames, 4)
    assert sum(t.is_keyframe for t in inline) >= 3
    for a, b in zip(inline, threaded, strict=True):
        assert (a.t_s, a.is_keyframe, a.status) == (b.t_s, b.is_keyframe, b.status)
        np.testing.assert_array_equal(a.ids, b.ids)
        np.testing.assert_array_equal(a.px, b.px)
        np.testing.assert_array_equal(a.inlier, b.inlier)


def test_an_image_error_reaches_the_consumer(frames):
    def image(i):
        if i == 5:
            raise OSError("frame 5: cannot read camera/000005.png")
        return frames.image(i)

    with TracksAhead(FrontEnd(frames.calibration), frames.t_s, image, 3) as ahead:
        for i in range(5):
            ahead.next(i)
        with pytest.raises(OSError, match="000005"):
            ahead.next(5)


def test_frames_must_be_asked_for_in_order(frames):
    with TracksAhead(FrontEnd(frames.calibration), frames.t_s, frames.image, 2) as ahead:
        ahead.next(0)
        with pytest.raises(ValueError, match="next of 40 frames is 1"):
            ahead.next(2)


def test_leaving_early_stops_the_thread(frames):
    before = threading.active_count()
    with TracksAhead(FrontEnd(frames.calibration), frames.t_s, frames.image, 2) as ahead:
        ahead.next(0)
        assert threading.active_count() == before + 1
    assert threading.active_count() == before
