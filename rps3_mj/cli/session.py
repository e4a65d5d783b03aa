"""What one ``rps3`` command is doing and has written: interrupts, the output ledger, limits.

A :class:`Session` lives for one command. It holds the :class:`rps3_mj.files.Outputs` ledger
(no file that this run did not create is replaced without ``--overwrite``; every completed file
is recorded) and the current activity, so that an interrupted command can say in one line what
was interrupted and what was kept. :func:`catch_signals` turns SIGTERM (and SIGINT) into
:class:`Interrupted`, a ``KeyboardInterrupt`` that unwinds through every ``finally`` (temporary
files are removed, ffmpeg is stopped) instead of killing the process mid-write.

This module imports only what Python itself loads at start (``rps3_mj.files`` when a session
first records files): :func:`rps3_mj.cli.main` installs the handlers before anything else.

Resource limits (documented in ``rps3 simulate --help``): :func:`memory_limit` is the memory a
request may need, by default 3/4 of the memory available when the command starts.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pathlib import Path

    from rps3_mj.files import Outputs

__all__ = [
    "EXIT_SIGINT",
    "EXIT_SIGTERM",
    "Interrupted",
    "Session",
    "available_memory",
    "catch_signals",
    "format_bytes",
    "memory_limit",
]

#: Exit statuses of an interrupted command (128 + signal number, the shell's convention).
EXIT_SIGINT = 128 + int(signal.SIGINT)
EXIT_SIGTERM = 128 + int(signal.SIGTERM)


class Interrupted(KeyboardInterrupt):
    """The command received SIGINT or SIGTERM.

    Attributes:
        signum: the signal number.
    """

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)

    @property
    def exit_status(self) -> int:
        return 128 + self.signum


@contextlib.contextmanager
def catch_signals() -> Iterator[list[int]]:
    """Within the block, SIGINT and SIGTERM raise :class:`Interrupted` (once: later signals
    while unwinding are ignored, so that cleanup finishes). Only in the main thread; handlers
    are restored afterwards. A signal the process ignores (e.g. SIGINT of a background job)
    stays ignored.

    Yields the list of signals received (empty until one arrives): a library may turn the
    ``Interrupted`` raised inside it into another exception (an extension module's import
    reports it as an ``ImportError``, which the video module reports as a missing OpenGL),
    so the caller judges by this list, not by the exception's type."""
    fired: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield fired
        return

    dropped = [False]

    def handler(signum: int, frame: object) -> None:
        if fired and not dropped[0]:
            return  # already unwinding: let the cleanup finish
        if not fired:
            fired.append(signum)
        dropped[0] = False
        raise Interrupted(fired[0])

    def unraisable(args: Any) -> None:
        if isinstance(args.exc_value, Interrupted):
            # Raised while Python ran a C library's callback (llvmlite's object cache while
            # numba compiles): there Python can only print it ("Exception ignored ...") and
            # drop it. Raise it again once the callback has returned, silently.
            dropped[0] = True
            timer = threading.Timer(0.02, os.kill, (os.getpid(), args.exc_value.signum))
            timer.daemon = True
            timer.start()
            return
        previous_hook(args)

    previous_hook = sys.unraisablehook
    sys.unraisablehook = unraisable
    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        prev = signal.getsignal(sig)
        if prev is signal.SIG_IGN:
            continue
        old[sig] = prev
        signal.signal(sig, handler)
    try:
        yield fired
    finally:
        for sig, prev in old.items():
            signal.signal(sig, prev)
        sys.unraisablehook = previous_hook


def format_bytes(n: float) -> str:
    """``1.5e9`` -> ``"1.5 GB"`` (decimal units)."""
    for unit, scale in (
        ("EB", 1e18),
        ("PB", 1e15),
        ("TB", 1e12),
        ("GB", 1e9),
        ("MB", 1e6),
        ("kB", 1e3),
    ):
        if abs(n) >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{n:.0f} B"


def available_memory() -> float:
    """Memory (bytes) available to a new allocation now: ``MemAvailable`` of /proc/meminfo on
    Linux, else free physical pages; ``inf`` if neither can be read."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return float("inf")


def memory_limit(max_memory_gb: float | None) -> float:
    """The memory (bytes) a command may plan to use: ``max_memory_gb`` (``--max-memory``), or
    by default 3/4 of :func:`available_memory`."""
    if max_memory_gb is not None:
        return float(max_memory_gb) * 1e9
    return 0.75 * available_memory()


class Session:
    """One command's outputs and current activity.

    Args:
        command: the subcommand name (``"simulate"``), used in messages.
        overwrite: ``--overwrite``: files that existed before this run may be replaced.
    """

    def __init__(self, command: str, *, overwrite: bool = False) -> None:
        self.command = command
        self.overwrite = overwrite
        self.activity = "starting"
        self._outputs: Outputs | None = None

    @classmethod
    def of(cls, args: Any, command: str) -> Session:
        """``args.session`` (made by :func:`rps3_mj.cli.main`), else a new session."""
        overwrite = getattr(args, "overwrite", False)
        return getattr(args, "session", None) or cls(command, overwrite=overwrite)

    @property
    def outputs(self) -> Outputs:
        """The command's :class:`rps3_mj.files.Outputs` ledger (made when first used: a
        command interrupted before that has recorded nothing)."""
        if self._outputs is None:
            from rps3_mj.files import Outputs

            self._outputs = Outputs(overwrite=self.overwrite)
        return self._outputs

    def _kept(self) -> list[Path]:
        return [] if self._outputs is None else self._outputs.kept()

    def kept_message(self) -> str:
        """``"kept 2 complete file(s) in out: a.npz, a.csv"`` or ``"no file was written"``:
        what this command left on disk (read from the disk, see
        :meth:`rps3_mj.files.Outputs.kept`)."""
        kept = self._kept()
        if not kept:
            return "no file was written"
        from rps3_mj.files import describe_files

        return f"kept {describe_files(kept)}"

    def interrupted_message(self, signum: int) -> str:
        """One line: what was interrupted and which complete files are on disk."""
        name = signal.Signals(signum).name
        return (
            f"rps3 {self.command}: interrupted by {name} while {self.activity}; "
            f"{self.kept_message()}; nothing half-written remains"
        )

    def error_message(self, text: str) -> str:
        """One line for a failed command: the error, and the files it kept if any (with how
        to replace them: a re-run refuses to overwrite them)."""
        kept = self._kept()
        if not kept:
            return f"rps3 {self.command}: error: {text}"
        from rps3_mj.files import describe_files

        return (
            f"rps3 {self.command}: error: {text}; kept {describe_files(kept)} "
            f"(complete; --overwrite replaces them)"
        )
