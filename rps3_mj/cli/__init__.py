"""The ``rps3`` command line: ``rps3 simulate`` (the main job) and further subcommands.

``rps3 simulate`` (:mod:`rps3_mj.cli.simulate`) runs one of the paper's scenarios
(:mod:`rps3_mj.studies.scenarios`) with SMC, FL or both on the MuJoCo or the analytic plant, writes
``<scenario>_<controller>_<plant>.npz/.csv/.json`` and PNG plots into ``--out`` (default
``./rps3_out/``) and prints a table of RMS and peak error over the second half of the run,
reaching time and peak force per controller. ``rps3 render`` (:mod:`rps3_mj.cli.render`) turns
saved results into a video, ``rps3 report`` (:mod:`rps3_mj.cli.report`) gathers the validation
into one HTML page.

Extending: every subcommand is a function ``add(subparsers)`` in ``SUBCOMMANDS`` that
registers its parser and sets ``func`` (``args -> exit code``); put it in its own module of this
package. ``rps3 simulate``'s work is in :func:`rps3_mj.cli.simulate.run_simulate`, which returns
the results so that e.g. a ``--video`` option can reuse them; options are added to its parser in
:func:`rps3_mj.cli.simulate.add_simulate_arguments`.

OpenGL (:func:`main`): a command that renders (``render``, ``simulate --video``, ``view``) sets
``renders=True`` in its parser defaults (``--video`` counts too; ``"window"`` for the viewer,
which checks its display itself); ``MUJOCO_GL`` is then checked
and the backend probed before the first frame (one line naming the backend and the fix, exit
status 2), while every other command runs with MuJoCo's OpenGL off
(:func:`rps3_mj.outputs.gl_backend.opengl_environment`).

Errors (:func:`main`): a user mistake (``ValueError``, ``OSError``, ``RuntimeError``) is one
line on stderr and exit status 2 (naming the complete files the command kept, if any); SIGINT /
SIGTERM at any moment (also while the modules load or kernels compile) end the command with one
line saying what was interrupted and which complete files are on disk, exit status 130 / 143
(files are written under temporary names, so nothing half-written is left under a final name).
The signal handlers are installed first, before the subcommands' modules are imported (this
module imports them only when :func:`main` or ``SUBCOMMANDS`` is used): ``rps3`` imports
``rps3_mj`` (which loads no numerical module, see :mod:`rps3_mj.public`), this module and
:mod:`rps3_mj.cli.session`, all of them light, and then catches the signals. Only a signal in
Python's own start (before the console script's first line, ~0.05 s) is Python's to report.

Option values given as a fixed set of choices are case-insensitive everywhere (``--controller
SMC``, ``--scenario Nominal``), see :class:`rps3_mj.cli.argtypes.OneLineParser`.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import argparse

__all__ = [
    "SUBCOMMANDS",
    "build_parser",
    "main",
    "version_line",
]


def _subcommands() -> list[Callable[[argparse._SubParsersAction], None]]:
    from rps3_mj.cli.render import add_render
    from rps3_mj.cli.report import add_report
    from rps3_mj.cli.simulate import add_simulate
    from rps3_mj.cli.sweep import add_sweep
    from rps3_mj.cli.view import add_view

    return [add_simulate, add_render, add_view, add_sweep, add_report]


_REGISTRARS: list[Callable[[argparse._SubParsersAction], None]] = []


def __getattr__(name: str) -> Any:
    """``SUBCOMMANDS``: the subcommand registrars, ``add(subparsers)`` (append to add a
    subcommand); their modules are imported on first use, after the signal handlers."""
    if name == "SUBCOMMANDS":
        if not _REGISTRARS:
            _REGISTRARS.extend(_subcommands())
        return _REGISTRARS
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def version_line() -> str:
    """``rps3 <version> (mujoco X, numpy Y, numba Z)``: what ``rps3 --version`` prints (read
    from the installed distributions' metadata: nothing is imported, no OpenGL is touched)."""
    from importlib import metadata

    import rps3_mj

    deps = ", ".join(f"{k} {metadata.version(k)}" for k in ("mujoco", "numpy", "numba"))
    return f"rps3 {rps3_mj.__version__} ({deps})"


def build_parser() -> argparse.ArgumentParser:
    """The ``rps3`` argument parser with every registered subcommand."""
    import argparse

    from rps3_mj.cli.argtypes import OneLineParser

    class VersionAction(argparse.Action):
        """``--version``: the line is made only when asked for."""

        def __init__(self, option_strings: Sequence[str], dest: str, **kwargs: Any) -> None:
            super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

        def __call__(self, parser: argparse.ArgumentParser, *args: Any, **kwargs: Any) -> None:
            sys.stdout.write(version_line() + "\n")
            parser.exit()

    parser = OneLineParser(
        prog="rps3",
        description="3-RPS parallel manipulator (Shahidi et al. 2017): SMC and "
        "FL control on an analytic and a MuJoCo model",
    )
    parser.add_argument(
        "--version", action=VersionAction, help="print the versions (rps3, mujoco, numpy, numba)"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for add in __getattr__("SUBCOMMANDS"):
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``rps3``; returns the exit code (2: a user mistake, 130/143: SIGINT/
    SIGTERM)."""
    from rps3_mj.cli.session import Interrupted, Session, catch_signals

    words = list(sys.argv[1:] if argv is None else argv)
    command = next((w for w in words if not w.startswith("-")), "")
    session = Session(command)
    session.activity = "loading its modules"
    with catch_signals() as fired:
        try:
            from rps3_mj.outputs.gl_backend import opengl_environment

            parser = build_parser()
            args = parser.parse_args(words)
            session = Session(args.command, overwrite=bool(getattr(args, "overwrite", False)))
            session.activity = "checking the options"
            args.session = session
            # OpenGL before anything imports mujoco: a command that renders gets MUJOCO_GL
            # checked and its backend probed; one that renders nothing runs without OpenGL,
            # whatever MUJOCO_GL says
            renders = getattr(args, "renders", False) or getattr(args, "video", False)
            with opengl_environment(bool(renders), probe=renders != "window"):
                return int(args.func(args))
        except BaseException as exc:
            if fired or isinstance(exc, KeyboardInterrupt):
                # an interrupt, also one that a library turned into another exception
                signum = fired[0] if fired else getattr(exc, "signum", 2)
                if isinstance(exc, Interrupted):
                    signum = exc.signum
                end_bar = "\n" if sys.stderr.isatty() else ""  # below a progress bar's line
                sys.stderr.write(end_bar + session.interrupted_message(signum) + "\n")
                return 128 + signum
            if isinstance(exc, (ValueError, RuntimeError, OSError)):
                sys.stderr.write(session.error_message(_one_line(exc)) + "\n")
                return 2
            raise


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return " ".join(text.split())
