"""A drive's camera frames nudged by one grey level at a few seeded pixels.

Two OpenCV builds render the same simulated drive differently by about that much: the demo drive
rendered with opencv-python-headless 5.0.0.93 and 5.1.0.95 differs in 728 of its 1,222 frames, by one
grey level at one to six pixels of each (of 307,200). The VO's outcome is not continuous in
its input (a corner that wins or loses its cell, a RANSAC sample, a keyframe one frame later), so such a
nudge can move a camera method's figures far more than its size suggests. Running a drive again with
nudged frames measures how much of a figure is that chance (``scripts/vo_spread.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from dr_fg.errors import ConfigError
from dr_fg.io.containers import CameraCalibration, CameraFrames, Drive


@dataclass(frozen=True)
class NudgedFrames:
    """``frames`` read as they are, then ``n_pixels`` pixels of frame i moved by +1 or -1 grey level
    (clipped to 0-255), the pixels and signs drawn from ``numpy.random.default_rng([seed, i])``: the same
    (seed, frame) always gets the same nudge, whatever order the frames are read in."""

    frames: CameraFrames
    seed: int
    n_pixels: int

    @property
    def t_s(self) -> np.ndarray:
        return self.frames.t_s

    @property
    def calibration(self) -> CameraCalibration:
        return self.frames.calibration

    def check(self) -> None:
        self.frames.check()

    def image(self, i: int) -> np.ndarray:
        """Frame ``i`` as an 8-bit grayscale array (H, W), nudged."""
        img = self.frames.image(i).copy()
        rng = np.random.default_rng([self.seed, i])
        rows = rng.integers(0, img.shape[0], self.n_pixels)
        cols = rng.integers(0, img.shape[1], self.n_pixels)
        step = rng.choice([-1, 1], self.n_pixels)
        img[rows, cols] = np.clip(img[rows, cols].astype(int) + step, 0, 255).astype(np.uint8)
        return img

    def __len__(self) -> int:
        return len(self.frames)


def nudged_drive(drive: Drive, seed: int, n_pixels: int = 2) -> Drive:
    """``drive`` with its frames nudged (:class:`NudgedFrames`); every other stream unchanged.

    Raises ConfigError when the drive has no camera, or ``seed`` or ``n_pixels`` is negative.
    """
    if drive.camera is None:
        raise ConfigError(f"{drive.path}: this drive has no camera/ frames to nudge")
    if seed < 0 or n_pixels < 0:
        raise ConfigError(f"seed and n_pixels must be >= 0, got {seed} and {n_pixels}")
    return replace(drive, camera=NudgedFrames(drive.camera, int(seed), int(n_pixels)))
