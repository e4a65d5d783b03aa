"""``rps3 simulate``: run a scenario of the paper, write results and plots, print a summary.

Files (in ``--out``, default ``./rps3_out/``), named by what distinguishes the run
(:func:`output_stem`): ``<scenario>_<controller>_<plant>[_<sensor>][_<duration>].npz/.csv/.json`` per
controller and ``<scenario>[_<controller>]_<plant>[...]_tracking.png`` (``_error``, ``_force``,
``_sliding``) and ``.mp4`` for the run. The sensor appears when it is not ``pose``, the duration
when it is not the scenario's. Nothing that existed before the run is replaced unless
``--overwrite``; every file is written under a temporary name and renamed when complete.

Before anything is simulated, every option is checked: the output names, the memory the
requested duration needs (:func:`memory_needed` vs ``--max-memory``), and with ``--video`` the
frame rate, size, camera and frame count (:func:`rps3_mj.outputs.video.check_video_request`).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from rps3_mj.cli.argtypes import (
    add_controller_argument,
    add_max_memory_argument,
    add_overwrite_argument,
    add_progress_argument,
    add_scenario_argument,
    controller_list,
    duration_seconds,
    nonnegative_integer,
    nonnegative_number,
    positive_number,
)
from rps3_mj.cli.formats import sig
from rps3_mj.cli.session import Session, format_bytes, memory_limit
from rps3_mj.outputs.plot_worker import PlotWorker
from rps3_mj.outputs.progress import ProgressBar
from rps3_mj.sim import effort
from rps3_mj.sim.effects import Implementation
from rps3_mj.sim.results import ARRAY_FIELDS, Metrics, Result, metrics, result_files
from rps3_mj.sim.scenario import SLIDING_CONTROLLERS
from rps3_mj.studies import scenarios

__all__ = [
    "FIRST_RUN_NOTICE",
    "PLOT_NAMES",
    "add_implementation_arguments",
    "add_simulate",
    "add_simulate_arguments",
    "format_effort_table",
    "format_table",
    "implementation_from_args",
    "kernels_cached",
    "memory_needed",
    "output_stem",
    "run_simulate",
    "simulation_keywords",
]

#: Suffixes of the plots :func:`rps3_mj.outputs.plots.save_figures` writes (``_sliding``
#: only with an SMC run).
PLOT_NAMES: tuple[str, ...] = ("tracking", "error", "force", "sliding")


# ---------------------------------------------------------------------------------------------
# the summary table


def format_table(rows: Sequence[tuple[str, Metrics]]) -> str:
    """The summary table, per axis phi / theta / Zc: RMS and peak error over the second half of
    the run (steady tracking) in mrad, mrad, mm; reaching time (s); peak force (N). Numbers
    carry 3 significant figures (``2.32e-04`` mrad, not ``0.00``)."""

    def trip(v: np.ndarray, scale: float = 1e3) -> str:
        return " ".join(sig(float(x) * scale, 8) for x in v)

    w = 26
    head = (
        f"{'run':<18} | {'RMS e, 2nd half':^{w}} | {'peak |e|, 2nd half':^{w}} | "
        f"{'reaching time':^{w}} | {'peak |F|':>8}"
    )
    axes = f"{'phi':>8} {'theta':>8} {'Zc':>8}"
    sub = f"{'':<18} | {axes} | {axes} | {axes} | {'':>8}"
    units = (
        f"{'':<18} | {'(mrad, mrad, mm)':^{w}} | {'(mrad, mrad, mm)':^{w}} | "
        f"{'(s, s, s)':^{w}} | {'(N)':>8}"
    )
    lines = [head, sub, units, "-" * len(head)]
    for name, m in rows:
        lines.append(
            f"{name:<18} | {trip(m.rms_steady)} | {trip(m.peak_steady)} | "
            f"{trip(m.reaching_time, 1.0)} | {sig(m.peak_force, 8)}"
        )
    return "\n".join(lines)


def format_effort_table(rows: Sequence[tuple[str, Metrics]]) -> str:
    """The effort and chattering of each run (definitions: the guide's page "Effort and
    chattering", :mod:`rps3_mj.sim.effort`), 3 significant figures: force total variation per
    second over the reaching phase and the steady window (N/s), the share of the steady force
    power above 20 Hz (1), RMS force (N), integral of F^2 (N^2 s), actuator energy (J) and
    time at the force limit (s)."""
    cols = (
        ("TV reach", "(N/s)", lambda m: m.tv_reaching),
        ("TV steady", "(N/s)", lambda m: m.chattering),
        (f">{effort.HF_CUTOFF_HZ:g} Hz", "(1)", lambda m: m.hf_share),
        ("RMS F", "(N)", lambda m: m.rms_force),
        ("int F^2", "(N^2 s)", lambda m: m.force_squared_integral),
        ("energy", "(J)", lambda m: m.actuator_energy),
        ("saturated", "(s)", lambda m: m.saturation_time),
    )
    head = f"{'effort':<18} | " + " ".join(f"{h:>9}" for h, _, _ in cols)
    units = f"{'':<18} | " + " ".join(f"{u:>9}" for _, u, _ in cols)
    lines = [head, units, "-" * len(head)]
    for name, m in rows:
        lines.append(f"{name:<18} | " + " ".join(sig(get(m), 9) for _, _, get in cols))
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# names and limits


def _duration_tag(duration: float) -> str:
    ms = duration * 1e3
    if abs(ms - round(ms)) < 1e-6 * max(1.0, ms):
        ms_i = int(round(ms))
        return f"{ms_i // 1000}s" if ms_i % 1000 == 0 else f"{ms_i}ms"
    return f"{duration:g}".replace(".", "p") + "s"


def output_stem(
    scenario: str,
    controller: str | None,
    plant: str,
    *,
    sensor: str = "pose",
    duration: float | None = None,
    default_duration: float | None = None,
) -> str:
    """The file name stem of a run: ``<scenario>[_<controller>]_<plant>[_<sensor>][_<dur>]``.

    ``+`` in combined scenario names becomes ``_`` (``uncertain_step``); ``controller=None``
    names what both controllers share (plots, the side-by-side video); the sensor appears
    unless it is ``"pose"``; the duration (``2s``, ``250ms``) when it differs from
    ``default_duration``. Two runs that differ in any of these get different names.
    """
    parts = [scenario.replace("+", "_")]
    if controller is not None:
        parts.append(controller)
    parts.append(plant)
    if sensor != "pose":
        parts.append(sensor)
    if duration is not None and (
        default_duration is None or abs(duration - default_duration) > 1e-12
    ):
        parts.append(_duration_tag(duration))
    return "_".join(parts)


def memory_needed(duration: float, control_dt: float, runs: int) -> float:
    """Bytes ``runs`` simulations of ``duration`` (s) sampled every ``control_dt`` (s) need at
    their peak: every run's samples (the :data:`ARRAY_FIELDS`, float64) stay in memory for the
    plots, plus two more run's worth while one is written to CSV."""
    samples = math.floor(duration / control_dt + 0.5) + 1
    per_sample = 8 * sum(ARRAY_FIELDS.values())
    return float(samples) * per_sample * (runs + 2)


# ---------------------------------------------------------------------------------------------
# the first run

#: The line ``rps3 simulate`` prints (stderr) when numba's cache lacks the kernels it needs.
FIRST_RUN_NOTICE = (
    "rps3 simulate: first run: compiling the numerical kernels (numba; once, they are cached "
    "for later runs); this run takes about 6 times as long as the next ones"
)


def kernels_cached(plant: str, sensor: str = "pose") -> bool:
    """Whether numba's on-disk cache holds the compiled kernels a ``rps3 simulate`` of this
    plant and sensor uses (:func:`rps3_mj.model.jit.cache_is_fresh`; a file-system check,
    numba is not imported): the physics core, the reference screen, and the one control
    period's kernel (:mod:`rps3_mj.sim.period`) or, for the general loop (encoder sensor),
    the law evaluator (:func:`rps3_mj.control.law.evaluate`)."""
    from rps3_mj.model import jit

    pkg = Path(__file__).resolve().parent.parent
    core = str(pkg / "model" / "core.py")
    laws = [
        str(pkg / "control" / f"{m}.py")
        for m in ("law", "integral_action", "pid", "super_twisting")
    ]
    need = [(core, []), (str(pkg / "control" / "references.py"), [core])]
    period = str(pkg / "sim" / "period.py")
    sim = [str(pkg / "sim" / f"{m}.py") for m in ("status", "period")]
    if plant == "mujoco" and sensor == "pose":
        plant_files = [str(pkg / "sim" / "mujoco_rollout.py"), str(pkg / "mj" / "state.py")]
        need.append((period, [core, *laws, *sim, *plant_files, str(pkg / "mj" / "native.py")]))
    elif plant == "analytic" and sensor == "pose":
        plant_files = [str(pkg / "sim" / f"{m}.py") for m in ("analytic_rollout", "rk4")]
        need.append((period, [core, *laws, *sim, *plant_files]))
    else:  # the general loop evaluates the law (rps3_mj.control.law.evaluate)
        need.append((laws[0], [core, *laws[1:]]))
    return all(jit.cache_is_fresh(src, deps) for src, deps in need)


# ---------------------------------------------------------------------------------------------
# the command


def add_simulate_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``rps3 simulate``."""
    add_scenario_argument(p)
    add_controller_argument(p, default="both")
    p.add_argument(
        "--plant",
        choices=("mujoco", "analytic"),
        default="mujoco",
        help="simulated manipulator (default: mujoco)",
    )
    p.add_argument(
        "--sensor",
        choices=("pose", "encoders"),
        default="pose",
        help="controller reads the platform pose, or the leg encoders + forward "
        "kinematics with its own model (either plant; default: pose)",
    )
    p.add_argument(
        "--duration",
        type=duration_seconds,
        default=None,
        help="simulated time in s (default: the scenario's, 10 s)",
    )
    p.add_argument(
        "--out", type=Path, default=Path("rps3_out"), help="output directory (default: ./rps3_out/)"
    )
    add_overwrite_argument(p)
    add_max_memory_argument(
        p,
        help="refuse a run that needs more memory (checked before anything runs; "
        "default: 3/4 of the memory available)",
    )
    add_progress_argument(
        p, more="; --no-progress also silences the first run's line about compiling"
    )
    p.add_argument(
        "--video",
        action="store_true",
        help="render an mp4 of the run(s) right after simulating (2 to 4 controllers: "
        "side by side); the video options below apply",
    )
    add_implementation_arguments(p)
    from rps3_mj.cli.render import add_render_arguments

    add_render_arguments(p, positional=False)


# ---------------------------------------------------------------------------------------------
# implementation effects (rps3_mj.sim.effects)


def add_implementation_arguments(p: argparse.ArgumentParser) -> None:
    """The implementation effects of a run (:class:`rps3_mj.sim.effects.Implementation`):
    ``--control-period``, ``--delay``, ``--actuator-bandwidth``, ``--force-rate-limit``,
    ``--encoder-resolution``, ``--pose-noise``, ``--rate-noise``, ``--seed``."""
    g = p.add_argument_group(
        "implementation effects",
        "what separates the simulated controller from one on hardware (default: none, the "
        "paper's loop); periods and delays are whole plant steps (1 ms): a value between steps "
        "is refused, not rounded",
    )
    # (option, type, default, metavar, help) of each effect
    table = (
        ("--control-period", positive_number("--control-period", "s"), None, "S",
         ("the controller samples and holds its force every S seconds (zero-order hold; "
         "default: every plant step)")),
        ("--delay", nonnegative_number("--delay", "s"), 0.0, "S",
         "measurement-to-actuation delay in s (default: 0)"),
        ("--actuator-bandwidth", positive_number("--actuator-bandwidth", "Hz"), None, "HZ",
         ("first-order actuator lag per leg, tau = 1/(2 pi HZ) (at most the Nyquist rate of "
         "the plant step, 500 Hz; default: none)")),
        ("--force-rate-limit", positive_number("--force-rate-limit", "N/s"), None, "N_PER_S",
         "slew limit of each leg force in N/s (default: none)"),
        ("--encoder-resolution", positive_number("--encoder-resolution", "m"), None, "M",
         "leg encoder quantum in m (with --sensor encoders; default: exact)"),
        ("--pose-noise", nonnegative_number("--pose-noise", "(rad, rad, m)"), 0.0, "STD",
         "std of white noise on each measured pose coordinate phi, theta (rad), Zc (m)"),
        ("--rate-noise", nonnegative_number("--rate-noise", "(rad/s, rad/s, m/s)"), 0.0, "STD",
         "std of white noise on each measured pose rate (rad/s, rad/s, m/s)"),
        ("--seed", nonnegative_integer, None, "N",
         "seed of the noise (default: a fresh one each run, recorded as null)"),
    )  # fmt: skip
    for option, kind, default, metavar, text in table:
        g.add_argument(option, type=kind, default=default, metavar=metavar, help=text)


def implementation_from_args(args: argparse.Namespace) -> Implementation:
    """The :class:`Implementation` the options of ``args`` ask for (absent ones: ideal)."""
    ideal = Implementation()
    return Implementation(
        **{
            f.name: getattr(args, f.name, getattr(ideal, f.name))
            for f in dataclasses.fields(Implementation)
        }
    )


def simulation_keywords(
    implementation: Implementation, dt: float, duration: float, sensor: str
) -> dict[str, Any]:
    """Validate ``implementation`` for a run of ``duration`` (s) at plant step ``dt`` (s) and
    return the keywords that pass it to :func:`rps3_mj.sim.loop.run_scenarios`: ``{}`` for an
    ideal record (or a control period equal to the plant step and nothing else), else
    ``{"implementation": ...}``.

    Raises:
        ValueError: a value :meth:`Implementation.validate` refuses (one line naming the
            option).
    """
    implementation.validate(dt, duration, sensor=sensor)
    if implementation.steps(dt)[0] == 1:
        implementation = dataclasses.replace(implementation, control_period=None)
    if implementation.is_ideal:
        return {}
    return {"implementation": implementation}


def _planned(
    out_dir: Path, stems: dict[str, str], shared: str, kinds: Sequence[str], video: bool
) -> list[Path]:
    files = [f for k in kinds for f in result_files(out_dir / stems[k])]
    files += [
        out_dir / f"{shared}_{name}.png"
        for name in PLOT_NAMES
        if name != "sliding" or any(k in SLIDING_CONTROLLERS for k in kinds)
    ]
    if video:
        files.append(out_dir / f"{shared}.mp4")
    return files


def run_simulate(
    args: argparse.Namespace, *, stdout: TextIO | None = None, stderr: TextIO | None = None
) -> tuple[int, list[Result]]:
    """Do ``rps3 simulate``; returns (exit code, results).

    ``args.session`` (a :class:`rps3_mj.cli.session.Session`, made if absent) records the files
    written. Raises ``ValueError``/``FileExistsError`` for a request that cannot be served,
    before anything is simulated.
    """
    out_stream = sys.stdout if stdout is None else stdout
    err_stream = sys.stderr if stderr is None else stderr
    session = Session.of(args, "simulate")
    sc = scenarios.get(args.scenario)
    kinds = list(
        controller_list(args.controller) if isinstance(args.controller, str) else args.controller
    )
    duration = sc.duration if args.duration is None else float(args.duration)
    show = err_stream.isatty() if args.progress is None else bool(args.progress)
    out_dir = Path(args.out)
    naming = dict(sensor=args.sensor, duration=duration, default_duration=sc.duration)
    stems = {k: output_stem(sc.name, k, args.plant, **naming) for k in kinds}
    shared = output_stem(sc.name, None if len(kinds) > 1 else kinds[0], args.plant, **naming)
    video = bool(getattr(args, "video", False))

    # --- every check before anything runs
    steps = duration / sc.control_dt
    if round(steps) < 1 or abs(round(steps) - steps) > 1e-9 * max(1.0, steps):
        raise ValueError(
            f"--duration {duration:g} s is not a whole number of control periods "
            f"({sc.control_dt:g} s): try {max(1, round(steps)) * sc.control_dt:g}"
        )
    need = memory_needed(duration, sc.control_dt, len(kinds))
    limit = memory_limit(getattr(args, "max_memory", None))
    if need > limit:
        samples = math.floor(steps + 0.5) + 1
        count = f"{samples:,}" if samples < 1e12 else f"{float(samples):.3g}"
        raise ValueError(
            f"--duration {duration:g} s needs about {format_bytes(need)} of memory "
            f"({len(kinds)} run(s) of {count} samples); the limit is {format_bytes(limit)} "
            f"(--max-memory GB to change it)"
        )
    if video:
        from rps3_mj.cli.render import MAX_PANELS, render_options_from_args
        from rps3_mj.outputs import video as render

        if len(kinds) > MAX_PANELS:
            raise ValueError(
                f"--video shows at most {MAX_PANELS} controllers side by side, got {len(kinds)} "
                f"({','.join(kinds)}): give --controller at most {MAX_PANELS} names"
            )
        opts = render_options_from_args(args)
        request = {k: opts[k] for k in ("fps", "size", "camera", "slowmo", "max_frames")}
        out = out_dir / f"{shared}.mp4"
        render.check_video_request(duration=duration, panels=len(kinds), out=out, **request)
    effects = simulation_keywords(implementation_from_args(args), sc.dt, duration, args.sensor)
    if out_dir.exists() and not out_dir.is_dir():
        raise NotADirectoryError(f"--out {out_dir} exists and is not a directory")
    session.outputs.check(_planned(out_dir, stems, shared, kinds, video))
    _make_folder(out_dir)
    if not kernels_cached(args.plant, args.sensor):
        if args.progress is not False:
            err_stream.write(FIRST_RUN_NOTICE + "\n")
            err_stream.flush()
        session.activity = "compiling the numerical kernels (first run)"
    else:
        session.activity = "loading the simulation's modules"

    # the plots' process, warming up (imports) while this one simulates
    with PlotWorker.start() if _plot_worker_pays() else contextlib.nullcontext() as plotter:
        plan = _Plan(sc, kinds, stems, shared, out_dir, show=show, video=video)
        return _simulate_and_write(args, session, plan, out_stream, err_stream, plotter, effects)


def _make_folder(out_dir: Path) -> None:
    """Create ``--out`` (and missing parents) and check that it takes files, before anything
    runs; one line naming the folder otherwise."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        blocker = next((p for p in out_dir.parents if p.exists() and not p.is_dir()), None)
        why = f"{blocker} is a file" if blocker is not None else (exc.strerror or str(exc))
        raise OSError(f"--out {out_dir}: cannot create the folder ({why})") from None
    if not os.access(out_dir, os.W_OK | os.X_OK):
        raise PermissionError(f"--out {out_dir}: the folder is not writable")


def _plot_worker_pays() -> bool:
    """A second process draws the plots when it saves time: two cores or more and matplotlib
    not imported yet (in a process that has it, e.g. a test session, drawing here is cheap)."""
    return (
        (os.cpu_count() or 1) > 1
        and "matplotlib" not in sys.modules
        and os.environ.get("RPS3_PLOT_WORKER", "1") != "0"
    )


@dataclass(frozen=True)
class _Plan:
    """What ``rps3 simulate`` decided before running: the scenario, the controllers, the file
    stems per controller and shared (plots, video), the folder, the progress bar, the video."""

    sc: Any
    kinds: list[str]
    stems: dict[str, str]
    shared: str
    out_dir: Path
    show: bool
    video: bool


def _simulate_and_write(
    args: argparse.Namespace,
    session: Session,
    plan: _Plan,
    out_stream: TextIO,
    err_stream: TextIO,
    plotter: PlotWorker | None,
    effects: dict[str, Any],
) -> tuple[int, list[Result]]:
    from rps3_mj.sim.loop import run_scenarios

    sc, kinds, stems, shared, out_dir = plan.sc, plan.kinds, plan.stems, plan.shared, plan.out_dir
    show, video = plan.show, plan.video

    rows: list[tuple[str, Metrics]] = []
    code = 0
    # all controllers as one batch (run in lockstep, MuJoCo runs on parallel threads)
    compiling = session.activity.startswith("compiling")
    session.activity = (
        f"{'compiling the numerical kernels (first run) and ' if compiling else ''}"
        f"simulating {' and '.join(k.upper() for k in kinds)} on the {args.plant} plant"
    )
    bar = ProgressBar(f"{'+'.join(kinds)} {args.plant}", stream=err_stream, enabled=show)
    batch = run_scenarios(
        sc,
        kinds,
        plant=args.plant,
        duration=args.duration,
        sensor=args.sensor,
        progress=bar,
        **effects,
    )
    bar.close()
    done: list[tuple[str, Result]] = []
    for kind, res, status, error in zip(kinds, batch, batch.status, batch.errors, strict=True):
        if status != "ok":
            err_stream.write(f"rps3 simulate: {error}\n")
            if len(res):
                partial = out_dir / f"{stems[kind]}_partial"
                session.activity = f"writing the partial {kind.upper()} result"
                session.outputs.check(result_files(partial))
                paths = res.save(partial)
                session.outputs.record(paths)
                err_stream.write(f"partial result written to {paths[0]}\n")
            code = 1
            continue
        m = metrics(res, sc.reach_band)
        # the summary numbers travel with the files (npz, json sidecar of the CSV)
        res = dataclasses.replace(res, metadata={**res.metadata, "metrics": m.to_dict()})
        done.append((kind, res))
        rows.append((f"{kind.upper()} ({args.plant})", m))
    results = [res for _, res in done]
    if results:
        session.activity = "writing the results and the plots"
        figs = _write_outputs(session, done, out_dir, stems, shared, plotter)
        out_stream.write(f"scenario '{sc.name}': {sc.description}\n")
        out_stream.write(format_table(rows) + "\n")
        out_stream.write(format_effort_table(rows) + "\n")
        for res in results:
            cfg = res.metadata.get("controller_config", {})
            bound = cfg.get("perturbation_bound")
            if bound is not None and max(bound) > 0:
                fm = ", ".join(f"{v:.3g}" for v in bound)
                mg = ", ".join(f"{v:.3g}" for v in cfg["eps_margin"])
                out_stream.write(
                    f"SMC: matched perturbation of the disturbance f_m = ({fm}) "
                    f"(rad/s^2, rad/s^2, m/s^2); eps / f_m = ({mg})\n"
                )
        band = sc.reach_band
        out_stream.write(
            f"reaching time: |e| stays within ({band[0] * 1e3:g} mrad, "
            f"{band[1] * 1e3:g} mrad, {band[2] * 1e3:g} mm)\n"
        )
        out_stream.write(
            f"wrote {len(results)} result(s) (.npz, .csv, .json) and {len(figs)} plot(s) to {out_dir}/\n"
        )
        if video:
            from rps3_mj.cli.render import fit_overlay, render_options_from_args
            from rps3_mj.outputs import video as render
            from rps3_mj.outputs.progress import progress_printer

            session.activity = "rendering the video"
            path = out_dir / f"{shared}.mp4"
            session.outputs.check([path])
            opts = render_options_from_args(args)
            notes = fit_overlay(opts, len(results))
            progress = progress_printer(err_stream) if show else None
            overwrite = session.outputs.overwrite
            stats = render.render_result(
                results, path, progress=progress, overwrite=overwrite, **opts
            )
            session.outputs.record([stats.path])
            tail = "".join(f"; {n}" for n in notes)
            out_stream.write(f"wrote {stats.path} ({stats.frames} frames){tail}\n")
    return code, results


def _write_outputs(
    session: Session,
    done: Sequence[tuple[str, Result]],
    out_dir: Path,
    stems: dict[str, str],
    shared: str,
    plotter: PlotWorker | None = None,
) -> list[Path]:
    """Write each result (``.npz``, ``.csv``, ``.json``) and the plots; returns the plot paths.

    With a ``plotter`` (a warm :class:`PlotWorker` process) the plots are drawn there while
    this process writes the results. Without, the results are written on a second thread
    while this one draws the plots (the npz compression, zlib, runs without the GIL). Every
    file completed is recorded in the session's ledger, also when the plots fail or the
    command is interrupted (the writer is waited for: it finishes its complete, atomically
    renamed files; the worker reports what it completed).
    """
    from concurrent.futures import ThreadPoolExecutor

    def write_results() -> None:
        for kind, res in done:
            session.outputs.record(res.save(out_dir / stems[kind]))

    if plotter is not None:
        record = lambda p: session.outputs.record([p])  # noqa: E731
        plotter.submit([res for _, res in done], out_dir, shared, on_done=record)
        write_results()
        return plotter.wait()

    from rps3_mj.outputs.plots import save_figures

    with ThreadPoolExecutor(1, thread_name_prefix="rps3-save") as pool:
        saved = pool.submit(write_results)
        try:
            figs = save_figures([res for _, res in done], out_dir, shared)
            session.outputs.record(figs)
        finally:
            exc = saved.exception()  # waits; the writer's own error, if the plots succeeded
    if exc is not None:
        raise exc
    return figs


def _cmd_simulate(args: argparse.Namespace) -> int:
    return run_simulate(args)[0]


def add_simulate(subparsers: argparse._SubParsersAction) -> None:
    """Register ``rps3 simulate``."""
    p = subparsers.add_parser(
        "simulate",
        help="run a scenario of the paper and plot it",
        description="Simulate the 3-RPS tracking the paper's sinusoidal reference under SMC "
        "and/or FL; write plots (PNG) and data (.npz; .csv with its header first and the metadata in a .json sidecar); print a summary. "
        "Existing files are never replaced without --overwrite; every option and "
        "the memory the run needs are checked before anything runs.",
    )
    add_simulate_arguments(p)
    p.set_defaults(func=_cmd_simulate)
