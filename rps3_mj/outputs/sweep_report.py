"""A finished robustness study's outputs in its folder: figures (``figures/*.png``) and
``report.md`` (the numbers from :mod:`rps3_mj.studies.robustness.summary`)."""

from __future__ import annotations

from pathlib import Path

from rps3_mj.studies.robustness.store import ChunkStore, atomic_write
from rps3_mj.studies.robustness.summary import group_stats, report_markdown, varying_columns

__all__ = ["write_outputs"]


def write_outputs(
    store: ChunkStore, *, figures: bool = True, elapsed_s: float | None = None
) -> Path:
    """Write the figures and ``report.md`` of the stored rows; returns the report's path."""
    spec = store.spec
    rows = store.rows()
    names: list[str] = []
    if figures and rows:
        from rps3_mj.outputs.sweep_figures import save_sweep_figures

        ok = [r for r in rows if r["status"] == "ok"]
        names = save_sweep_figures(
            spec, rows, group_stats(spec, rows), varying_columns(ok), store.root / "figures"
        )
    path = store.root / "report.md"
    atomic_write(
        path,
        report_markdown(spec, rows, figures=[f"figures/{n}" for n in names], elapsed_s=elapsed_s),
    )
    return path
