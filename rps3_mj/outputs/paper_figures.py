"""The paper's figures (Figs. 4-18 and the extras behind claims (f), (g)) from a reproduction.

Each function draws one PNG from :class:`rps3_mj.studies.paper.Reproduction` results (SMC solid
blue, FL dash-dot red; right-hand panels zoom on the reaching phase) and returns its path;
:func:`write_figures` writes every figure of one plant. The generic per-run figures of
``rps3 simulate`` are :mod:`rps3_mj.outputs.plots`; these are the paper's layouts and keep the
paper's file names (:data:`FIGURE_NAMES`, :data:`EXTRA_NAMES`).

Units on the plots: tracking in deg (angles) and m (Zc), errors in mrad and mm, forces in N.
Files are written under a temporary name in the same folder and then renamed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from rps3_mj.control.controllers import Switching
from rps3_mj.files import atomic_path
from rps3_mj.sim.plants import Plant, Sensor
from rps3_mj.sim.results import Result
from rps3_mj.studies import paper as rp

__all__ = [
    "EXTRA_NAMES",
    "FIGURE_NAMES",
    "ZOOM",
    "breakdown_figure",
    "encoder_bias_figure",
    "paper_error_figure",
    "paper_force_figure",
    "paper_tracking_figure",
    "switching_figure",
    "write_figures",
]

#: the axes' spelling in the figures' file names (``fig06_z_tracking.png``; the names are
#: committed, see docs/paper_reproduction.md)
AXIS_FILE = ("phi", "theta", "z")
AXIS_TEX = (r"\varphi", r"\theta", "Z_c")
AXIS_WORD = ("angle $\\varphi$", "angle $\\theta$", "$Z_c$")
#: error scaling to mrad (angles) and mm (Zc)
E_SCALE, E_UNIT = 1e3, ("mrad", "mrad", "mm")
#: tracking plots: angles in deg, Zc in m
X_SCALE, X_UNIT = (180.0 / math.pi, 180.0 / math.pi, 1.0), ("deg", "deg", "m")
STYLE: dict[str, dict[str, Any]] = {
    "smc": {"color": "tab:blue", "lw": 1.4, "label": "SMC"},
    "fl": {"color": "tab:red", "lw": 1.4, "ls": "-.", "label": "FL"},
}
ERROR_FIGS = (
    ("step", 10, "step", "under the 100 N step disturbance"),
    ("sine", 13, "sine", "under the 1 Hz, 100 N sinusoidal disturbance"),
    ("uncertain", 16, "uncertain", "with Table 1's parameter uncertainties"),
)

#: the paper's file names, in order
FIGURE_NAMES = tuple(
    [f"fig{4 + k:02d}_{AXIS_FILE[k]}_tracking.png" for k in range(3)]
    + [f"fig{7 + k:02d}_force_leg{k + 1}.png" for k in range(3)]
    + [
        f"fig{first + k:02d}_{AXIS_FILE[k]}_error_{suffix}.png"
        for _, first, suffix, _ in ERROR_FIGS
        for k in range(3)
    ]
)
#: File names of the figures beyond the paper's (switching force, uncertainty breakdown, encoder bias).
EXTRA_NAMES = (
    "extra_switching_force.png",
    "extra_uncertainty_breakdown.png",
    "extra_encoder_bias.png",
)


# --------------------------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------------------------
def _pair(
    results: Mapping[rp.Case, Result], plant: Plant, label: str, sensor: Sensor = Sensor.POSE
) -> dict[str, Result]:
    return {
        c: results[rp.Case(label, c, plant, sensor)]
        for c in ("smc", "fl")
        if rp.Case(label, c, plant, sensor) in results
    }


def _save(fig: plt.Figure, path: Path) -> Path:
    """Write the PNG atomically (:func:`rps3_mj.files.atomic_path`) and close the figure."""
    fig.tight_layout()
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=100, format="png")
    finally:
        plt.close(fig)
    return path


def _title(plant: Plant, text: str) -> str:
    return f"{text} ({plant.value} plant)"


def _two_panels() -> tuple[plt.Figure, plt.Axes, plt.Axes]:
    """A wide panel for the whole run and a narrow one for the reaching phase."""
    fig, (main, zoom) = plt.subplots(
        1, 2, figsize=(10, 3.8), gridspec_kw={"width_ratios": [2.3, 1]}
    )
    for ax in (main, zoom):
        ax.grid(alpha=0.3)
        ax.set_xlabel("t (s)")
    return fig, main, zoom


ZOOM = 0.8  # s: the reaching phase shown in the right-hand panels


def _both(ax: plt.Axes, zoom: plt.Axes, t: np.ndarray, y: np.ndarray, style: Any) -> None:
    """``y(t)`` over the whole run (``ax``) and over the reaching phase (``zoom``)."""
    ax.plot(t, y, **style)
    zoom.plot(t[t <= ZOOM], y[t <= ZOOM], **style)


def _finish_pair(
    fig: plt.Figure, ax: plt.Axes, zoom: plt.Axes, path: Path, ylabel: str, title: str, **kw: Any
) -> Path:
    """Label both panels, title them, put the legend (``kw``: ``fontsize`` of the title,
    ``loc`` of the legend) and save."""
    for a in (ax, zoom):
        a.set_ylabel(ylabel)
    ax.set_title(title, fontsize=kw.get("fontsize", 10))
    zoom.set_title(f"reaching phase (first {ZOOM} s)", fontsize=9)
    ax.legend(fontsize=8, loc=kw.get("loc", "upper right"))
    return _save(fig, path)


def paper_tracking_figure(pair: Mapping[str, Result], k: int, plant: Plant, path: Path) -> Path:
    """Figs. 4-6: x_k and its reference, SMC and FL (nominal scenario)."""
    fig, ax, zoom = _two_panels()
    first = next(iter(pair.values()))
    reference = {"color": "k", "ls": "--", "lw": 1.1, "label": "reference"}
    _both(ax, zoom, first.t, first.x_ref[:, k] * X_SCALE[k], reference)
    for c, r in pair.items():
        _both(ax, zoom, r.t, r.x[:, k] * X_SCALE[k], STYLE[c])
    title = _title(plant, f"Fig. {4 + k}: tracking of {AXIS_WORD[k]}, nominal")
    return _finish_pair(fig, ax, zoom, path, f"${AXIS_TEX[k]}$ ({X_UNIT[k]})", title)


def paper_force_figure(pair: Mapping[str, Result], leg: int, plant: Plant, path: Path) -> Path:
    """Figs. 7-9: force of leg ``leg`` (0-based), SMC and FL (nominal scenario)."""
    fig, ax, zoom = _two_panels()
    for c, r in pair.items():
        _both(ax, zoom, r.t, r.F[:, leg], STYLE[c])
    title = _title(plant, f"Fig. {7 + leg}: force of prismatic joint {leg + 1}, nominal")
    return _finish_pair(fig, ax, zoom, path, f"$F_{leg + 1}$ (N)", title)


def paper_error_figure(
    pair: Mapping[str, Result],
    k: int,
    plant: Plant,
    path: Path,
    *,
    number: int,
    what: str,
    onset: float | None,
) -> Path:
    """Figs. 10-18: tracking error of x_k, SMC and FL; the left panel's y range is zoomed on
    the response after the initial transient, the right panel shows the transient."""
    fig, ax, zoom = _two_panels()
    late = []
    for c, r in pair.items():
        _both(ax, zoom, r.t, r.e[:, k] * E_SCALE, STYLE[c])
        sel = r.t >= min(1.0, 0.4 * r.t[-1])
        if np.any(sel):
            late.append(np.max(np.abs(r.e[sel, k])) * E_SCALE)
    if late and max(late) > 0:
        lim = 1.25 * max(late)
        ax.set_ylim(-lim, lim)
    if onset is not None and onset < pair[next(iter(pair))].t[-1]:
        ax.axvline(onset, color="0.5", lw=0.8, ls=":", label="disturbance on")
    title = _title(plant, f"Fig. {number}: error of {AXIS_WORD[k]} {what}")
    ylabel = f"${AXIS_TEX[k]}$ error ({E_UNIT[k]})"
    return _finish_pair(fig, ax, zoom, path, ylabel, title, fontsize=9, loc="lower right")


def switching_figure(results: Mapping[rp.Case, Result], plant: Plant, path: Path) -> Path:
    """Claim (g): force of leg 1 and the phi error of the SMC with sign / saturation /
    sigmoid (nominal), over a 0.1 s window of the steady phase."""
    fig, axes = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    styles = (
        (Switching.SIGN, "tab:orange", "-"),
        (None, "tab:blue", "-"),
        (Switching.SIGMOID, "tab:green", "--"),
    )
    for sw, color, ls in styles:
        r = results.get(rp.Case("nominal", "smc", plant, switching=sw))
        if r is None:
            continue
        t_end = r.t[-1]
        sel = r.t >= t_end - 0.1
        name = "saturation" if sw is None else sw.value
        axes[0].plot(r.t[sel], r.F[sel, 0], color=color, ls=ls, lw=1.0, label=f"SMC, {name}")
        axes[1].plot(r.t[sel], r.e[sel, 0] * E_SCALE, color=color, ls=ls, lw=1.0)
    fl = results.get(rp.Case("nominal", "fl", plant))
    if fl is not None:
        sel = fl.t >= fl.t[-1] - 0.1
        axes[0].plot(fl.t[sel], fl.F[sel, 0], color="tab:red", ls="-.", lw=1.0, label="FL")
        axes[1].plot(fl.t[sel], fl.e[sel, 0] * E_SCALE, color="tab:red", ls="-.", lw=1.0)
    axes[0].set_ylabel("$F_1$ (N)")
    axes[1].set_ylabel(r"$\varphi$ error (mrad)")
    axes[1].set_xlabel("t (s)")
    axes[0].set_title(_title(plant, "Claim (g): SMC switching function, nominal, last 0.1 s"))
    axes[0].legend(fontsize=8, loc="upper right")
    for a in axes:
        a.grid(alpha=0.3)
    return _save(fig, path)


def breakdown_figure(metrics: Mapping[rp.Case, rp.CaseMetrics], plant: Plant, path: Path) -> Path:
    """Claim (f): TRUE steady RMS error per axis, per uncertainty and sensing, SMC vs FL
    (log scale), with the nominal FL error and the reaching band for scale."""
    sensors = (Sensor.POSE, Sensor.ENCODERS) if plant is Plant.MUJOCO else (Sensor.POSE,)
    groups = [
        (lab, s) for s in sensors for lab in ("nominal", "geometric", "inertial", "uncertain")
    ]
    fig, axes = plt.subplots(1, 3, figsize=(11, 4), sharey=False)
    width = 0.38
    xs = np.arange(len(groups))
    for k, ax in enumerate(axes):
        for j, c in enumerate(("smc", "fl")):
            vals = []
            for lab, s in groups:
                m = metrics.get(rp.Case(lab, c, plant, s))
                vals.append(m.rms_steady[k] * E_SCALE if m is not None else np.nan)
            ax.bar(
                xs + (j - 0.5) * width,
                vals,
                width,
                color=STYLE[c]["color"],
                label=STYLE[c]["label"],
            )
        band = rp.scenario("nominal").reach_band[k] * E_SCALE
        ax.axhline(band, color="k", lw=0.8, ls="--", label="reaching band")
        ax.set_yscale("log")
        ax.set_xticks(xs)
        ax.set_xticklabels(
            [f"{lab}\n{s.value}" for lab, s in groups], fontsize=7, rotation=45, ha="right"
        )
        ax.set_ylabel(f"steady RMS ${AXIS_TEX[k]}$ error ({E_UNIT[k]})")
        ax.grid(alpha=0.3, axis="y")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, loc="upper right", ncol=3)
    fig.suptitle(
        _title(plant, "Claim (f): true tracking error by uncertainty and sensing"),
        fontsize=10,
        x=0.35,
    )
    return _save(fig, path)


def encoder_bias_figure(results: Mapping[rp.Case, Result], plant: Plant, path: Path) -> Path | None:
    """Claim (f) with encoders: the SMC's true phi, theta error vs the error it believes
    (FK of the leg lengths with its wrong R, r), geometric-only uncertainty."""
    if plant is not Plant.MUJOCO:
        return None
    case = rp.Case("geometric", "smc", plant, Sensor.ENCODERS)
    r = results.get(case)
    if r is None:
        return None
    t, believed, _ = rp.believed_error(case, r)
    fig, axes = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    for k, ax in enumerate(axes):
        ax.plot(r.t, r.e[:, k] * E_SCALE, color="tab:blue", lw=1.2, label="true error")
        ax.plot(
            t,
            believed[:, k] * E_SCALE,
            color="tab:purple",
            ls="--",
            lw=1.2,
            label="error the SMC believes (its FK)",
        )
        sel = r.t >= min(1.0, 0.4 * r.t[-1])
        lim = 1.3 * max(np.max(np.abs(r.e[sel, k])), 1e-9) * E_SCALE
        ax.set_ylim(-lim, lim)
        ax.set_ylabel(f"${AXIS_TEX[k]}$ error ({E_UNIT[k]})")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    axes[1].set_xlabel("t (s)")
    axes[0].set_title(
        _title(plant, "SMC with leg encoders, geometric-only uncertainty"), fontsize=10
    )
    return _save(fig, path)


def write_figures(rep: rp.Reproduction, plant: Plant, out: Path) -> list[Path]:
    """Every figure of one plant whose runs are in ``rep`` into ``out`` (a figure whose runs
    are all missing is skipped); returns the paths written."""
    out.mkdir(parents=True, exist_ok=True)
    res = rep.results
    paths = []
    nominal = _pair(res, plant, "nominal")
    if nominal:
        for k in range(3):
            paths.append(paper_tracking_figure(nominal, k, plant, out / FIGURE_NAMES[k]))
        for leg in range(3):
            paths.append(paper_force_figure(nominal, leg, plant, out / FIGURE_NAMES[3 + leg]))
    for j, (label, first, _, what) in enumerate(ERROR_FIGS):
        pair = _pair(res, plant, label)
        sc = rp.scenario(label)
        onset = sc.disturbance.onset if sc.disturbance.kind != "none" else None
        for k in range(3) if pair else ():
            path = out / FIGURE_NAMES[6 + 3 * j + k]
            figure = paper_error_figure(
                pair, k, plant, path, number=first + k, what=what, onset=onset
            )
            paths.append(figure)
    if any(c.plant is plant and c.scenario == "nominal" and c.controller == "smc" for c in res):
        paths.append(switching_figure(res, plant, out / EXTRA_NAMES[0]))
    if any(c.plant is plant for c in rep.metrics):
        paths.append(breakdown_figure(rep.metrics, plant, out / EXTRA_NAMES[1]))
    p = encoder_bias_figure(res, plant, out / EXTRA_NAMES[2])
    if p is not None:
        paths.append(p)
    return paths
