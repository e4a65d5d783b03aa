"""The ``rps3`` command line: ``rps3 simulate`` (the main job) and further subcommands.

``rps3 simulate`` (:mod:`rps3_mj.cli.simulate`) runs one of the paper's scenarios
(:mod:`rps3_mj.studies.scenarios`) with SMC, FL or both on the MuJoCo or the analytic plant, writes
``<scenario>_<controller>_<plant>.npz/.csv`` and PNG plots into ``--out`` (default
``./rps3_out/``) and prints a table of RMS and peak error over the second half of the run,
reaching time and peak force per controller. ``rps3 render`` (:mod:`rps3_mj.cli.render`) turns
saved results into a video.

Extending: every subcommand is a function ``add(subparsers)`` in :data:`SUBCOMMANDS` that
registers its parser and sets ``func`` (``args -> exit code``); put it in its own module of this
package. ``rps3 simulate``'s work is in :func:`rps3_mj.cli.simulate.run_simulate`, which returns the results so that
e.g. a ``--video`` option can reuse them; options are added to its parser in
:func:`rps3_mj.cli.simulate.add_simulate_arguments`.

OpenGL (:func:`main`): a command that renders (``render``, ``simulate --video``, ``view``) sets
``renders=True`` in its parser defaults (``--video`` counts too; ``"window"`` for the viewer,
which checks its display itself); ``MUJOCO_GL`` is then checked
and the backend probed before the first frame (one line naming the backend and the fix, exit
status 2), while every other command runs with MuJoCo's OpenGL off
(:func:`rps3_mj.outputs.gl_backend.opengl_environment`).

Errors (:func:`main`): a user mistake (``ValueError``, ``OSError``, ``RuntimeError``) is one
line on stderr and exit status 2; SIGINT / SIGTERM end the command with one line saying what was
interrupted and which complete files were kept, exit status 130 / 143 (files are written under
temporary names, so nothing half-written is left under a final name).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from rps3_mj.cli.argtypes import OneLineParser
from rps3_mj.cli.render import add_render
from rps3_mj.cli.report import add_report
from rps3_mj.cli.session import Interrupted, Session, catch_signals
from rps3_mj.cli.simulate import add_simulate
from rps3_mj.cli.sweep import add_sweep
from rps3_mj.cli.view import add_view
from rps3_mj.outputs.gl_backend import opengl_environment
from rps3_mj.sim.results import software_versions

__all__ = [
    "SUBCOMMANDS",
    "build_parser",
    "main",
    "version_line",
]


#: Subcommand registrars, ``add(subparsers)``; append to add a subcommand.
SUBCOMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [
    add_simulate,
    add_render,
    add_view,
    add_sweep,
    add_report,
]


def build_parser() -> argparse.ArgumentParser:
    """The ``rps3`` argument parser with every registered subcommand."""
    parser = OneLineParser(
        prog="rps3",
        description="3-RPS parallel manipulator (Shahidi et al. 2017): SMC and "
        "FL control on an analytic and a MuJoCo model",
    )
    parser.add_argument("--version", action="version", version=version_line())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for add in SUBCOMMANDS:
        add(sub)
    return parser


def version_line() -> str:
    """``rps3 <version> (mujoco X, numpy Y, numba Z)``: what ``rps3 --version`` prints."""
    v = software_versions()
    deps = ", ".join(f"{k} {v[k]}" for k in ("mujoco", "numpy", "numba"))
    return f"rps3 {v['rps3_mj']} ({deps})"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``rps3``; returns the exit code (2: a user mistake, 130/143: SIGINT/
    SIGTERM)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    session = Session(args.command, overwrite=bool(getattr(args, "overwrite", False)))
    args.session = session
    # OpenGL before anything imports mujoco: a command that renders gets MUJOCO_GL checked and
    # its backend probed; one that renders nothing runs without OpenGL, whatever MUJOCO_GL says
    renders = getattr(args, "renders", False) or getattr(args, "video", False)
    with catch_signals():
        try:
            with opengl_environment(bool(renders), probe=renders != "window"):
                return int(args.func(args))
        except KeyboardInterrupt as exc:
            signum = exc.signum if isinstance(exc, Interrupted) else 2
            end_bar = "\n" if sys.stderr.isatty() else ""  # below a progress bar's line
            sys.stderr.write(end_bar + session.interrupted_message(signum) + "\n")
            return 128 + signum
        except (ValueError, RuntimeError, OSError) as exc:
            sys.stderr.write(f"rps3 {args.command}: error: {_one_line(exc)}\n")
            return 2


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return " ".join(text.split())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
