"""``rps3 sweep SPEC.toml --out DIR``: a Monte-Carlo study / parameter sweep, resumable.

The spec format is documented in :mod:`rps3_mj.studies.robustness.spec`;
``rps3 sweep --example`` prints a commented spec that runs as it is. Chunks of runs go to
local worker processes (``--workers``, default: the CPU count) or to a Dask cluster
(``--scheduler local`` starts a ``LocalCluster``; ``--scheduler tcp://HOST:8786`` uses a
running one). Interrupted (Ctrl-C, killed), the same command resumes: finished chunks are
kept and skipped, and the table is the same as an uninterrupted run's. A spec without
``study.chunk`` is cut into chunks when the study starts
(:func:`rps3_mj.studies.robustness.execute.auto_chunk`); a resume keeps that size.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import TextIO

from rps3_mj.outputs.progress import ProgressBar

__all__ = ["EXAMPLE_SPEC", "SweepProgress", "add_sweep", "run_sweep"]

EXAMPLE_SPEC = """\
# rps3 sweep example: SMC and FL on the analytic plant while the controller's model is off by
# random errors of up to Table 1's deviations (R -12.5 %, r -16.7 %, m_p and inertias -10 %),
# at two levels (exact model, and the full box). Every key is documented in
# rps3_mj/studies/robustness/spec.py. Run it with
#     rps3 sweep example.toml --out sweep_out/
# and again with the same command to resume after an interruption.

[study]
name = "example"
scenario = "nominal"          # nominal, step, sine, uncertain, uncertain+step, uncertain+sine
controllers = ["smc", "fl"]   # every draw is run with each controller (paired comparison)
plant = "analytic"            # or "mujoco" (slower)
sensor = "pose"               # or "encoders": leg lengths + the controller's forward kinematics
duration = 1.5                # s per run (the paper's runs last 10 s)
samples = 4                   # draws per grid point
seed = 1                      # same seed and run id = same draw, on any machine, in any order
# chunk = 8                   # runs per chunk (the unit of work and of resuming); default:
#                             # 2 chunks per worker, chosen at the start and kept on resume
# band = [2e-3, 2e-3, 1e-3]   # success band on phi, theta (rad), Zc (m); default the scenario's

# What the controller believes, relative to the plant: plant * (1 + scale * delta).
[mismatch]
R = { dist = "uniform", spread = 0.125 }    # delta ~ U(-0.125, 0.125)
r = { dist = "uniform", spread = 0.167 }
m_p = { dist = "uniform", spread = 0.10 }
I = { dist = "uniform", spread = 0.10 }     # Ixx, Iyy, Izz together
# scale = 1.0

# The plant can be drawn too (a number is fixed; spread is relative to Table 1's nominal):
# [plant]
# m_p = { dist = "normal", spread = 0.05 }
# R = 0.42

# [disturbance]               # added to every leg force (eq. 37)
# kind = "step"               # none, step or sine
# amplitude = { dist = "uniform", low = 0.0, high = 300.0 }   # N
# frequency = 1.0             # Hz (sine)
# onset = 2.0                 # s

# [initial_offset]            # x(0) - x_r(0) in rad, rad, m
# Zc = { dist = "uniform", low = -0.05, high = 0.05 }

# [noise]                     # white measurement noise, standard deviation per sample
# pose_std = [1e-4, 1e-4, 1e-4]     # rad, rad, m (sensor = "pose"); also pose_rate_std
# encoder_std = 1e-5                # m (sensor = "encoders"); also encoder_rate_std

# [gains.fl]
# omega = 15.0                # double pole (1/s): Kp = omega^2, Kd = 2 omega
# [gains.smc]
# eps = [8.0, 8.0, 10.0]

# A grid sweeps any scalar key (full factorial, `samples` draws at every point), e.g.
# "gains.fl.omega" = [10, 15, 20] or "study.sensor" = ["pose", "encoders"].
[grid]
"mismatch.scale" = [0.0, 1.0]
"""


def SweepProgress(stream: TextIO, *, enabled: bool, width: int = 28) -> ProgressBar:
    """The sweep's progress bar: runs done, runs/s and ETA (one :class:`ProgressBar`)."""
    return ProgressBar(
        "sweep",
        stream=stream,
        enabled=enabled,
        width=width,
        unit="runs",
        integer=True,
        rate=True,
        eta=True,
    )


