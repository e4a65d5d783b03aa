"""The ``rps3`` command line: ``rps3 simulate`` (the main job) and further subcommands.

``rps3 simulate`` runs one of the paper's scenarios (``rps3_mj.scenarios``) with SMC, FL or
both on the MuJoCo or the analytic plant, writes ``<scenario>_<controller>_<plant>.npz/.csv``
and PNG plots into ``--out`` (default ``./rps3_out/``) and prints a table of RMS and peak
error over the second half of the run, reaching time and peak force per controller.

Extending: every subcommand is a function ``add(subparsers)`` in :data:`SUBCOMMANDS` that
registers its parser and sets ``func`` (``args -> exit code``). ``rps3 simulate``'s work is in
:func:`run_simulate`, which returns the results so that e.g. a ``--video`` option can reuse
them; options are added to its parser in :func:`add_simulate_arguments`.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; must precede importing mujoco

import argparse  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable, Sequence  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import TextIO  # noqa: E402

import numpy as np  # noqa: E402

from rps3_mj.studies import scenarios  # noqa: E402
from rps3_mj.sim.results import Metrics, Result, metrics  # noqa: E402
from rps3_mj.cli.sweep import add_sweep  # noqa: E402
from rps3_mj.cli.view import add_view  # noqa: E402

__all__ = ["main", "build_parser", "run_simulate", "add_simulate_arguments", "SUBCOMMANDS",
           "ProgressBar", "format_table"]


class ProgressBar:
    """A one-line stderr progress bar: ``label [#####.....]  50%  5.0/10.0 s``."""

    def __init__(self, label: str, *, stream: TextIO | None = None, enabled: bool = True,
                 width: int = 30) -> None:
        self.label = label
        self.stream = sys.stderr if stream is None else stream
        self.enabled = enabled
        self.width = width
        self._t0 = time.perf_counter()

    def __call__(self, t: float, duration: float) -> None:
        if not self.enabled:
            return
        frac = min(1.0, max(0.0, t / duration)) if duration > 0 else 1.0
        n = int(round(frac * self.width))
        wall = time.perf_counter() - self._t0
        self.stream.write(f"\r{self.label:<12} [{'#' * n}{'.' * (self.width - n)}] "
                          f"{100 * frac:3.0f}%  {t:5.1f}/{duration:.1f} s sim  {wall:5.1f} s")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def format_table(rows: Sequence[tuple[str, Metrics]]) -> str:
    """The summary table (angles in mrad, Zc in mm, per axis phi / theta / Zc): RMS and peak
    error over the second half of the run (steady tracking), reaching time, peak force."""
    def trip(v: np.ndarray, scale: float = 1e3, fmt: str = "{:7.2f}") -> str:
        return " ".join(fmt.format(x * scale) if math.isfinite(x) else f"{'never':>7}"
                        for x in v)

    head = (f"{'run':<18} | {'RMS e, 2nd half':^23} | {'peak |e|, 2nd half':^23} | "
            f"{'reaching time (s)':^23} | {'peak |F|':>8}")
    sub = (f"{'':<18} | {'phi   theta    Zc':^23} | {'phi   theta    Zc':^23} | "
           f"{'phi   theta    Zc':^23} | {'(N)':>8}")
    lines = [head, sub, f"{'':<18} | {'(mrad, mrad, mm)':^23} | {'(mrad, mrad, mm)':^23} | "
             f"{'':^23} |", "-" * len(head)]
    for name, m in rows:
        lines.append(f"{name:<18} | {trip(m.rms_steady)} | {trip(m.peak_steady)} | "
                     f"{trip(m.reaching_time, 1.0, '{:7.3f}')} | {m.peak_force:8.1f}")
    return "\n".join(lines)


def _scenario_type(name: str) -> str:
    try:
        return scenarios.get(name).name
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _duration_type(value: str) -> float:
    try:
        d = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"duration must be a number of seconds, got {value!r}")
    if not (math.isfinite(d) and d > 0):
        raise argparse.ArgumentTypeError(f"duration must be > 0 s, got {value!r}")
    return d


