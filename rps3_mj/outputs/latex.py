"""Tables for papers: the claim checks and the robustness studies' summaries as LaTeX
``booktabs`` tables (``\\toprule`` / ``\\midrule`` / ``\\bottomrule``; ``\\usepackage{booktabs}``).

Units as in the Markdown tables: errors phi / theta in mrad, Zc in mm; forces in N. Text is
escaped for LaTeX (``& % $ # _ { } ~ ^ \\``); nothing is written here (callers write the text
with :func:`rps3_mj.files.atomic_path`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from rps3_mj.studies.paper import ClaimCheck
from rps3_mj.studies.robustness.spec import StudySpec
from rps3_mj.studies.robustness.summary import group_stats

__all__ = ["booktabs", "claims_latex", "escape", "study_latex"]

_ESCAPES = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
}


def escape(text: str) -> str:
    """``text`` with LaTeX's special characters escaped."""
    return "".join(_ESCAPES.get(ch, ch) for ch in str(text))


def booktabs(
    header: Sequence[str],
    rows: Sequence[Sequence[str]],
    *,
    caption: str = "",
    label: str = "",
    align: str | None = None,
) -> str:
    """A ``table`` environment with a booktabs ``tabular`` (cells escaped).

    Args:
        header: column names; rows: the cells (one sequence per row, as many as ``header``).
        caption, label: optional ``\\caption`` / ``\\label``.
        align: column spec (default ``l`` for every column).

    Raises:
        ValueError: a row with another number of cells than the header.
    """
    for r in rows:
        if len(r) != len(header):
            raise ValueError(f"row has {len(r)} cells, the header {len(header)}: {list(r)[:3]}")
    spec = align or "l" * len(header)
    lines = [r"\begin{table}[htbp]", r"\centering"]
    if caption:
        lines.append(rf"\caption{{{escape(caption)}}}")
    if label:
        lines.append(rf"\label{{{label}}}")
    lines += [
        rf"\begin{{tabular}}{{{spec}}}",
        r"\toprule",
        " & ".join(escape(h) for h in header) + r" \\",
        r"\midrule",
    ]
    lines += [" & ".join(escape(c) for c in r) + r" \\" for r in rows]
    lines += [r"\bottomrule", r"\end{tabular}", r"\end{table}"]
    return "\n".join(lines) + "\n"


def claims_latex(claims: Sequence[ClaimCheck]) -> str:
    """The claim checks as one booktabs table: claim, source (paper / extension), plant,
    verdict and what a failure is about."""
    rows = [
        (
            c.claim,
            c.source,
            c.plant,
            c.verdict,
            {"gains": "the gains", "method": "the method"}.get(c.failure, "")
            if not c.holds
            else "",
        )
        for c in claims
    ]
    return booktabs(
        ["claim", "source", "plant", "verdict", "a failure is about"],
        rows,
        caption="Claims of Shahidi et al. (2017), section 4, measured (criteria in claims.md)",
        label="tab:claims",
    )


def _axes(v: Sequence[float]) -> str:
    return " / ".join("-" if not math.isfinite(x) else f"{x * 1e3:.3g}" for x in v)


def study_latex(spec: StudySpec, rows: Sequence[dict]) -> str:
    """A robustness study's summary (:func:`~rps3_mj.studies.robustness.summary.group_stats`)
    as a booktabs table: grid point, controller, runs, success rate with its 95% Wilson interval
    (none on a deterministic level), median and 95th percentile steady RMS error."""
    out = []
    for g in group_stats(spec, rows):
        label = ", ".join(f"{k} = {v}" for k, v in g.grid_values.items()) or "-"
        rate = "-" if math.isnan(g.rate) else g.success_text
        out.append(
            (label, g.controller.upper(), str(g.n), rate, _axes(g.rms_median), _axes(g.rms_p95))
        )
    return booktabs(
        [
            "grid point",
            "controller",
            "runs",
            "success (95% CI)",
            "median steady RMS",
            "p95 steady RMS",
        ],
        out,
        caption=f"Study {spec.name}: steady RMS error phi / theta (mrad) / Zc (mm)",
        label=f"tab:{spec.name}",
    )
