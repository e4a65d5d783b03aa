"""Statistics of a study's rows and its ``report.md`` (numbers only; figures are in
:mod:`rps3_mj.outputs.sweep_figures`).

The statistics are those of :mod:`rps3_mj.studies.statistics` (one definition for every
report): success rates with the 95% Wilson score interval, none on a deterministic level (all
its runs identical: "deterministic, n identical runs"); medians and percentiles by
``numpy.quantile``; paired Wilcoxon tests for "SMC below FL"; margins ``band - |steady error|``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from rps3_mj.files import read_csv
from rps3_mj.model.kinematics import X_NAMES
from rps3_mj.studies.robustness.spec import StudySpec, steady_column
from rps3_mj.studies.statistics import (
    Distribution,
    finite,
    identical_rows,
    margins,
    paired_test,
    proportion,
    quantile,
    wilson_interval,
)

__all__ = [
    "GroupStats",
    "group_stats",
    "parse_cell",
    "read_summary",
    "report_markdown",
    "varying_columns",
]


def parse_cell(text: str) -> object:
    """A ``summary.csv`` cell back to its value (the inverse of
    :func:`rps3_mj.studies.robustness.store.format_value`): int, float (``nan``, ``inf``
    included), bool (``true``/``false``) or the string."""
    if text in ("true", "false"):
        return text == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def read_summary(path: str | os.PathLike[str]) -> list[dict]:
    """The rows of a study's ``summary.csv`` with typed values (:func:`parse_cell`), as
    :meth:`rps3_mj.studies.robustness.store.ChunkStore.rows` gives them."""
    table = read_csv(path)
    return [
        {k: parse_cell(v) for k, v in zip(table.header, row, strict=True)} for row in table.rows
    ]


@dataclass(frozen=True)
class GroupStats:
    """Statistics of the runs of one (grid point, controller).

    Attributes:
        point, controller, grid_values: the group.
        n: runs; ok, diverged, infeasible: counts by status.
        success: runs that succeeded (ok, inside the band over the steady window).
        rate, ci: success rate among the feasible runs and its 95% Wilson interval
            (``(rate, rate)`` for a deterministic group: no sampling interval).
        deterministic: every run of the group is identical (no drawn quantity enters it).
        margin: (3,) distribution of ``band - |steady mean error|`` over the ok runs
            (rad, rad, m).
        rms_median, rms_p95: (3,) median and 95th percentile of the steady RMS error of the
            ok runs (rad, rad, m).
        peak_force_median, peak_force_p95: of the ok runs (N).
        chattering_median: median force total variation per second over the steady window
            of the ok runs (N/s; ``chattering_N_per_s``).
        hf_share_median: median share of the steady force power above 20 Hz of the ok runs
            (1; NaN for a summary written before the column existed). Definitions:
            :mod:`rps3_mj.sim.effort`.
    """

    point: int
    controller: str
    grid_values: dict
    n: int
    ok: int
    diverged: int
    infeasible: int
    success: int
    rate: float
    ci: tuple[float, float]
    rms_median: tuple[float, float, float]
    rms_p95: tuple[float, float, float]
    peak_force_median: float
    peak_force_p95: float
    deterministic: bool = False
    margin: tuple[Distribution, ...] = ()
    chattering_median: float = math.nan
    hf_share_median: float = math.nan

    @property
    def success_text(self) -> str:
        """The success rate as a report writes it (:meth:`Proportion.short`)."""
        feasible = self.n - self.infeasible
        return proportion(self.success, feasible, deterministic=self.deterministic).short()


def group_stats(spec: StudySpec, rows: Sequence[dict]) -> list[GroupStats]:
    """One :class:`GroupStats` per grid point and controller, in that order."""
    out = []
    for point in spec.points:
        for c in spec.controllers:
            rs = [r for r in rows if r["point"] == point.index and r["controller"] == c]
            ok = [r for r in rs if r["status"] == "ok"]
            feas = [r for r in rs if r["status"] != "infeasible"]
            succ = sum(1 for r in ok if r["success"])
            rms = [finite(r[steady_column("rms", k)] for r in ok) for k in range(3)]
            pf = finite(r["peak_force_N"] for r in ok)
            tv = finite(r.get("chattering_N_per_s", math.nan) for r in ok)
            hf = finite(r.get("hf_share", math.nan) for r in ok)
            det = identical_rows(rs)
            out.append(
                GroupStats(
                    point=point.index,
                    controller=c,
                    grid_values=dict(point.grid_values),
                    n=len(rs),
                    ok=len(ok),
                    diverged=sum(r["status"] == "diverged" for r in rs),
                    infeasible=len(rs) - len(feas),
                    success=succ,
                    rate=succ / len(feas) if feas else math.nan,
                    ci=(succ / len(feas),) * 2 if det else wilson_interval(succ, len(feas)),
                    rms_median=tuple(quantile(a, 0.5) for a in rms),  # type: ignore[arg-type]
                    rms_p95=tuple(quantile(a, 0.95) for a in rms),  # type: ignore[arg-type]
                    peak_force_median=quantile(pf, 0.5),
                    peak_force_p95=quantile(pf, 0.95),
                    deterministic=det,
                    margin=tuple(
                        margins(point.band[k], (r[steady_column("mean", k)] for r in ok))
                        for k in range(3)
                    ),
                    chattering_median=quantile(tv, 0.5),
                    hf_share_median=quantile(hf, 0.5),
                )
            )
    return out


def varying_columns(
    rows: Sequence[dict],
    prefixes: Sequence[str] = (
        "grid_",
        "mismatch_",
        "plant_",
        "dist_amplitude",
        "dist_frequency",
        "dist_onset",
        "x0_offset_",
    ),
) -> list[str]:
    """Grid/drawn columns that take more than one numeric value across ``rows``, in the
    order of ``prefixes``; a column equal to an earlier one on every row (e.g. the three
    inertia mismatches drawn as one factor) is left out. The controller's absolute values
    (``ctrl_*``) are left out: ``mismatch_*`` says the same relative to the plant."""
    out: list[str] = []
    seen: list[tuple] = []
    if not rows:
        return out
    for prefix in prefixes:
        for c in rows[0]:
            if not c.startswith(prefix) or c in out:
                continue
            vals = tuple(r.get(c) for r in rows)
            if (
                len(set(vals)) > 1
                and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals)
                and vals not in seen
            ):
                out.append(c)
                seen.append(vals)
    return out


def _fmt_axes(v: Sequence[float]) -> str:
    """Per-axis values in mrad / mrad / mm, ``-`` if not finite."""
    return " / ".join("-" if not math.isfinite(x) else f"{x * 1e3:.3g}" for x in v)


def _effort_text(g: GroupStats) -> str:
    """``median TV / median >20 Hz share`` of a group, 3 significant figures, ``-`` if absent."""
    return " / ".join(
        "-" if not math.isfinite(v) else f"{v:.3g}"
        for v in (g.chattering_median, g.hf_share_median)
    )


def _grid_label(g: dict) -> str:
    return ", ".join(f"{k} = {v}" for k, v in g.items()) or "-"


def report_markdown(
    spec: StudySpec,
    rows: Sequence[dict],
    *,
    figures: Sequence[str] = (),
    elapsed_s: float | None = None,
) -> str:
    """The study's ``report.md``: what was run and its findings in numbers."""
    stats = group_stats(spec, rows)
    p0 = spec.points[0]
    band = p0.band
    lines = [
        f"# Study `{spec.name}`",
        "",
        f"{spec.n_runs} runs: {len(spec.points)} grid point(s) x {spec.samples} draw(s) "
        f"x {len(spec.controllers)} controller(s) ({', '.join(spec.controllers)}); "
        f"scenario `{p0.scenario.name}`, {p0.plant_name} plant, {p0.sensor} sensing, "
        f"{p0.duration:g} s per run, seed {spec.seed}."
        + (f" Wall time {elapsed_s:.1f} s." if elapsed_s is not None else ""),
        "",
        (
            f"Success: the run finished, reached the band |e| <= ({band[0] * 1e3:g} mrad, "
            f"{band[1] * 1e3:g} mrad, {band[2] * 1e3:g} mm) and stayed inside it over the "
            f"final {p0.steady_fraction:.0%} of the run, on every axis. Rate among the "
            f"feasible draws, with its 95% Wilson interval (none where every run of the group is "
            f"identical: deterministic). Errors: steady RMS of the TRUE error (phi / theta in "
            f"mrad, Zc in mm), median (numpy.quantile) and 95th percentile of the ok runs. Zc "
            f"margin: band - |mean steady Zc error|, 5th percentile and median (mm; negative: "
            f"outside the band). Force TV: the median over the ok runs of the force total "
            f"variation per second over the steady window (N/s), and the median share of the "
            f"steady force power above 20 Hz (the effort measures of rps3_mj.sim.effort)."
        ),
        "",
        (
            "| grid point | controller | runs | ok | diverged | infeasible | success rate "
            "(95% CI) | median steady RMS | p95 steady RMS | median / p95 peak force (N) | "
            "Zc margin p5 / median (mm) | median force TV (N/s) / >20 Hz share |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for g in stats:
        rate = "-" if math.isnan(g.rate) else g.success_text
        zm = g.margin[2] if g.margin else None
        zm_text = "-" if zm is None or zm.n == 0 else f"{zm.p05 * 1e3:.3g} / {zm.median * 1e3:.3g}"
        lines.append(
            f"| {_grid_label(g.grid_values)} | {g.controller.upper()} | {g.n} | "
            f"{g.ok} | {g.diverged} | {g.infeasible} | {rate} | "
            f"{_fmt_axes(g.rms_median)} | {_fmt_axes(g.rms_p95)} | "
            f"{g.peak_force_median:.0f} / {g.peak_force_p95:.0f} | {zm_text} | "
            f"{_effort_text(g)} |"
        )
    paired = _paired_lines(spec, rows)
    if paired:
        lines += ["", "Paired comparison (same draw, both controllers), per grid point:", ""]
        lines += paired
    div = [r for r in rows if r["status"] == "diverged"]
    if div:
        first = min(div, key=lambda r: r["divergence_time_s"])
        lines += [
            "",
            (
                f"{len(div)} run(s) diverged; earliest at {first['divergence_time_s']:.3f} s "
                f"(run {first['run_id']}: {first['reason']})."
            ),
        ]
    inf = [r for r in rows if r["status"] == "infeasible"]
    if inf:
        lines += [
            "",
            (
                f"{len(inf)} run(s) infeasible (recorded, not simulated); first "
                f"reason: {inf[0]['reason']}"
            ),
        ]
    if figures:
        lines += ["", "## Figures", ""] + [f"![{f}]({f})" for f in figures]
    return "\n".join(lines) + "\n"


def _paired_lines(spec: StudySpec, rows: Sequence[dict]) -> list[str]:
    if set(spec.controllers) != {"smc", "fl"}:
        return []
    out = []
    for point in spec.points:
        by: dict[Any, dict[str, Any]] = {}
        for r in rows:
            if r["point"] == point.index and r["status"] == "ok":
                by.setdefault(r["sample"], {})[r["controller"]] = r
        pairs = [v for v in by.values() if len(v) == 2]
        if not pairs:
            continue
        n = len(pairs)
        det = identical_rows([p["smc"] for p in pairs]) and identical_rows([p["fl"] for p in pairs])
        force = paired_test(
            [p["smc"]["peak_force_N"] for p in pairs],
            [p["fl"]["peak_force_N"] for p in pairs],
            deterministic=det,
        )
        cols = [steady_column("rms", k) for k in range(3)]
        better = sum(all(p["smc"][c] < p["fl"][c] for c in cols) for p in pairs)
        axes = "; ".join(
            f"{a}: "
            + paired_test(
                [p["smc"][c] for p in pairs], [p["fl"][c] for p in pairs], deterministic=det
            ).text("SMC", "FL")
            for a, c in zip(X_NAMES, cols, strict=True)
        )
        out.append(
            f"- {_grid_label(point.grid_values)}: peak force: {force.text('SMC', 'FL')}; "
            f"SMC's steady RMS error below FL's on every axis: "
            f"{proportion(better, n, deterministic=det).text()}; per axis: {axes}."
        )
    return out
