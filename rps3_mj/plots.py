"""Figures from :class:`rps3_mj.results.Result` (the only module that imports matplotlib).

Uses the non-interactive Agg backend; every function returns the figure and, given a path,
writes a PNG. Angles are plotted in degrees (errors in mrad), Zc in mm where it is an error.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from rps3_mj.results import Result  # noqa: E402

__all__ = ["tracking_figure", "error_figure", "force_figure", "sliding_figure", "save_figures"]

_X_LABELS = (r"$\varphi$ (deg)", r"$\theta$ (deg)", r"$Z_c$ (m)")
_E_LABELS = (r"$\varphi_e$ (mrad)", r"$\theta_e$ (mrad)", r"$Z_{ce}$ (mm)")
_X_SCALE = (180.0 / np.pi, 180.0 / np.pi, 1.0)
_E_SCALE = (1e3, 1e3, 1e3)


def _finish(fig: Figure, path: str | os.PathLike[str] | None) -> Figure:
    fig.tight_layout()
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
    return fig


def _title(results: Sequence[Result], what: str) -> str:
    r = results[0].metadata
    return f"{what}: scenario '{r.get('scenario', '?')}', {r.get('plant', '?')} plant"


def tracking_figure(results: Sequence[Result], path: str | os.PathLike[str] | None = None
                    ) -> Figure:
    """x and x_ref against time, one panel per coordinate (paper's Figs. 4-6)."""
    fig, axes = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    ref = results[0]
    for k, ax in enumerate(axes):
        ax.plot(ref.t, ref.x_ref[:, k] * _X_SCALE[k], "k--", lw=1.2, label="reference")
        for r in results:
            ax.plot(r.t, r.x[:, k] * _X_SCALE[k], lw=1.2, label=r.label)
        ax.set_ylabel(_X_LABELS[k])
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title(_title(results, "Tracking"))
    axes[-1].set_xlabel("t (s)")
    return _finish(fig, path)


def error_figure(results: Sequence[Result], path: str | os.PathLike[str] | None = None, *,
                 zoom: bool = True) -> Figure:
    """Tracking errors (paper's Figs. 10-18); with ``zoom`` the y range shows the steady part
    (the initial off-track is clipped)."""
    fig, axes = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    for k, ax in enumerate(axes):
        for r in results:
            ax.plot(r.t, r.e[:, k] * _E_SCALE[k], lw=1.0, label=r.label)
        if zoom:
            late = [np.abs(r.e[r.t >= 0.2 * r.t[-1], k]).max() * _E_SCALE[k] for r in results
                    if np.any(r.t >= 0.2 * r.t[-1])]
            if late and max(late) > 0:
                lim = 1.3 * max(late)
                ax.set_ylim(-lim, lim)
        ax.set_ylabel(_E_LABELS[k])
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title(_title(results, "Tracking error" + (" (zoomed)" if zoom else "")))
    axes[-1].set_xlabel("t (s)")
    return _finish(fig, path)


def force_figure(results: Sequence[Result], path: str | os.PathLike[str] | None = None
                 ) -> Figure:
    """Actuator forces F_i of each leg (paper's Figs. 7-9)."""
    fig, axes = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
    for k, ax in enumerate(axes):
        for r in results:
            ax.plot(r.t, r.F[:, k], lw=1.0, label=r.label)
        ax.set_ylabel(f"$F_{k + 1}$ (N)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title(_title(results, "Actuator forces"))
    axes[-1].set_xlabel("t (s)")
    return _finish(fig, path)


def sliding_figure(results: Sequence[Result], path: str | os.PathLike[str] | None = None
                   ) -> Figure | None:
    """SMC sliding variables s (None when no result has them)."""
    smc = [r for r in results if np.any(np.isfinite(r.s))]
    if not smc:
        return None
    fig, axes = plt.subplots(3, 1, figsize=(8, 6), sharex=True)
    units = ("rad/s", "rad/s", "m/s")
    for k, ax in enumerate(axes):
        for r in smc:
            ax.plot(r.t, r.s[:, k], lw=1.0, label=r.label)
            width = r.metadata.get("controller_config", {}).get("boundary")
            if width:
                ax.axhspan(-width[k], width[k], color="0.85", zorder=0)
        ax.set_ylabel(f"$s_{k + 1}$ ({units[k]})")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title(_title(smc, "Sliding variables (grey: boundary layer)"))
    axes[-1].set_xlabel("t (s)")
    return _finish(fig, path)


def save_figures(results: Sequence[Result], out_dir: str | os.PathLike[str],
                 prefix: str) -> list[Path]:
    """Write ``<prefix>_tracking.png``, ``_error.png``, ``_force.png`` (and ``_sliding.png``
    if an SMC result is given) into ``out_dir``; returns the paths."""
    out = Path(out_dir)
    paths = []
    for name, fn in (("tracking", tracking_figure), ("error", error_figure),
                     ("force", force_figure), ("sliding", sliding_figure)):
        p = out / f"{prefix}_{name}.png"
        fig = fn(results, p)
        if fig is not None:
            plt.close(fig)
            paths.append(p)
    return paths
