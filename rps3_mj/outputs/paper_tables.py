"""The paper reproduction's tables: metrics (CSV, Markdown), claims (Markdown, JSON) and the
scenarios' values (JSON), from :class:`rps3_mj.studies.paper.Reproduction`.

Units in the Markdown tables: errors phi / theta in mrad, Zc in mm; times in s; forces in N.
The CSV and JSON files carry SI values (rad, m, s, N) at full precision. Every file is written
through :func:`rps3_mj.files.atomic_path` (temporary name in the same folder, then renamed).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path

from rps3_mj.files import atomic_path
from rps3_mj.sim.plants import Plant
from rps3_mj.studies import paper as rp

__all__ = [
    "METRIC_COLUMNS",
    "claims_markdown",
    "metrics_markdown",
    "write_claims",
    "write_metrics",
    "write_scenarios",
    "write_text",
]

#: errors: rad -> mrad, m -> mm
_E_SCALE = 1e3


def write_text(path: Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (:func:`rps3_mj.files.atomic_path`)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


def _f(v: float, scale: float = 1.0, digits: int = 3) -> str:
    if not math.isfinite(v):
        return "never" if v > 0 else "nan"
    return f"{v * scale:.{digits}g}"


def _tri(vals: Sequence[float], scale: float = _E_SCALE) -> str:
    return " / ".join(_f(v, scale) for v in vals)


#: The metrics table: (header, cell of a :class:`~rps3_mj.studies.paper.CaseMetrics`).
METRIC_COLUMNS: tuple[tuple[str, Callable[[rp.CaseMetrics], str]], ...] = (
    ("scenario", lambda m: m.case.scenario),
    ("sensor", lambda m: m.case.sensor.value),
    ("controller", lambda m: m.case.controller_label),
    ("RMS error", lambda m: _tri(m.rms)),
    ("steady RMS error", lambda m: _tri(m.rms_steady)),
    ("steady peak error", lambda m: _tri(m.peak_steady)),
    ("steady-state error", lambda m: _tri(m.steady_error)),
    ("reaching time (s)", lambda m: _tri(m.reaching_time, 1.0)),
    ("peak F (N)", lambda m: f"{m.peak_force:.0f}"),
    ("RMS F (N)", lambda m: f"{m.rms_force:.0f}"),
    ("chattering (N/s)", lambda m: _f(m.chattering)),
    ("status", lambda m: m.status),
)

_METRICS_NOTE = (
    "Errors are phi / theta (mrad) / Zc (mm), on the true state. Steady window: "
    "second half of the run; steady-state error: signed mean over the last "
    "fifth; chattering: total variation of F per second (steady window, mean "
    "over legs)."
)


def _row(cells: Sequence[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def metrics_markdown(rows: Sequence[rp.CaseMetrics]) -> str:
    """One table per plant (MuJoCo first), one row a run, columns :data:`METRIC_COLUMNS`."""
    lines = []
    for plant in (Plant.MUJOCO, Plant.ANALYTIC):
        sel = [m for m in rows if m.case.plant is plant]
        if not sel:
            continue
        lines += [
            f"### {plant.value} plant",
            "",
            _METRICS_NOTE,
            "",
            _row([h for h, _ in METRIC_COLUMNS]),
            "|" + "---|" * len(METRIC_COLUMNS),
        ]
        lines += [_row([cell(m) for _, cell in METRIC_COLUMNS]) for m in sel]
        lines.append("")
    return "\n".join(lines)


def write_metrics(rows: Sequence[rp.CaseMetrics], out: Path) -> tuple[Path, Path]:
    """``metrics.csv`` (:meth:`CaseMetrics.to_dict` per run) and ``metrics.md`` in ``out``."""
    dicts = [m.to_dict() for m in rows]
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=list(dicts[0]))
    w.writeheader()
    w.writerows(dicts)
    csv_path = out / "metrics.csv"
    with atomic_path(csv_path) as tmp:
        with open(tmp, "w", newline="", encoding="utf-8") as fh:
            fh.write(buf.getvalue())
    md_path = write_text(out / "metrics.md", "# Metrics\n\n" + metrics_markdown(rows))
    return csv_path, md_path


def _cell(text: str) -> str:
    """Text for a Markdown table cell (pipes escaped)."""
    return text.replace("|", "\\|")


def _verdict_cell(c: rp.ClaimCheck) -> str:
    """``**holds**``, ``**does not hold** (the method)``, ``**not reproduced with these
    gains**`` or ``not run``."""
    if c.holds is None:
        return "not run"
    if c.holds is False and c.failure == "method":
        return "**does not hold** (the method, not the gains)"
    return f"**{c.verdict}**"


def claims_markdown(claims: Sequence[rp.ClaimCheck]) -> str:
    """One row a claim: id, source (the paper's statement or an extension), plant, verdict
    (for a failure: whether it is about the method or the gains), what was measured, the
    claim and the criterion."""
    lines = [
        _row(["claim", "source", "plant", "verdict", "measured", "claim and criterion"]),
        "|---|---|---|---|---|---|",
    ]
    lines += [
        _row(
            [
                _cell(c.claim),
                c.source,
                c.plant,
                _verdict_cell(c),
                _cell(c.detail),
                _cell(c.statement),
            ]
        )
        for c in claims
    ]
    return "\n".join(lines) + "\n"


def write_claims(claims: Sequence[rp.ClaimCheck], out: Path) -> tuple[Path, Path, Path]:
    """``claims.md``, ``claims.json`` (``ClaimCheck.to_dict()`` per claim) and ``claims.tex``
    (booktabs, :func:`rps3_mj.outputs.latex.claims_latex`) in ``out``."""
    from rps3_mj.outputs.latex import claims_latex

    md_path = write_text(out / "claims.md", "# Claims\n\n" + claims_markdown(claims))
    json_path = write_text(out / "claims.json", json.dumps([c.to_dict() for c in claims], indent=1))
    tex_path = write_text(out / "claims.tex", claims_latex(claims))
    return md_path, json_path, tex_path


def write_scenarios(out: Path, duration: float | None) -> Path:
    """``scenarios.json``: every value of every scenario label, and the duration override."""
    data = {lab: rp.scenario(lab).to_dict() for lab in rp.SCENARIO_LABELS}
    data["_run"] = {"duration_override_s": duration}
    return write_text(out / "scenarios.json", json.dumps(data, indent=1))
