"""The video encoder: libx264 in ffmpeg (``imageio-ffmpeg``), fed frame by frame from a thread.

No list of frames is held in memory: each frame travels in one of a few reused buffers to
ffmpeg's pipe while the caller renders the next. Importing this module starts nothing and
imports neither imageio nor mujoco.
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["FrameEncoder"]


class FrameEncoder:
    """libx264 in ffmpeg (``imageio_ffmpeg.write_frames``) driven from a thread of its own.

    The thread starts ffmpeg and writes the frames into its pipe, so the caller's rendering of
    the next frame overlaps the write (which blocks whenever ffmpeg is busy). Frames travel in
    a pool of ``buffers`` arrays: :meth:`buffer` hands out a free one (waiting while all are
    queued), :meth:`put` queues it, :meth:`finish` closes the file, :meth:`abort` kills ffmpeg.
    An error of the thread (e.g. ffmpeg gone) is raised in the caller by the next call.
    The bytes ffmpeg receives are those of the synchronous ``writer.send(frame)`` loop this
    replaced: the video is the same.
    """

    _ABORT = object()

    def __init__(
        self,
        path: Path,
        size: tuple[int, int],
        *,
        fps: float,
        crf: int,
        preset: str,
        buffers: int = 3,
    ) -> None:
        import queue
        import threading

        self._free: queue.Queue[Any] = queue.Queue()
        self._todo: queue.Queue[Any] = queue.Queue()
        for _ in range(buffers):
            self._free.put(np.empty((size[1], size[0], 3), dtype=np.uint8))
        self.error: BaseException | None = None
        self._aborting = False
        args = (str(path), size, fps, crf, preset)
        self._thread = threading.Thread(
            target=self._run, args=args, name="rps3-ffmpeg", daemon=True
        )
        try:
            self._thread.start()
        except BaseException:  # an interrupt while the thread starts: stop what it starts
            self.abort()
            raise

    def _run(self, path: str, size: tuple[int, int], fps: float, crf: int, preset: str) -> None:
        import queue

        import imageio_ffmpeg

        writer = imageio_ffmpeg.write_frames(
            path,
            size,
            fps=fps,
            codec="libx264",
            quality=None,
            macro_block_size=2,
            output_params=["-crf", str(int(crf)), "-preset", preset],
            ffmpeg_log_level="error",
        )
        try:
            writer.send(None)  # start ffmpeg
            while True:
                # poll: a signal that interrupts the caller inside Queue.put can lose the
                # wake-up (threading.Condition is not safe against asynchronous exceptions);
                # the abort flag is then seen within 0.1 s instead of never
                try:
                    item = self._todo.get(timeout=0.1)
                except queue.Empty:
                    if self._aborting:
                        raise KeyboardInterrupt from None
                    continue
                if item is self._ABORT or self._aborting:
                    raise KeyboardInterrupt
                if item is None:
                    writer.close()  # waits for ffmpeg to finish the file
                    return
                writer.send(item)
                self._free.put(item)
        except BaseException as err:  # noqa: BLE001 - handed to the caller
            if self.error is None:
                self.error = err
            # stop ffmpeg without waiting (imageio kills it on KeyboardInterrupt); the generator
            # re-raises what it is given
            with contextlib.suppress(BaseException):
                writer.throw(KeyboardInterrupt)
            self._free.put(None)  # wake a caller waiting for a buffer

    def _raise(self) -> None:
        if self.error is not None:
            raise self.error

    def buffer(self) -> NDArray[np.uint8]:
        """A free (height, width, 3) uint8 frame buffer."""
        self._raise()
        buf = self._free.get()
        if buf is None:
            self._raise()
            raise RuntimeError("the ffmpeg writer stopped")  # pragma: no cover
        return buf

    def put(self, frame: NDArray[np.uint8]) -> None:
        """Queue a frame obtained from :meth:`buffer`."""
        self._raise()
        self._todo.put(frame)

    def finish(self) -> None:
        """Write the queued frames, close the file and wait for ffmpeg."""
        self._todo.put(None)
        self._thread.join()
        self._raise()

    def abort(self) -> None:
        """Kill ffmpeg (idempotent); the file it was writing is incomplete."""
        if self._thread.is_alive():
            if self.error is None:
                self.error = RuntimeError("aborted")
            self._aborting = True
            self._todo.put(self._ABORT)
            self._thread.join()
