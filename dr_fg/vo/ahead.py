"""The visual front end run ahead of its consumer, in a thread of its own.

Image decoding and KLT tracking are OpenCV calls that release the interpreter lock, so a consumer that
spends its time elsewhere (the joint graph's updates) and the front end share two cores instead of
taking turns on one. The front end depends only on the images, never on the consumer, so its output is
the same as when it runs in line.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable

import numpy as np

from dr_fg.vo.frontend import FrameTracks, FrontEnd


class TracksAhead:
    """The front end's tracks for a sequence of frames, computed up to ``depth`` frames ahead.

    Parameters
    ----------
    front : the front end (its state advances frame by frame).
    t_s : (n,) frame times, s, in the order the consumer asks for them.
    image_of : ``image_of(i)`` gives frame ``i``'s grayscale image, ``i`` in ``0 .. n-1``.
    depth : frames the thread may run ahead; 0 processes each frame in line when it is asked for.

    Use it as a context manager, so that the thread stops when the consumer stops (also on an error).
    An error raised while processing a frame is raised again in the consumer by :meth:`next`.
    """

    def __init__(self, front: FrontEnd, t_s, image_of: Callable[[int], np.ndarray], depth: int) -> None:
        self._front = front
        self._t = np.asarray(t_s, dtype=float)
        self._image_of = image_of
        self._i = 0
        self.busy_s = 0.0  # front-end time spent on the frames handed out so far, s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if depth > 0 and self._t.size:
            self._queue: queue.Queue = queue.Queue(maxsize=depth)
            self._thread = threading.Thread(target=self._work, name="dr-fg-frontend", daemon=True)
            self._thread.start()

    def __enter__(self) -> TracksAhead:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def next(self, i: int) -> FrameTracks:
        """Frame ``i``'s tracks; frames must be asked for in order (the front end is sequential)."""
        if i != self._i or i >= self._t.size:
            raise ValueError(f"frame {i} asked for; the next of {self._t.size} frames is {self._i}")
        if self._thread is None:
            tracks, seconds = self._process(self._i)
        else:
            item = self._queue.get()
            if isinstance(item, BaseException):
                raise item
            tracks, seconds = item
        self._i += 1
        self.busy_s += seconds
        return tracks

    def close(self) -> None:
        """Stop the thread (frames not asked for are left unprocessed)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None

    def _process(self, i: int) -> tuple[FrameTracks, float]:
        t0 = time.perf_counter()
        tracks = self._front.process(float(self._t[i]), self._image_of(i))
        return tracks, time.perf_counter() - t0

    def _work(self) -> None:
        for i in range(self._t.size):
            if self._stop.is_set():
                return
            try:
                item = self._process(i)
            except BaseException as err:  # noqa: BLE001  handed to the consumer, which raises it
                item = err
            while not self._stop.is_set():
                try:
                    self._queue.put(item, timeout=0.1)
                    break
                except queue.Full:
                    continue
            if isinstance(item, BaseException):
                return
