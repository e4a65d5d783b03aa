"""``rps3 view``: a scenario live in MuJoCo's interactive viewer, the controller in the loop.

``rps3 view [--scenario S] [--controller NAME] [--duration S]`` opens
``mujoco.viewer.launch_passive`` on the scene the scenario's plant calls for (loaded with
``rps3_mj.mj.loader.load``), runs the controller at real time with the reference ghost, and returns
when the window is closed (or after ``--duration`` seconds of simulated time). Without a display
it prints a one-line error and exits with status 2. The work is in
:func:`rps3_mj.outputs.viewer.view`.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from rps3_mj.cli.argtypes import add_controller_argument, add_scenario_argument, duration_seconds
from rps3_mj.cli.formats import sig

__all__ = ["add_view", "summary_line"]


def summary_line(scenario: str, controller: str, stats: Any, duration: float | None) -> str:
    """The line ``rps3 view`` prints when the viewer closes (numbers with 3 significant
    figures, :func:`rps3_mj.cli.formats.sig`); ``stats``: a
    :class:`rps3_mj.outputs.viewer.ViewStats`-like record (sim_time, wall_time (s),
    max_loop_gap (m), max_abs_error (3,) rad, rad, m)."""
    e = stats.max_abs_error
    tail = (
        f"; peak |e| over the 2nd half {sig(e[0] * 1e3)} mrad, {sig(e[1] * 1e3)} mrad, "
        f"{sig(e[2] * 1e3)} mm"
        if duration is not None
        else ""
    )
    return (
        f"rps3 view: {scenario} / {controller}: {sig(stats.sim_time)} s simulated "
        f"in {sig(stats.wall_time)} s, max loop gap {sig(stats.max_loop_gap)} m{tail}"
    )


def _cmd_view(args: argparse.Namespace) -> int:
    from rps3_mj.outputs import viewer
    from rps3_mj.studies import scenarios

    problem = viewer.display_problem()
    if problem is not None:
        sys.stderr.write(f"rps3 view: error: {problem}\n")
        return 2
    sc = scenarios.get(args.scenario)
    (name,) = args.controller
    stats = viewer.view(sc, name, duration=args.duration)
    sys.stdout.write(summary_line(sc.name, name, stats, args.duration) + "\n")
    return 0


def add_view(subparsers: argparse._SubParsersAction) -> None:
    """Register ``rps3 view``."""
    p = subparsers.add_parser(
        "view",
        help="watch a scenario live in MuJoCo's viewer (controller in the loop)",
        description="Open MuJoCo's interactive viewer on the 3-RPS scene and run a scenario's "
        "controller in the loop at real time, with a translucent ghost of the "
        "reference pose. Push the platform with the mouse (double-click it, then "
        "Ctrl + right-drag) to see the controller react. Needs a display.",
    )
    add_scenario_argument(p)
    add_controller_argument(p, default="smc", most=1, what="controller in the loop")
    p.add_argument(
        "--duration",
        type=duration_seconds,
        default=None,
        help="stop after this much simulated time in s (default: when the window is closed)",
    )
    p.set_defaults(func=_cmd_view, renders="window")  # MUJOCO_GL checked; the display below
