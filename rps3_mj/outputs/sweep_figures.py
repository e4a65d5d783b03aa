"""Figures of a robustness study (``rps3 sweep``) from its summary rows.

The outputs layer does not import the studies layer: ``spec`` is any object with the
attributes of :class:`rps3_mj.studies.robustness.spec.StudySpec` used here (``name``,
``controllers``, ``grid``, ``points[i].index / .band / .grid_values``) and the success
statistics come in precomputed (``rps3_mj.studies.robustness.summary.group_stats``).
Non-interactive Agg backend; each function returns the figure and writes a PNG (atomically:
temporary name, then rename) when given a path. Errors are plotted in mrad (phi, theta) and
mm (Zc).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from rps3_mj.files import atomic_path
from rps3_mj.model.kinematics import X_NAMES, X_UNITS

StudySpec = Any  # duck-typed, see the module docstring

__all__ = [
    "error_ecdf_figure",
    "force_figure",
    "save_sweep_figures",
    "scatter_figure",
    "success_figure",
]

_LABELS = (
    r"$\varphi$ steady RMS error (mrad)",
    r"$\theta$ steady RMS error (mrad)",
    r"$Z_c$ steady RMS error (mm)",
)
_COLORS = {"smc": "tab:blue", "fl": "tab:red"}


def _legend(ax: Any, **kw: Any) -> None:
    """A legend when the axes have labelled artists (none when no run was ok, which
    matplotlib would otherwise warn about)."""
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**kw)


def _save(fig: Figure, path: str | os.PathLike[str] | None) -> Figure:
    fig.tight_layout()
    if path is not None:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=100)
    return fig


def _ok(rows: Sequence[dict], controller: str | None = None, point: int | None = None) -> list:
    """The rows of the runs that ended ok (of one controller, one grid point, when given)."""
    return [
        r
        for r in rows
        if r["status"] == "ok"
        and controller in (None, r["controller"])
        and point in (None, r["point"])
    ]


def _vals(rows: Sequence[dict], col: str) -> np.ndarray:
    a = np.array([float(r[col]) for r in rows], dtype=float)
    return a[np.isfinite(a)]


def _point_label(spec: StudySpec, p: int) -> str:
    g = spec.points[p].grid_values
    return ", ".join(f"{k.split('.')[-1]}={v}" for k, v in g.items())


def error_ecdf_figure(
    spec: StudySpec, rows: Sequence[dict], path: str | os.PathLike[str] | None = None
) -> Figure:
    """Empirical CDFs of the steady RMS error per axis, per controller (and grid point), with
    the success band as a dashed line."""
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    styles = ["-", "--", "-.", ":"]
    band = spec.points[0].band
    npts = len(spec.points)
    shown = range(npts) if npts <= 4 else sorted({0, npts // 2, npts - 1})
    for k, (ax, a, u) in enumerate(zip(axes, X_NAMES, X_UNITS, strict=True)):
        for c in spec.controllers:
            for j, p in enumerate(shown):
                v = np.sort(_vals(_ok(rows, c, p), f"rms_steady_{a}_{u}")) * 1e3
                if v.size == 0:
                    continue
                y = np.arange(1, v.size + 1) / v.size
                lab = c.upper() + (f" ({_point_label(spec, p)})" if npts > 1 else "")
                ax.step(
                    np.maximum(v, 1e-9),
                    y,
                    where="post",
                    color=_COLORS.get(c),
                    ls=styles[j % len(styles)],
                    label=lab,
                )
        ax.axvline(band[k] * 1e3, color="k", ls=":", lw=1, label="band")
        ax.set_xscale("log")
        ax.set_xlabel(_LABELS[k])
        ax.set_ylabel("fraction of runs")
        ax.grid(True, which="both", alpha=0.3)
    _legend(axes[0], fontsize=7)
    fig.suptitle(f"{spec.name}: empirical CDF of the steady RMS error (ok runs)")
    return _save(fig, path)


def success_figure(
    spec: StudySpec, stats: Sequence[Any], path: str | os.PathLike[str] | None = None
) -> Figure:
    """Success rate (inside the band over the steady window) with its 95% Wilson interval,
    against the grid value (one numeric grid key) or per grid point.

    ``stats``: per (grid point, controller) objects with ``point``, ``controller``,
    ``grid_values``, ``rate`` and ``ci`` (``summary.GroupStats``)."""
    fig, ax = plt.subplots(figsize=(7, 4))
    keys = [k for k, _ in spec.grid]
    numeric = len(keys) == 1 and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in spec.grid[0][1]
    )
    for j, c in enumerate(spec.controllers):
        gs = [g for g in stats if g.controller == c and not math.isnan(g.rate)]
        if not gs:
            continue
        x = (
            np.array([g.grid_values[keys[0]] for g in gs], dtype=float)
            if numeric
            else np.array([g.point for g in gs], dtype=float) + 0.1 * (j - 0.5)
        )
        y = np.array([g.rate for g in gs])
        lo = np.maximum(y - np.array([g.ci[0] for g in gs]), 0.0)  # rounding at 0 and 1
        hi = np.maximum(np.array([g.ci[1] for g in gs]) - y, 0.0)
        ax.errorbar(
            x, y, yerr=[lo, hi], marker="o", capsize=3, color=_COLORS.get(c), label=c.upper()
        )
    ax.set_ylim(-0.03, 1.03)
    ax.set_ylabel("success rate (95% Wilson CI)")
    if numeric:
        ax.set_xlabel(keys[0])
    else:
        ax.set_xticks(range(len(spec.points)))
        ax.set_xticklabels(
            [_point_label(spec, p.index) or "all" for p in spec.points],
            rotation=30,
            ha="right",
            fontsize=7,
        )
    ax.grid(True, alpha=0.3)
    _legend(ax)
    ax.set_title(f"{spec.name}: runs inside the band over the steady window")
    return _save(fig, path)


def _worst(r: dict, band: Sequence[float]) -> float:
    return max(
        float(r[f"rms_steady_{a}_{u}"]) / b for a, u, b in zip(X_NAMES, X_UNITS, band, strict=True)
    )


def scatter_figure(
    spec: StudySpec,
    rows: Sequence[dict],
    columns: Sequence[str],
    path: str | os.PathLike[str] | None = None,
    *,
    max_panels: int = 9,
) -> Figure | None:
    """Worst-axis steady RMS error over the band against each of ``columns`` (the drawn
    values that vary: what drives the error); None without columns."""
    cols = list(columns)[:max_panels]
    if not cols:
        return None
    band = spec.points[0].band
    n = len(cols)
    ncol = min(3, n)
    nrow = -(-n // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.3 * ncol, 3.2 * nrow), squeeze=False)
    for ax, col in zip(axes.flat, cols, strict=False):  # the grid may have spare axes
        for c in spec.controllers:
            rs = _ok(rows, c)
            ax.scatter(
                [float(r[col]) for r in rs],
                [max(_worst(r, band), 1e-9) for r in rs],
                s=6,
                alpha=0.5,
                color=_COLORS.get(c),
                label=c.upper(),
            )
        ax.axhline(1.0, color="k", ls=":", lw=1)
        ax.set_yscale("log")
        ax.set_xlabel(col)
        ax.set_ylabel("max_k RMS_k / band_k")
        ax.grid(True, alpha=0.3)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    _legend(axes.flat[0], fontsize=7)
    fig.suptitle(f"{spec.name}: steady error (worst axis, in bands) vs drawn values")
    return _save(fig, path)


def force_figure(
    spec: StudySpec, rows: Sequence[dict], path: str | os.PathLike[str] | None = None
) -> Figure:
    """Histograms of the peak and the RMS leg force per controller (ok runs)."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, col, lab in zip(
        axes, ("peak_force_N", "rms_force_N"), ("peak |F_i| (N)", "RMS F (N)"), strict=True
    ):
        allv = _vals(_ok(rows), col)
        bins = np.linspace(allv.min(), allv.max() + 1e-9, 31) if allv.size else 10
        for c in spec.controllers:
            v = _vals(_ok(rows, c), col)
            if v.size:
                ax.hist(v, bins=bins, alpha=0.55, color=_COLORS.get(c), label=c.upper())
        ax.set_xlabel(lab)
        ax.set_ylabel("runs")
        ax.grid(True, alpha=0.3)
        _legend(ax)
    fig.suptitle(f"{spec.name}: actuator force distribution")
    return _save(fig, path)


def save_sweep_figures(
    spec: StudySpec,
    rows: Sequence[dict],
    stats: Sequence[Any],
    scatter_columns: Sequence[str],
    out_dir: str | os.PathLike[str],
) -> list[str]:
    """Write every figure into ``out_dir``; returns their file names."""
    out = Path(out_dir)
    names = []
    jobs = (
        ("error_ecdf.png", lambda p: error_ecdf_figure(spec, rows, p)),
        ("success_rate.png", lambda p: success_figure(spec, stats, p)),
        ("error_vs_parameters.png", lambda p: scatter_figure(spec, rows, scatter_columns, p)),
        ("force_distribution.png", lambda p: force_figure(spec, rows, p)),
    )
    for name, fn in jobs:
        fig = fn(out / name)
        if fig is not None:
            plt.close(fig)
            names.append(name)
    return names
