"""Statistics of a study's rows and its ``report.md`` (numbers only; figures are in
:mod:`rps3_mj.outputs.sweep_figures`).

Success rates come with the 95% Wilson score interval (exact enough for small n and for
rates near 0 or 1, where the normal approximation fails).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rps3_mj.studies.robustness.spec import AXES, StudySpec

__all__ = [
    "GroupStats",
    "finite",
    "group_stats",
    "report_markdown",
    "varying_columns",
    "wilson_interval",
]

_Z95 = 1.959963984540054  # two-sided 95% normal quantile


def wilson_interval(successes: int, n: int, *, z: float = _Z95) -> tuple[float, float]:
    """The Wilson score interval (low, high) of a binomial proportion; (0, 1) for n = 0."""
    if n <= 0:
        return 0.0, 1.0
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in 0..n, got {successes} of {n}")
    p = successes / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    # the interval always contains p (exact arithmetic); keep it so after rounding
    return max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half))


def finite(values: Iterable[float]) -> np.ndarray:
    a = np.asarray([float(v) for v in values], dtype=float)
    return a[np.isfinite(a)]


@dataclass(frozen=True)
class GroupStats:
    """Statistics of the runs of one (grid point, controller).

    Attributes:
        point, controller, grid_values: the group.
        n: runs; ok, diverged, infeasible: counts by status.
        success: runs that succeeded (ok, inside the band over the steady window).
        rate, ci: success rate among the feasible runs and its 95% Wilson interval.
        rms_median, rms_p95: (3,) median and 95th percentile of the steady RMS error of the
            ok runs (rad, rad, m).
        peak_force_median, peak_force_p95: of the ok runs (N).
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


def _q(a: np.ndarray, q: float) -> float:
    return float(np.quantile(a, q)) if a.size else math.nan


def group_stats(spec: StudySpec, rows: Sequence[dict]) -> list[GroupStats]:
    """One :class:`GroupStats` per grid point and controller, in that order."""
    out = []
    for point in spec.points:
        for c in spec.controllers:
            rs = [r for r in rows if r["point"] == point.index and r["controller"] == c]
            ok = [r for r in rs if r["status"] == "ok"]
            feas = [r for r in rs if r["status"] != "infeasible"]
            succ = sum(1 for r in ok if r["success"])
            units = ("rad", "rad", "m")
            rms = [
                finite(r[f"rms_steady_{a}_{u}"] for r in ok)
                for a, u in zip(AXES, units, strict=True)
            ]
            pf = finite(r["peak_force_N"] for r in ok)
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
                    ci=wilson_interval(succ, len(feas)),
                    rms_median=tuple(_q(a, 0.5) for a in rms),  # type: ignore[arg-type]
                    rms_p95=tuple(_q(a, 0.95) for a in rms),  # type: ignore[arg-type]
                    peak_force_median=_q(pf, 0.5),
                    peak_force_p95=_q(pf, 0.95),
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
    s = []
    for x, scale in zip(v, (1e3, 1e3, 1e3), strict=True):
        s.append("-" if not math.isfinite(x) else f"{x * scale:.3g}")
    return " / ".join(s)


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
            f"feasible draws, with its 95% Wilson interval. Errors: steady RMS of the TRUE "
            f"error (phi / theta in mrad, Zc in mm), median and 95th percentile of the ok "
            f"runs."
        ),
        "",
        (
            "| grid point | controller | runs | ok | diverged | infeasible | success rate "
            "(95% CI) | median steady RMS | p95 steady RMS | median / p95 peak force (N) |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for g in stats:
        rate = "-" if math.isnan(g.rate) else f"{g.rate:.3f} ({g.ci[0]:.3f}-{g.ci[1]:.3f})"
        lines.append(
            f"| {_grid_label(g.grid_values)} | {g.controller.upper()} | {g.n} | "
            f"{g.ok} | {g.diverged} | {g.infeasible} | {rate} | "
            f"{_fmt_axes(g.rms_median)} | {_fmt_axes(g.rms_p95)} | "
            f"{g.peak_force_median:.0f} / {g.peak_force_p95:.0f} |"
        )
    paired = _paired_lines(spec, rows)
    if paired:
        lines += ["", "Paired comparison (same draw, both controllers), per grid point:", ""]
        lines += paired
    div = [r for r in rows if r["status"] == "diverged"]
    if div:
        lines += [
            "",
            (
                f"{len(div)} run(s) diverged; earliest at "
                f"{min(r['divergence_time_s'] for r in div):.3f} s "
                f"(run {min(div, key=lambda r: r['divergence_time_s'])['run_id']}: "
                f"{min(div, key=lambda r: r['divergence_time_s'])['reason']})."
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
        force = sum(p["smc"]["peak_force_N"] < p["fl"]["peak_force_N"] for p in pairs)
        units = ("rad", "rad", "m")
        better = sum(
            all(
                p["smc"][f"rms_steady_{a}_{u}"] < p["fl"][f"rms_steady_{a}_{u}"]
                for a, u in zip(AXES, units, strict=True)
            )
            for p in pairs
        )
        lo_f, hi_f = wilson_interval(force, n)
        lo_b, hi_b = wilson_interval(better, n)
        out.append(
            f"- {_grid_label(point.grid_values)}: SMC's peak force below FL's in "
            f"{force}/{n} draws ({force / n:.3f}, CI {lo_f:.3f}-{hi_f:.3f}); SMC's "
            f"steady RMS error below FL's on every axis in {better}/{n} "
            f"({better / n:.3f}, CI {lo_b:.3f}-{hi_b:.3f})."
        )
    return out
