"""Reproduce the paper's section 4: Figs. 4-18, a metrics table and the claim checks.

    python validate/paper_figures.py --out DIR [--plant mujoco|analytic|both] [--quick]

Runs the matrix of :func:`rps3_mj.studies.paper.standard_cases` (scenarios of
``rps3_mj.studies.scenarios`` plus geometric-only / inertial-only uncertainty, SMC switching
variants, pose and encoder sensing on MuJoCo) and writes, per plant,

* ``fig04_phi_tracking.png`` ... ``fig18_z_error_uncertain.png`` (SMC and FL overlaid), and
  ``extra_*.png`` (switching functions, uncertainty breakdown, encoder FK bias);
* MuJoCo's files directly in ``--out``, the analytic plant's in ``--out/analytic/``;
* ``metrics.csv`` / ``metrics.md`` (every run of every plant), ``claims.md`` /
  ``claims.json`` (claims (a)-(g) with verdicts and numbers) and ``scenarios.json`` (every
  chosen value) in ``--out``.

``--quick`` simulates 2.5 s per run instead of 10 s (the disturbances start at 2 s): for
testing the pipeline (its verdicts equal the full run's; its numbers do not). Prints the claim
verdicts. The work is done by :mod:`rps3_mj.studies.paper` (runs, metrics, claims),
:mod:`rps3_mj.outputs.paper_figures` and :mod:`rps3_mj.outputs.paper_tables`.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from rps3_mj.outputs.paper_figures import EXTRA_NAMES, FIGURE_NAMES, write_figures
from rps3_mj.outputs.paper_tables import write_claims, write_metrics, write_scenarios
from rps3_mj.outputs.progress import ProgressBar
from rps3_mj.sim.plants import Plant
from rps3_mj.studies import paper as rp
from rps3_mj.studies.paper import QUICK_DURATION

__all__ = ["EXTRA_NAMES", "FIGURE_NAMES", "QUICK_DURATION", "build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.add_argument(
        "--plant",
        choices=("mujoco", "analytic", "both"),
        default="mujoco",
        help="plant(s) to simulate (default mujoco)",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help=f"{QUICK_DURATION} s per run instead of 10 s (pipeline test)",
    )
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    return p


def write_all(
    rep: rp.Reproduction, plants: Sequence[Plant], out: Path, duration: float | None
) -> None:
    """Figures per plant (MuJoCo in ``out``, others in ``out/<plant>``) and the tables."""
    for plant in plants:
        write_figures(rep, plant, out if plant is Plant.MUJOCO else out / plant.value)
    write_metrics(list(rep.metrics.values()), out)
    write_claims(rep.claims, out)
    write_scenarios(out, duration)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.workers < 1:
        print("--workers must be >= 1", file=sys.stderr)
        return 2
    plants = [Plant.MUJOCO, Plant.ANALYTIC] if args.plant == "both" else [Plant(args.plant)]
    duration = QUICK_DURATION if args.quick else None
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    bar = ProgressBar(
        "paper runs", enabled=sys.stderr.isatty(), unit="runs", integer=True, close_at_end=True
    )
    rep = rp.reproduce(
        plants,
        duration=duration,
        workers=args.workers,
        progress=lambda done, total, case: bar(done, total),
    )
    bar.close()
    write_all(rep, plants, out, duration)
    total = time.perf_counter() - t0
    print(f"{len(rep.results)} runs in {rep.wall_time:.1f} s, all files in {total:.1f} s -> {out}")
    for c in rep.claims:
        print(f"  ({c.plant:8}) {c.claim:<22} {c.verdict}")
    diverged = [m.case.key for m in rep.metrics.values() if m.status != "ok"]
    if diverged:
        print(f"diverged runs: {', '.join(diverged)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
