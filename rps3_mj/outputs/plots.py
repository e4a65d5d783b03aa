"""Figures from :class:`rps3_mj.sim.results.Result` (the only module that imports matplotlib).

Uses the non-interactive Agg backend; every function returns the figure and, given a path,
writes a PNG. Angles are plotted in degrees (errors in mrad), Zc in mm where it is an error.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from rps3_mj.files import atomic_path
from rps3_mj.sim.results import Result

__all__ = ["error_figure", "force_figure", "save_figures", "sliding_figure", "tracking_figure"]

_X_LABELS = (r"$\varphi$ (deg)", r"$\theta$ (deg)", r"$Z_c$ (m)")
_E_LABELS = (r"$\varphi_e$ (mrad)", r"$\theta_e$ (mrad)", r"$Z_{ce}$ (mm)")
_X_SCALE = (180.0 / np.pi, 180.0 / np.pi, 1.0)
_E_SCALE = (1e3, 1e3, 1e3)


def _finish(fig: Figure, path: str | os.PathLike[str] | None) -> Figure:
    """Lay out ``fig`` and, given a path, write it (under a temporary name in the same folder,
    renamed when complete: an interrupted write leaves no partial PNG under ``path``)."""
    fig.tight_layout()
    if path is not None:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=110, format=Path(path).suffix.lstrip(".") or "png")
    return fig


def _title(results: Sequence[Result], what: str) -> str:
    r = results[0].metadata
    return f"{what}: scenario '{r.get('scenario', '?')}', {r.get('plant', '?')} plant"


def _panels(
    results: Sequence[Result],
    title: str,
    ylabels: Sequence[str],
    value: Callable[[Result, int], np.ndarray],
    *,
    decorate: Callable[[Axes, int], None] | None = None,
    height: float = 7.5,
) -> tuple[Figure, np.ndarray]:
    """Three stacked panels (one per axis or leg k), one line per result."""
    fig, axes = plt.subplots(3, 1, figsize=(8, height), sharex=True)
    for k, ax in enumerate(axes):
        if decorate is not None:
            decorate(ax, k)
        for r in results:
            ax.plot(r.t, value(r, k), lw=1.1, label=r.label)
        ax.set_ylabel(ylabels[k])
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title(_title(results, title))
    axes[-1].set_xlabel("t (s)")
    return fig, axes


def tracking_figure(
    results: Sequence[Result], path: str | os.PathLike[str] | None = None
) -> Figure:
    """x and x_ref against time, one panel per coordinate (paper's Figs. 4-6)."""
    ref = results[0]

    def reference(ax: Axes, k: int) -> None:
        ax.plot(ref.t, ref.x_ref[:, k] * _X_SCALE[k], "k--", lw=1.2, label="reference")

    fig, _ = _panels(
        results, "Tracking", _X_LABELS, lambda r, k: r.x[:, k] * _X_SCALE[k], decorate=reference
    )
    return _finish(fig, path)


def error_figure(
    results: Sequence[Result], path: str | os.PathLike[str] | None = None, *, zoom: bool = True
) -> Figure:
    """Tracking errors (paper's Figs. 10-18); with ``zoom`` the y range shows the part after
    the first 20 % of the run (the initial off-track is clipped)."""
    fig, axes = _panels(
        results,
        "Tracking error" + (" (zoomed)" if zoom else ""),
        _E_LABELS,
        lambda r, k: r.e[:, k] * _E_SCALE[k],
    )
    if zoom:
        for k, ax in enumerate(axes):
            late = [np.abs(r.e[r.t >= 0.2 * r.t[-1], k]).max() * _E_SCALE[k] for r in results]
            if late and max(late) > 0:
                ax.set_ylim(-1.3 * max(late), 1.3 * max(late))
    return _finish(fig, path)


def force_figure(results: Sequence[Result], path: str | os.PathLike[str] | None = None) -> Figure:
    """Actuator forces F_i of each leg (paper's Figs. 7-9)."""
    fig, _ = _panels(
        results, "Actuator forces", [f"$F_{k}$ (N)" for k in (1, 2, 3)], lambda r, k: r.F[:, k]
    )
    return _finish(fig, path)


def sliding_figure(
    results: Sequence[Result], path: str | os.PathLike[str] | None = None
) -> Figure | None:
    """SMC sliding variables s with the boundary layer shaded (None without SMC results)."""
    smc = [r for r in results if np.any(np.isfinite(r.s))]
    if not smc:
        return None

    def layer(ax: Axes, k: int) -> None:
        width = smc[0].metadata.get("controller_config", {}).get("boundary")
        if width:
            ax.axhspan(-width[k], width[k], color="0.85", zorder=0)

    fig, _ = _panels(
        smc,
        "Sliding variables (grey: boundary layer)",
        [f"$s_{k}$ ({u})" for k, u in zip((1, 2, 3), ("rad/s", "rad/s", "m/s"), strict=True)],
        lambda r, k: r.s[:, k],
        decorate=layer,
        height=6.0,
    )
    return _finish(fig, path)


def save_figures(
    results: Sequence[Result],
    out_dir: str | os.PathLike[str],
    prefix: str,
    *,
    on_done: Callable[[Path], None] | None = None,
) -> list[Path]:
    """Write ``<prefix>_tracking.png``, ``_error.png``, ``_force.png`` (and ``_sliding.png``
    if an SMC result is given) into ``out_dir``; returns the paths. ``on_done(path)`` is
    called as each file is complete."""
    out = Path(out_dir)
    paths = []
    for name, fn in (
        ("tracking", tracking_figure),
        ("error", error_figure),
        ("force", force_figure),
        ("sliding", sliding_figure),
    ):
        p = out / f"{prefix}_{name}.png"
        fig = fn(results, p)
        if fig is not None:
            plt.close(fig)
            paths.append(p)
            if on_done is not None:
                on_done(p)
    return paths