def run_sweep(
    args: argparse.Namespace, *, stdout: TextIO | None = None, stderr: TextIO | None = None
) -> int:
    """Do ``rps3 sweep``; returns the exit code."""
    out = sys.stdout if stdout is None else stdout
    err = sys.stderr if stderr is None else stderr
    if args.example:
        out.write(EXAMPLE_SPEC)
        return 0
    if args.spec is None or args.out is None:
        raise ValueError("give a spec file and --out DIR (or --example for a spec to start from)")
    from rps3_mj.outputs.sweep_report import write_outputs
    from rps3_mj.studies.robustness.execute import run_study
    from rps3_mj.studies.robustness.spec import load_spec

    spec = load_spec(args.spec)
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    show = err.isatty() if args.progress is None else bool(args.progress)
    bar = SweepProgress(err, enabled=show)
    t0 = time.perf_counter()
    try:
        store, outcome = run_study(
            spec, args.out, workers=workers, scheduler=args.scheduler, progress=bar
        )
    except KeyboardInterrupt as exc:  # SIGINT, or SIGTERM via the CLI's catch_signals
        bar.close()
        err.write(
            f"rps3 sweep: interrupted; finished chunks are kept in {args.out}/chunks; "
            f"run the same command again to resume\n"
        )
        return int(getattr(exc, "exit_status", 130))
    bar.close()
    elapsed = time.perf_counter() - t0
    report = write_outputs(store, figures=args.figures, elapsed_s=elapsed)
    rows = store.rows()
    counts = {s: sum(r["status"] == s for r in rows) for s in ("ok", "diverged", "infeasible")}
    out.write(
        f"study '{spec.name}': {outcome.total_runs} runs ({outcome.skipped_runs} already "
        f"done, {outcome.ran_runs} run now in {elapsed:.1f} s); ok {counts['ok']}, "
        f"diverged {counts['diverged']}, infeasible {counts['infeasible']}\n"
    )
    for c in spec.controllers:
        for p in spec.points:
            rs = [
                r
                for r in rows
                if r["controller"] == c and r["point"] == p.index and r["status"] != "infeasible"
            ]
            if rs:
                k = sum(bool(r["success"]) for r in rs)
                g = ", ".join(f"{key} = {v}" for key, v in p.grid_values.items())
                out.write(f"  {c.upper():<3} {g or 'all draws':<30} success {k}/{len(rs)}\n")
    out.write(f"wrote {store.root / 'summary.csv'} and {report}\n")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    return run_sweep(args)


def _workers_type(value: str) -> int:
    try:
        n = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--workers must be an integer, got {value!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"--workers must be >= 1, got {n}")
    return n


def add_sweep(subparsers: argparse._SubParsersAction) -> None:
    """Register ``rps3 sweep``."""
    p = subparsers.add_parser(
        "sweep",
        help="Monte-Carlo study / parameter sweep from a TOML spec (resumable)",
        description="Run a robustness study: random draws of parameters, model mismatch, "
        "disturbances, initial off-track and sensor noise, and/or a grid over "
        "any of them, with SMC and FL, in chunks on local processes or Dask. "
        "Writes summary.csv (one row per run), figures/ and report.md to --out. "
        "Re-running the same command on the same --out resumes.",
        epilog="Dask: pip install 'rps3_mj[dask]'. On a cluster, start 'dask scheduler' on "
        "one machine and 'dask worker tcp://HOST:8786 --nthreads 1' on each worker "
        "machine (same rps3_mj version installed), then pass --scheduler "
        "tcp://HOST:8786. Only this process writes to --out.",
    )
    p.add_argument("spec", nargs="?", type=Path, help="the study spec (TOML)")
    p.add_argument("--out", type=Path, help="output folder (created; resumed if it exists)")
    p.add_argument(
        "--workers",
        type=_workers_type,
        default=None,
        help="worker processes (default: the CPU count; with --scheduler local the "
        "LocalCluster's size; with a scheduler address give the cluster's "
        "worker count). A new study without study.chunk is cut into 2 chunks "
        "per worker (fewer, larger batches are faster), kept on resume",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS|local",
        help="run the chunks on Dask: 'local' (LocalCluster) or a scheduler address",
    )
    p.add_argument(
        "--example",
        action="store_true",
        help="print a commented example spec that runs as it is, and exit",
    )
    p.add_argument(
        "--figures",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="write figures/*.png (default: yes)",
    )
    p.add_argument(
        "--progress",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="progress bar on stderr (default: when stderr is a terminal)",
    )
    p.set_defaults(func=_cmd_sweep)
