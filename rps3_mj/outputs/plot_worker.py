"""The plots of a command drawn in a second process, started before they are needed.

``rps3 simulate`` spends as long on its figures (importing matplotlib ~0.8 s, four figures
~1.3 s on these machines) as on writing its results (npz compression and CSV formatting ~1.2 s),
all in one thread. A :class:`PlotWorker` is a Python process (``python -m
rps3_mj.outputs.plot_worker``) that imports :mod:`rps3_mj.outputs.plots` while the command is
still simulating (the imports and kernel loads of the simulation run on one core), then draws
the figures from the results it is sent (pickled) while the command writes the results: the two
cores work in parallel. The figures are those of :func:`rps3_mj.outputs.plots.save_figures`
(the same function, the same matplotlib, written atomically under the same names).

Anything unusual falls back to drawing in the calling process (same function, same files): the
worker cannot start, dies, or reports an error (the in-process call then raises the genuine
error). Every figure the worker completes is reported at once (``on_done``), also when the
command is interrupted: :meth:`PlotWorker.close` stops the worker with SIGTERM, which it turns
into ``KeyboardInterrupt`` so that its temporary files are removed, and then collects the
reports of the figures it had completed.

Protocol (pickle frames): request ``(results, out_dir, prefix)`` or ``None`` (quit) on the
worker's stdin; replies ``("done", path)`` per figure, then ``("ok", paths)`` or
``("error", message)`` on its stdout.
"""

from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, BinaryIO

__all__ = ["PlotWorker"]


class PlotWorker:
    """A warm plotting process (see the module docstring); use :meth:`start`.

    Attributes:
        used: the last :meth:`save_figures` was drawn by the worker (False: in this process).
    """

    def __init__(self, proc: subprocess.Popen[bytes] | None) -> None:
        self._proc = proc
        self._on_done: Callable[[Path], None] | None = None
        self._pending = False
        self.used = False

    @classmethod
    def start(cls) -> PlotWorker:
        """Start the worker (returns at once; it imports matplotlib in the background). A
        worker that cannot start gives a PlotWorker that draws in this process."""
        env = dict(os.environ)
        # the worker must import the same rps3_mj as this process, from wherever it came
        env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
        try:
            proc = subprocess.Popen(
                [sys.executable, "-m", __name__],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=subprocess.DEVNULL,
                env=env,
            )
        except OSError:
            proc = None
        return cls(proc)

    # -- the caller's side
    def submit(
        self,
        results: Sequence[Any],
        out_dir: str | os.PathLike[str],
        prefix: str,
        *,
        on_done: Callable[[Path], None] | None = None,
    ) -> None:
        """Send the figures of ``results`` to the worker (returns at once); :meth:`wait`
        collects them. ``on_done(path)`` is called (by :meth:`wait` or :meth:`close`) for
        every figure completed."""
        self._on_done = on_done
        self._request = (list(results), os.fspath(out_dir), prefix)
        self._pending = True
        if self._proc is None or self._proc.poll() is not None:
            self._proc = None
            return
        assert self._proc.stdin is not None  # started with stdin=PIPE
        try:
            pickle.dump(self._request, self._proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
            self._proc.stdin.close()
        except (OSError, pickle.PicklingError, ValueError):
            self._stop()

    def wait(self) -> list[Path]:
        """The figures of the last :meth:`submit` (drawn here if the worker could not)."""
        if not self._pending:
            raise RuntimeError("nothing was submitted")
        self._pending = False
        paths = self._collect() if self._proc is not None else None
        self.used = paths is not None
        if paths is None:
            from rps3_mj.outputs.plots import save_figures

            results, out_dir, prefix = self._request
            paths = save_figures(results, out_dir, prefix)
            for p in paths:
                self._done(p)
        return paths

    def save_figures(
        self,
        results: Sequence[Any],
        out_dir: str | os.PathLike[str],
        prefix: str,
        *,
        on_done: Callable[[Path], None] | None = None,
    ) -> list[Path]:
        """:func:`rps3_mj.outputs.plots.save_figures` by the worker: submit and wait."""
        self.submit(results, out_dir, prefix, on_done=on_done)
        return self.wait()

    def close(self) -> None:
        """Stop the worker (idempotent): unused, it quits; drawing, it is interrupted
        (SIGTERM; its temporary files are removed) and the figures it completed are
        reported to ``on_done``."""
        proc = self._proc
        if proc is None:
            return
        if proc.poll() is None:
            if not self._pending:
                assert proc.stdin is not None  # started with stdin=PIPE
                try:
                    if not proc.stdin.closed:
                        pickle.dump(None, proc.stdin)
                        proc.stdin.close()
                except OSError:
                    pass
            else:
                proc.send_signal(signal.SIGTERM)
        self._stop(collect=True)

    def __enter__(self) -> PlotWorker:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # -- internals
    def _done(self, path: Path) -> None:
        if self._on_done is not None:
            self._on_done(path)

    def _collect(self) -> list[Path] | None:
        """Read the worker's replies; its paths, or None when it failed (then stopped)."""
        proc = self._proc
        assert proc is not None  # started
        paths = self._read(proc)
        if paths is None:
            self._stop()
        else:
            proc.wait()
            self._proc = None
        return paths

    def _read(self, proc: subprocess.Popen[bytes]) -> list[Path] | None:
        """Report each figure the worker completed (``on_done``: its errors propagate) up to
        its last reply: its paths, or None (an error, the end of the stream, a cut-off frame)."""
        assert proc.stdout is not None  # started with stdout=PIPE
        try:
            while True:
                kind, value = pickle.load(proc.stdout)
                if kind != "done":
                    return [Path(p) for p in value] if kind == "ok" else None
                self._done(Path(value))
        except (OSError, EOFError, pickle.UnpicklingError, ValueError, TypeError):
            return None

    def _stop(self, collect: bool = False) -> None:
        proc, self._proc = self._proc, None
        if proc is None:
            return
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:  # pragma: no cover - a hung worker
            proc.kill()
            proc.wait()
        if collect:  # the figures it completed before it stopped
            self._read(proc)
        for f in (proc.stdin, proc.stdout):
            try:
                if f is not None:
                    f.close()
            except OSError:
                pass


# ----------------------------------------------------------------------------------------------
# the worker's side


def _send(out: BinaryIO, msg: tuple[str, Any]) -> None:
    pickle.dump(msg, out, protocol=pickle.HIGHEST_PROTOCOL)
    out.flush()


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def serve(stdin: BinaryIO, stdout: BinaryIO) -> int:
    """The worker: import the plots, wait for one request, draw it, report."""
    signal.signal(signal.SIGTERM, _interrupt)
    from rps3_mj.outputs import plots

    request = pickle.load(stdin)
    if request is None:
        return 0
    results, out_dir, prefix = request
    try:
        paths = plots.save_figures(
            results, out_dir, prefix, on_done=lambda p: _send(stdout, ("done", os.fspath(p)))
        )
    except BaseException as exc:  # noqa: BLE001 - reported; the caller redraws to raise it
        _send(stdout, ("error", f"{type(exc).__name__}: {exc}"))
        return 1
    _send(stdout, ("ok", [os.fspath(p) for p in paths]))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m rps3_mj.outputs.plot_worker`` (requests on stdin)."""
    del argv
    return serve(sys.stdin.buffer, sys.stdout.buffer)


if __name__ == "__main__":
    sys.exit(main())