def add_simulate_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``rps3 simulate``."""
    p.add_argument("--scenario", type=_scenario_type, default="nominal",
                   help=f"one of {', '.join(scenarios.names())} (default: nominal)")
    p.add_argument("--controller", choices=("smc", "fl", "both"), default="both",
                   help="controller(s) to run (default: both)")
    p.add_argument("--plant", choices=("mujoco", "analytic"), default="mujoco",
                   help="simulated manipulator (default: mujoco)")
    p.add_argument("--sensor", choices=("pose", "encoders"), default="pose",
                   help="controller reads the platform pose, or the leg encoders + forward "
                        "kinematics with its own model (either plant; default: pose)")
    p.add_argument("--duration", type=_duration_type, default=None,
                   help="simulated time in s (default: the scenario's, 10 s)")
    p.add_argument("--out", type=Path, default=Path("rps3_out"),
                   help="output directory (default: ./rps3_out/)")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar on stderr (default: when stderr is a terminal)")
    p.add_argument("--video", action="store_true",
                   help="render an mp4 of the run(s) right after simulating (two controllers: "
                        "side by side); the video options below apply")
    from rps3_mj.outputs.video import add_render_arguments

    add_render_arguments(p, positional=False)


def run_simulate(args: argparse.Namespace, *, stdout: TextIO | None = None,
                 stderr: TextIO | None = None) -> tuple[int, list[Result]]:
    """Do ``rps3 simulate``; returns (exit code, results)."""
    out_stream = sys.stdout if stdout is None else stdout
    err_stream = sys.stderr if stderr is None else stderr
    from rps3_mj.sim.loop import run_scenario

    sc = scenarios.get(args.scenario)
    kinds = ["smc", "fl"] if args.controller == "both" else [args.controller]
    show = err_stream.isatty() if args.progress is None else bool(args.progress)
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = sc.name.replace("+", "_")
    results: list[Result] = []
    rows: list[tuple[str, Metrics]] = []
    code = 0
    # all controllers as one batch (run in lockstep, MuJoCo runs on parallel threads)
    bar = ProgressBar(f"{'+'.join(kinds)} {args.plant}", stream=err_stream, enabled=show)
    batch = run_scenario(sc, kinds, plant=args.plant, duration=args.duration,
                         sensor=args.sensor, progress=bar)
    bar.close()
    for kind, res, status, error in zip(kinds, batch, batch.status, batch.errors):
        if status != "ok":
            err_stream.write(f"rps3 simulate: {error}\n")
            if len(res):
                paths = res.save(out_dir / f"{stem}_{kind}_{args.plant}_partial")
                err_stream.write(f"partial result written to {paths[0]}\n")
            code = 1
            continue
        res.save(out_dir / f"{stem}_{kind}_{args.plant}")
        results.append(res)
        rows.append((f"{kind.upper()} ({args.plant})", metrics(res, sc.reach_band)))
    if results:
        from rps3_mj.outputs.plots import save_figures

        figs = save_figures(results, out_dir, f"{stem}_{args.plant}")
        out_stream.write(f"scenario '{sc.name}': {sc.description}\n")
        out_stream.write(format_table(rows) + "\n")
        for res in results:
            cfg = res.metadata.get("controller_config", {})
            bound = cfg.get("perturbation_bound")
            if bound is not None and max(bound) > 0:
                fm = ", ".join(f"{v:.3g}" for v in cfg["perturbation_bound"])
                mg = ", ".join(f"{v:.3g}" for v in cfg["eps_margin"])
                out_stream.write(f"SMC: matched perturbation of the disturbance f_m = ({fm}) "
                                 f"(rad/s^2, rad/s^2, m/s^2); eps / f_m = ({mg})\n")
        band = sc.reach_band
        out_stream.write(f"reaching time: |e| stays within ({band[0] * 1e3:g} mrad, "
                         f"{band[1] * 1e3:g} mrad, {band[2] * 1e3:g} mm)\n")
        out_stream.write(f"wrote {len(results)} result(s) (.npz, .csv) and "
                         f"{len(figs)} plot(s) to {out_dir}/\n")
        if getattr(args, "video", False):
            from rps3_mj.outputs import video as render

            video = out_dir / f"{stem}_{args.plant}.mp4"
            stats = render.render_result(
                results, video, progress=render.progress_printer(err_stream) if show else None,
                **render.render_options_from_args(args))
            out_stream.write(f"wrote {stats.path} ({stats.frames} frames)\n")
    return code, results


def _cmd_simulate(args: argparse.Namespace) -> int:
    return run_simulate(args)[0]


def add_simulate(subparsers: argparse._SubParsersAction) -> None:
    """Register ``rps3 simulate``."""
    p = subparsers.add_parser(
        "simulate", help="run a scenario of the paper and plot it",
        description="Simulate the 3-RPS tracking the paper's sinusoidal reference under SMC "
                    "and/or FL; write plots (PNG) and data (.npz, .csv); print a summary.")
    add_simulate_arguments(p)
    p.set_defaults(func=_cmd_simulate)


def _cmd_render(args: argparse.Namespace) -> int:
    from rps3_mj.outputs import video as render

    show = sys.stderr.isatty() if args.progress is None else bool(args.progress)
    path = render.render_from_args(
        args, progress=render.progress_printer(sys.stderr) if show else None)
    sys.stdout.write(f"wrote {path}\n")
    return 0


def add_render(subparsers: argparse._SubParsersAction) -> None:
    """Register ``rps3 render``."""
    from rps3_mj.outputs.video import add_render_arguments

    p = subparsers.add_parser(
        "render", help="render saved result(s) into an H.264 mp4 (offscreen)",
        description="Render one saved simulation result (.npz from rps3 simulate), or several "
                    "side by side, into an mp4 with MuJoCo's offscreen renderer: the platform, "
                    "a translucent ghost of the reference pose, legs coloured by force and an "
                    "overlay with time, controller, scenario and tracking error.")
    add_render_arguments(p)
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="progress bar on stderr (default: when stderr is a terminal)")
    p.set_defaults(func=_cmd_render)


#: Subcommand registrars, ``add(subparsers)``; append to add a subcommand.
SUBCOMMANDS: list[Callable[[argparse._SubParsersAction], None]] = [add_simulate, add_render,
                                                                  add_view, add_sweep]


def build_parser() -> argparse.ArgumentParser:
    """The ``rps3`` argument parser with every registered subcommand."""
    parser = argparse.ArgumentParser(
        prog="rps3", description="3-RPS parallel manipulator (Shahidi et al. 2017): SMC and "
                                 "FL control on an analytic and a MuJoCo model")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for add in SUBCOMMANDS:
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``rps3``; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except (ValueError, RuntimeError, OSError) as exc:
        sys.stderr.write(f"rps3 {args.command}: error: {exc}\n")
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
