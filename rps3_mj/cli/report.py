"""``rps3 report``: the validation results as one self-contained HTML page.

Reads result folders (:func:`rps3_mj.outputs.report.find_sources`): by default the committed
results in the repository's ``docs/`` when the package runs from a checkout; an installed
wheel does not ship them (~4 MB of figures), so there ``--from DIR ...`` is needed (a checkout's
``docs/``, or fresh output folders of ``validate/*.py`` / ``rps3 sweep``). The page is written
under a temporary name and renamed; an existing ``--out`` is never replaced without
``--overwrite``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rps3_mj.cli.argtypes import add_overwrite_argument
from rps3_mj.cli.session import Session

__all__ = ["add_report", "run_report"]


def run_report(args: argparse.Namespace) -> int:
    """Do ``rps3 report``; returns the exit code (errors raise, see :func:`rps3_mj.cli.main`)."""
    from rps3_mj.outputs import report as page

    session = Session.of(args, "report")
    out = Path(args.out)
    if out.suffix.lower() not in (".html", ".htm"):
        raise ValueError(f"--out {out}: the page is HTML; give a name ending in .html")
    if out.is_dir():
        raise IsADirectoryError(f"--out {out} is a directory; give a file name ending in .html")
    session.outputs.check([out])
    dirs = [Path(d) for d in args.sources] if args.sources else None
    if dirs is None:
        docs = page.checkout_docs()
        if docs is None:
            raise FileNotFoundError(
                "no committed results found (this install is not a repository checkout); "
                "pass --from DIR: a checkout's docs/ or output folders of validate/*.py"
            )
        dirs = [docs]
    session.activity = "reading the results"
    sources = page.find_sources(dirs)
    if not sources.found():
        raise FileNotFoundError(
            f"no rps3 results in {', '.join(str(d) for d in dirs)} (looked for "
            f"model_vs_mujoco/results.json, figures/claims.json, sweep folders with "
            f"summary.csv, leg_mass/leg_mass.json)"
        )
    report = page.build_report(sources)
    session.activity = f"writing {out}"
    path = page.write_report(out, report, overwrite=session.outputs.overwrite)
    session.outputs.record([path])
    fails = sum(c.status == "fail" for c in report.checks)
    sys.stdout.write(
        f"wrote {path} ({len(report.checks)} checks, {fails} failing; from "
        f"{', '.join(sources.found())}"
        + (f"; not found: {', '.join(report.missing)}" if report.missing else "")
        + ")\n"
    )
    return 0


def add_report(subparsers: argparse._SubParsersAction) -> None:
    """Register ``rps3 report``."""
    p = subparsers.add_parser(
        "report",
        help="write the validation results as one self-contained HTML page",
        description="Gather every validation check (analytic model vs MuJoCo, bare-scene "
        "checks, the paper's figures and claim verdicts, the robustness studies, legs "
        "with mass, this run's environment) with its numbers, tolerance, what it was "
        "compared against and how to regenerate it, into one HTML file with every "
        "image inlined (opens offline). Results are read from --from DIR ... (result "
        "folders or their parent, e.g. docs/); without --from, from the repository's "
        "docs/ when run in a checkout (an installed wheel does not ship the results: "
        "pass --from). An existing --out is never replaced without --overwrite.",
    )
    p.add_argument(
        "--out", default="report.html", help="the HTML file to write (default report.html)"
    )
    p.add_argument(
        "--from",
        dest="sources",
        nargs="+",
        metavar="DIR",
        default=None,
        help="result folders to read (default: the checkout's docs/)",
    )
    add_overwrite_argument(p)
    p.set_defaults(func=run_report)
