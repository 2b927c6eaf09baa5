"""The visual front end run ahead of its consumer, in a process of its own.

The joint graph's updates and the front end (image decoding, KLT tracking) each take a core's worth of
time on a camera drive. A thread does not let them overlap: gtsam holds the interpreter lock through an
update, and the front end stalls at each Python step between its OpenCV calls (measured on the demo
drive: the threaded front end took 49 s of wall time against 16-22 s in line). A child process runs it
on the second core and hands back each frame's tracks, a few arrays. The front end depends only on the
images, never on the consumer, so its output is the same as in line.
"""

from __future__ import annotations

import multiprocessing as mp
import pickle
import queue
import time

import numpy as np

from dr_fg.io.containers import CameraCalibration
from dr_fg.vo.config import FrontEndConfig
from dr_fg.vo.frontend import FrameTracks, FrontEnd

_POLL_S = 0.1
# fork where the platform has it: the child starts at once and never re-runs the caller's script (spawn
# re-imports ``__main__``, so a user's script without an ``if __name__ == "__main__"`` guard would run
# again in the child). The child only touches OpenCV and numpy.
_START_METHOD = "fork" if "fork" in mp.get_all_start_methods() else "spawn"


class TracksAhead:
    """The front end's tracks for a sequence of frames, computed up to ``depth`` frames ahead.

    Parameters
    ----------
    calibration, config : the front end's camera and settings.
    t_s : (n,) frame times, s, in the order the consumer asks for them.
    camera : the frame source; ``camera.image(frame_index[i])`` is frame ``i``'s grayscale image. It is
        handed to the child process, so it must pickle (``CameraFrames`` does: it holds file names).
    frame_index : (n,) indices into ``camera``.
    depth : frames the child may run ahead; 0 processes each frame in line when it is asked for.

    Use it as a context manager, so that the child stops when the consumer stops (also on an error).
    An error raised while processing a frame is raised again in the consumer by :meth:`next`.
    """

    def __init__(
        self,
        calibration: CameraCalibration,
        config: FrontEndConfig | None,
        t_s,
        camera,
        frame_index,
        depth: int,
    ) -> None:
        self._t = np.asarray(t_s, dtype=float)
        self._frames = np.asarray(frame_index, dtype=int)
        self._camera = camera
        self._i = 0
        self.busy_s = 0.0  # front-end time spent on the frames handed out so far, s
        self._child = None
        self._front = None
        if depth > 0 and self._t.size:
            ctx = mp.get_context(_START_METHOD)
            self._queue = ctx.Queue(maxsize=depth)
            self._stop = ctx.Event()
            args = (calibration, config, self._t, camera, self._frames, self._queue, self._stop)
            self._child = ctx.Process(target=_work, args=args, name="dr-fg-frontend", daemon=True)
            self._child.start()
        elif self._t.size:
            self._front = FrontEnd(calibration, config)

    def __enter__(self) -> TracksAhead:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def next(self, i: int) -> FrameTracks:
        """Frame ``i``'s tracks; frames must be asked for in order (the front end is sequential)."""
        if i != self._i or i >= self._t.size:
            raise ValueError(f"frame {i} asked for; the next of {self._t.size} frames is {self._i}")
        if self._child is None:
            t0 = time.perf_counter()
            tracks = self._front.process(float(self._t[i]), self._camera.image(int(self._frames[i])))
            seconds = time.perf_counter() - t0
        else:
            item = self._get()
            if isinstance(item, BaseException):
                raise item
            tracks, seconds = item
        self._i += 1
        self.busy_s += seconds
        return tracks

    def close(self) -> None:
        """Stop the child (frames not asked for are left unprocessed)."""
        if self._child is None:
            return
        self._stop.set()
        while self._child.is_alive():  # drain, so that a child blocked on a full queue sees the stop
            try:
                self._queue.get(timeout=_POLL_S)
            except queue.Empty:
                pass
        self._child.join()
        self._child = None

    def _get(self):
        while True:
            try:
                return self._queue.get(timeout=_POLL_S)
            except queue.Empty:
                if not self._child.is_alive():
                    code = self._child.exitcode
                    raise RuntimeError(f"the front-end process ended (exit code {code})") from None


def _work(calibration, config, t_s, camera, frames, out: mp.Queue, stop) -> None:
    """The child: process every frame in order and put ``(tracks, seconds)`` or the error on ``out``."""
    front = FrontEnd(calibration, config)
    for i in range(t_s.size):
        if stop.is_set():
            return
        try:
            t0 = time.perf_counter()
            item = (front.process(float(t_s[i]), camera.image(int(frames[i]))), time.perf_counter() - t0)
        except Exception as err:  # handed to the consumer, which raises it
            item = _picklable(err)
        while not stop.is_set():
            try:
                out.put(item, timeout=_POLL_S)
                break
            except queue.Full:
                continue
        if isinstance(item, BaseException):
            return


def _picklable(err: Exception) -> Exception:
    """``err`` itself when it survives pickling, else a RuntimeError with its text."""
    try:
        pickle.loads(pickle.dumps(err))
    except Exception:  # noqa: BLE001  any failure to round-trip
        return RuntimeError(f"{type(err).__name__}: {err}")
    return err
