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
import math
import os
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

from rps3_mj.cli.argtypes import add_max_memory_argument, add_progress_argument, whole_number
from rps3_mj.cli.session import format_bytes, memory_limit
from rps3_mj.cli.simulate import memory_needed
from rps3_mj.outputs.progress import ProgressBar

if TYPE_CHECKING:  # the study modules load numba kernels: imported when a sweep runs
    from rps3_mj.studies.robustness.execute import ClusterInfo
    from rps3_mj.studies.robustness.spec import StudySpec

__all__ = [
    "EXAMPLE_SPEC",
    "ROW_DISK_BYTES",
    "ROW_MEMORY_BYTES",
    "SweepPlan",
    "SweepProgress",
    "add_sweep",
    "plan_sweep",
    "run_sweep",
    "usable_cores",
]

EXAMPLE_SPEC = """\
# rps3 sweep example: SMC and FL on the analytic plant while the controller's model is off by
# random errors of up to Table 1's deviations (R -12.5 %, r -16.7 %, m_p and inertias -10 %),
# at two levels (exact model, and the full box). Every key is documented in
# rps3_mj/studies/robustness/spec.py. Run it with
#     rps3 sweep study.toml --out sweep_out/
# and again with the same command to resume after an interruption.

[study]
name = "example"
scenario = "nominal"          # nominal, step, sine, uncertain, uncertain+step, uncertain+sine
controllers = ["smc", "fl"]   # each draw runs with each (paired); also fli, pid, sta, smc_i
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


#: Bytes a run's row takes on disk (measured on the example spec's rows: 1.5 kB of chunk JSON
#: and 0.56 kB of summary.csv; more grid keys make it longer) and in memory when summary.csv
#: and the report are written (the rows as dicts: 3.4 kB, 4.3 kB at the peak of reading
#: them, by tracemalloc; the CSV text and the figures' columns come on top), rounded up.
ROW_DISK_BYTES = 3_000
ROW_MEMORY_BYTES = 8_000


@dataclass(frozen=True)
class SweepPlan:
    """What a study will use, worked out before anything runs (:func:`plan_sweep`).

    Attributes:
        workers: local worker processes (or LocalCluster workers) that will run chunks.
        chunk: runs per chunk; chunks: their number.
        samples: the most samples of one run (duration / control period + 1).
        chunk_memory: bytes one chunk may need at its peak (an upper bound:
            :func:`rps3_mj.cli.simulate.memory_needed` of a chunk's runs, every field).
        rows_memory: bytes the rows of the whole study take when summary.csv is written.
        disk: bytes the chunk files and summary.csv take (figures and report: < 1 MB).
        notice: one line for stderr when the worker count was capped ('' otherwise).
    """

    workers: int
    chunk: int
    chunks: int
    samples: int
    chunk_memory: float
    rows_memory: float
    disk: float
    notice: str = ""


def usable_cores() -> int:
    """CPU cores this process may run on (its affinity mask, else the CPU count)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _free_disk(folder: Path) -> float:
    """Free bytes on the file system ``folder`` would be created on."""
    p = folder.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    try:
        return float(shutil.disk_usage(p).free)
    except OSError:
        return math.inf


def plan_sweep(
    spec: StudySpec,
    out: Path,
    *,
    workers: int | None,
    scheduler: str | None,
    cluster: ClusterInfo | None = None,
    max_memory_gb: float | None = None,
    oversubscribe: bool = False,
) -> SweepPlan:
    """Check that ``spec`` can be served before anything runs: the worker count the machine
    can serve, the memory of one chunk and of the rows, the disk of the chunk files.

    Local processes and a LocalCluster run at most one worker per usable core (more only
    with ``oversubscribe``) and as many as the memory limit (``max_memory_gb``, default 3/4
    of the available memory) holds chunks; a remote cluster's chunk must fit its smallest
    worker's memory limit.

    Raises:
        ValueError: a chunk or the rows need more memory than the limit, or the disk has too
            little room; the message gives the numbers and what to change.
    """
    from rps3_mj.studies.robustness.execute import planned_chunk

    local = scheduler is None or scheduler == "local"
    cores = usable_cores()
    asked = workers if workers is not None else cores
    if not local:
        asked = workers if workers is not None else max(1, cluster.threads if cluster else 1)
    n = asked
    why = []
    if local and n > cores and not oversubscribe:
        n = cores
        why.append(f"{cores} usable CPU core(s)")
    limit = memory_limit(max_memory_gb)
    worst = max(spec.points, key=lambda p: p.duration / p.scenario.control_dt)
    samples = math.floor(worst.duration / worst.scenario.control_dt + 0.5) + 1
    memory_fix = "(--max-memory GB to change the limit)"
    while True:
        chunk = planned_chunk(spec, out, n)
        # an upper bound: memory_needed counts every field of every sample (a chunk records
        # e and F, plus the noise table with sensor noise); 6 runs of 100 s peaked at 46 MB
        # (109 MB with pose noise; tracemalloc) against its 243 MB
        need = memory_needed(worst.duration, worst.scenario.control_dt, chunk)
        if not local or n == 1 or need * n <= limit:
            break
        n = max(1, min(n - 1, int(limit // need)))
        if not why or "memory" not in why[-1]:
            why.append(f"memory for {format_bytes(need)} per worker within {format_bytes(limit)}")
    shorten = "shorten study.duration" + (" or set a smaller study.chunk" if chunk > 1 else "")
    if need > limit and local:
        raise ValueError(
            f"a chunk of {chunk} run(s) of {samples:,} samples (study.duration "
            f"{worst.duration:g} s) needs about {format_bytes(need)} of memory; the limit is "
            f"{format_bytes(limit)} {memory_fix}; {shorten}"
        )
    if not local and cluster is not None:
        limits = [m for m in cluster.memory_limits if m > 0]
        if limits and need > min(limits):
            raise ValueError(
                f"a chunk of {chunk} run(s) of {samples:,} samples needs about "
                f"{format_bytes(need)} of memory; the smallest Dask worker at {scheduler} has "
                f"{format_bytes(min(limits))}; {shorten}"
            )
    rows_memory = float(spec.n_runs) * ROW_MEMORY_BYTES
    if rows_memory > limit:
        raise ValueError(
            f"{spec.n_runs:,} runs: their rows need about {format_bytes(rows_memory)} of "
            f"memory when summary.csv is written; the limit is {format_bytes(limit)} "
            f"{memory_fix}; use fewer samples or grid points"
        )
    disk = float(spec.n_runs) * ROW_DISK_BYTES
    free = _free_disk(out)
    if disk > free:
        raise ValueError(
            f"{spec.n_runs:,} runs need about {format_bytes(disk)} of disk in --out {out}; "
            f"{format_bytes(free)} are free there"
        )
    notice = ""
    if n != asked:
        flag = "; --oversubscribe allows more processes than cores" if cores < asked else ""
        notice = f"rps3 sweep: --workers {asked} capped to {n}: {' and '.join(why)}{flag}"
    return SweepPlan(
        workers=n,
        chunk=chunk,
        chunks=-(-spec.n_runs // chunk),
        samples=samples,
        chunk_memory=need,
        rows_memory=rows_memory,
        disk=disk,
        notice=notice,
    )


def run_sweep(
    args: argparse.Namespace, *, stdout: TextIO | None = None, stderr: TextIO | None = None
) -> int:
    """Do ``rps3 sweep``; returns the exit code. Every check (the spec, the output folder,
    the scheduler, memory, disk, the worker count) is made before the output folder is
    created or anything runs."""
    out = sys.stdout if stdout is None else stdout
    err = sys.stderr if stderr is None else stderr
    if args.example:
        out.write(EXAMPLE_SPEC)
        return 0
    if args.spec is None or args.out is None:
        raise ValueError("give a spec file and --out DIR (or --example for a spec to start from)")
    from rps3_mj.outputs.sweep_report import write_outputs
    from rps3_mj.studies.robustness.execute import (
        probe_scheduler,
        require_distributed,
        run_study,
    )
    from rps3_mj.studies.robustness.spec import load_spec

    out_dir = Path(args.out)
    if out_dir.exists() and not out_dir.is_dir():
        raise NotADirectoryError(f"--out {out_dir} exists and is not a folder")
    spec = load_spec(args.spec)
    cluster = None
    if args.scheduler == "local":
        require_distributed()
    elif args.scheduler is not None:
        cluster = probe_scheduler(args.scheduler)
    plan = plan_sweep(
        spec,
        out_dir,
        workers=args.workers,
        scheduler=args.scheduler,
        cluster=cluster,
        max_memory_gb=getattr(args, "max_memory", None),
        oversubscribe=bool(getattr(args, "oversubscribe", False)),
    )
    if plan.notice:
        err.write(plan.notice + "\n")
    show = err.isatty() if args.progress is None else bool(args.progress)
    bar = SweepProgress(err, enabled=show)
    t0 = time.perf_counter()
    try:
        store, outcome = run_study(
            spec, out_dir, workers=plan.workers, scheduler=args.scheduler, progress=bar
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
    wall = store.add_wall_time(elapsed, outcome.ran_runs)
    report = store.root / "report.md"
    if wall is not None or not report.exists():  # else: a resume that ran nothing, no record
        report = write_outputs(store, figures=args.figures, elapsed_s=wall)
    rows = store.rows()
    counts = {s: sum(r["status"] == s for r in rows) for s in ("ok", "diverged", "infeasible")}
    out.write(
        f"study '{spec.name}': {outcome.total_runs} runs ({outcome.skipped_runs} already "
        f"done, {outcome.ran_runs} run now in {elapsed:.1f} s); ok {counts['ok']}, "
        f"diverged {counts['diverged']}, infeasible {counts['infeasible']}\n"
    )
    if rows and counts["infeasible"] == len(rows):
        out.write(f"  every run was infeasible; run 0: {rows[0]['reason']}\n")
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


def add_sweep(subparsers: argparse._SubParsersAction) -> None:
    """Register ``rps3 sweep``."""
    p = subparsers.add_parser(
        "sweep",
        help="Monte-Carlo study / parameter sweep from a TOML spec (resumable)",
        description="Run a robustness study: random draws of parameters, model mismatch, "
        "disturbances, initial off-track and sensor noise, and/or a grid over "
        "any of them, with the controllers it names (SMC and FL by default; also fli, pid, "
        "sta, smc_i), in chunks on local processes or Dask. "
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
        type=whole_number,
        default=None,
        help="worker processes (default: the usable CPU cores; with --scheduler local the "
        "LocalCluster's size; with a scheduler address the cluster's threads). Locally at "
        "most one per core and as many as the memory limit holds chunks (a one-line notice "
        "says so). A new study without study.chunk is cut into 2 chunks "
        "per worker (fewer, larger batches are faster), kept on resume",
    )
    p.add_argument(
        "--oversubscribe",
        action="store_true",
        help="allow more local worker processes than CPU cores (the memory limit still holds)",
    )
    add_max_memory_argument(
        p,
        help="memory the study may use (checked before anything runs: a chunk per worker "
        "and the rows; default: 3/4 of the memory available)",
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
    add_progress_argument(p)
    p.set_defaults(func=run_sweep)
