"""The one progress reporter of the command-line faces (simulation seconds, video frames).

The library never prints: simulations and renderers take a ``progress(done, total)`` callback;
command-line faces pass a :class:`ProgressBar`, which draws one line on a stream (stderr):

    smc mujoco   [###############...............]  50%  5.0/10.0 s sim   3.1 s wall
    rendering    [###############...............]  50%  150/301 frames   3.1 s wall  48.4 frames/s
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

__all__ = ["ProgressBar", "progress_printer"]


class ProgressBar:
    """A one-line text progress bar, ``progress(done, total)``.

    Args:
        label: what is progressing (left column).
        stream: where to draw (default ``sys.stderr``).
        enabled: ``False`` draws nothing (e.g. when stderr is not a terminal).
        width: bar width in characters.
        unit: unit of ``done``/``total`` shown after the numbers (``"s sim"``, ``"frames"``).
        integer: show ``done``/``total`` as integers (counts) instead of ``x.x``.
        rate: also show ``done`` per wall-clock second.
        close_at_end: finish the line (:meth:`close`) when ``done >= total``.
        eta: also show the estimated time to completion, from the rate since the first call
            (a resumed job that starts at ``done > 0`` is not credited with earlier work).
    """

    def __init__(
        self,
        label: str,
        *,
        stream: TextIO | None = None,
        enabled: bool = True,
        width: int = 30,
        unit: str = "s sim",
        integer: bool = False,
        rate: bool = False,
        close_at_end: bool = False,
        eta: bool = False,
    ) -> None:
        self.label = label
        self.stream = sys.stderr if stream is None else stream
        self.enabled = enabled
        self.width = width
        self.unit = unit
        self.integer = integer
        self.rate = rate
        self.close_at_end = close_at_end
        self.eta = eta
        self._t0 = time.perf_counter()
        self._first: tuple[float, float] | None = None  # (time, done) of the first call
        self._open = False

    def __call__(self, done: float, total: float) -> None:
        now = time.perf_counter()
        if self._first is None:
            self._first = (now, done)
        if not self.enabled:
            return
        frac = min(1.0, max(0.0, done / total)) if total > 0 else 1.0
        n = int(round(frac * self.width))
        wall = now - self._t0
        nums = f"{int(done)}/{int(total)}" if self.integer else f"{done:5.1f}/{total:.1f}"
        speed = done / max(wall, 1e-9)
        if self.eta:  # the rate since the first call: work done before it is not this run's
            t1, d1 = self._first
            speed = (done - d1) / (now - t1) if now > t1 and done > d1 else 0.0
        extra = f"  {speed:.1f} {self.unit}/s" if self.rate else ""
        if self.eta:
            extra += f"  ETA {(total - done) / speed:6.0f} s" if speed > 0 else "  ETA      ? s"
        self.stream.write(
            f"\r{self.label:<12} [{'#' * n}{'.' * (self.width - n)}] "
            f"{100 * frac:3.0f}%  {nums} {self.unit}  {wall:5.1f} s wall{extra}"
        )
        self.stream.flush()
        self._open = True
        if self.close_at_end and done >= total:
            self.close()

    def close(self) -> None:
        """End the bar's line (idempotent)."""
        if self.enabled and self._open:
            self.stream.write("\n")
            self.stream.flush()
        self._open = False


def progress_printer(stream: TextIO, width: int = 30) -> Callable[[int, int], None]:
    """A ``progress(frames_done, frames_total)`` callback for video rendering (a
    :class:`ProgressBar` counting frames, with the frame rate; ends its line at the last frame)."""
    return ProgressBar(
        "rendering",
        stream=stream,
        width=width,
        unit="frames",
        integer=True,
        rate=True,
        close_at_end=True,
    )
