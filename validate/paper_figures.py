"""Reproduce the paper's section 4: Figs. 4-18, a metrics table and the claim checks.

    python validate/paper_figures.py --out DIR [--plant mujoco|analytic|both] [--quick]

Runs the matrix of :func:`rps3_mj.reproduction.standard_cases` (scenarios of
``rps3_mj.scenarios`` plus geometric-only / inertial-only uncertainty, SMC switching variants,
pose and encoder sensing on MuJoCo) and writes, per plant,

* ``fig04_phi_tracking.png`` ... ``fig18_z_error_uncertain.png`` (SMC and FL overlaid), and
  ``extra_*.png`` (switching functions, uncertainty breakdown, encoder FK bias);
* MuJoCo's files directly in ``--out``, the analytic plant's in ``--out/analytic/``;
* ``metrics.csv`` / ``metrics.md`` (every run of every plant), ``claims.md`` /
  ``claims.json`` (claims (a)-(g) with verdicts and numbers) and ``scenarios.json`` (every
  chosen value) in ``--out``.

``--quick`` simulates 2.5 s per run instead of 10 s (the disturbances start at 2 s): for
testing the pipeline; its verdicts are not the reproduction's. Prints the claim verdicts.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rps3_mj import reproduction as rp  # noqa: E402
from rps3_mj.controllers import Switching  # noqa: E402
from rps3_mj.results import Result  # noqa: E402
from rps3_mj.simulate import Plant, Sensor  # noqa: E402

QUICK_DURATION = 2.5  # s: past the disturbance onset (2 s), short enough for a test

AXIS_FILE = ("phi", "theta", "z")
AXIS_TEX = (r"\varphi", r"\theta", "Z_c")
AXIS_WORD = ("angle $\\varphi$", "angle $\\theta$", "$Z_c$")
#: error scaling to mrad (angles) and mm (Zc)
E_SCALE, E_UNIT = 1e3, ("mrad", "mrad", "mm")
#: tracking plots: angles in deg, Zc in m
X_SCALE, X_UNIT = (180.0 / math.pi, 180.0 / math.pi, 1.0), ("deg", "deg", "m")
STYLE = {"smc": {"color": "tab:blue", "lw": 1.4, "label": "SMC"},
         "fl": {"color": "tab:red", "lw": 1.4, "ls": "-.", "label": "FL"}}
ERROR_FIGS = (("step", 10, "step", "under the 100 N step disturbance"),
              ("sine", 13, "sine", "under the 1 Hz, 100 N sinusoidal disturbance"),
              ("uncertain", 16, "uncertain", "with Table 1's parameter uncertainties"))

#: the paper's file names, in order
FIGURE_NAMES = tuple(
    [f"fig{4 + k:02d}_{AXIS_FILE[k]}_tracking.png" for k in range(3)]
    + [f"fig{7 + k:02d}_force_leg{k + 1}.png" for k in range(3)]
    + [f"fig{first + k:02d}_{AXIS_FILE[k]}_error_{suffix}.png"
       for _, first, suffix, _ in ERROR_FIGS for k in range(3)])
EXTRA_NAMES = ("extra_switching_force.png", "extra_uncertainty_breakdown.png",
               "extra_encoder_bias.png")


# --------------------------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------------------------
def _pair(results: Mapping[rp.Case, Result], plant: Plant, label: str,
          sensor: Sensor = Sensor.POSE) -> dict[str, Result]:
    return {c: results[rp.Case(label, c, plant, sensor)] for c in ("smc", "fl")
            if rp.Case(label, c, plant, sensor) in results}


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _title(plant: Plant, text: str) -> str:
    return f"{text} ({plant.value} plant)"


def _two_panels() -> tuple[plt.Figure, plt.Axes, plt.Axes]:
    """A wide panel for the whole run and a narrow one for the reaching phase."""
    fig, (main, zoom) = plt.subplots(1, 2, figsize=(10, 3.8),
                                     gridspec_kw={"width_ratios": [2.3, 1]})
    for ax in (main, zoom):
        ax.grid(alpha=0.3)
        ax.set_xlabel("t (s)")
    return fig, main, zoom


def _zoom_window(r: Result, seconds: float) -> np.ndarray:
    return r.t <= seconds


ZOOM = 0.8  # s: the reaching phase shown in the right-hand panels


def tracking_figure(pair: Mapping[str, Result], k: int, plant: Plant, path: Path) -> Path:
    """Figs. 4-6: x_k and its reference, SMC and FL (nominal scenario)."""
    fig, ax, zoom = _two_panels()
    first = next(iter(pair.values()))
    for a, sel in ((ax, slice(None)), (zoom, _zoom_window(first, ZOOM))):
        a.plot(first.t[sel], first.x_ref[sel, k] * X_SCALE[k], color="k", ls="--", lw=1.1,
               label="reference")
        for c, r in pair.items():
            a.plot(r.t[sel], r.x[sel, k] * X_SCALE[k], **STYLE[c])
        a.set_ylabel(f"${AXIS_TEX[k]}$ ({X_UNIT[k]})")
    ax.set_title(_title(plant, f"Fig. {4 + k}: tracking of {AXIS_WORD[k]}, nominal"),
                 fontsize=10)
    zoom.set_title(f"reaching phase (first {ZOOM} s)", fontsize=9)
    ax.legend(fontsize=8, loc="upper right")
    return _save(fig, path)


def force_figure(pair: Mapping[str, Result], leg: int, plant: Plant, path: Path) -> Path:
    """Figs. 7-9: force of leg ``leg`` (0-based), SMC and FL (nominal scenario)."""
    fig, ax, zoom = _two_panels()
    for c, r in pair.items():
        ax.plot(r.t, r.F[:, leg], **STYLE[c])
        sel = _zoom_window(r, ZOOM)
        zoom.plot(r.t[sel], r.F[sel, leg], **STYLE[c])
    for a in (ax, zoom):
        a.set_ylabel(f"$F_{leg + 1}$ (N)")
    ax.set_title(_title(plant, f"Fig. {7 + leg}: force of prismatic joint {leg + 1}, "
                               f"nominal"), fontsize=10)
    zoom.set_title(f"reaching phase (first {ZOOM} s)", fontsize=9)
    ax.legend(fontsize=8, loc="upper right")
    return _save(fig, path)


def error_figure(pair: Mapping[str, Result], k: int, plant: Plant, path: Path, *,
                 number: int, what: str, onset: float | None) -> Path:
    """Figs. 10-18: tracking error of x_k, SMC and FL; the left panel's y range is zoomed on
    the response after the initial transient, the right panel shows the transient."""
    fig, ax, zoom = _two_panels()
    late = []
    for c, r in pair.items():
        ax.plot(r.t, r.e[:, k] * E_SCALE, **STYLE[c])
        sel = _zoom_window(r, ZOOM)
        zoom.plot(r.t[sel], r.e[sel, k] * E_SCALE, **STYLE[c])
        sel = r.t >= min(1.0, 0.4 * r.t[-1])
        if np.any(sel):
            late.append(np.max(np.abs(r.e[sel, k])) * E_SCALE)
    if late and max(late) > 0:
        lim = 1.25 * max(late)
        ax.set_ylim(-lim, lim)
    if onset is not None and onset < pair[next(iter(pair))].t[-1]:
        ax.axvline(onset, color="0.5", lw=0.8, ls=":", label="disturbance on")
    for a in (ax, zoom):
        a.set_ylabel(f"${AXIS_TEX[k]}$ error ({E_UNIT[k]})")
    ax.set_title(_title(plant, f"Fig. {number}: error of {AXIS_WORD[k]} {what}"), fontsize=9)
    zoom.set_title(f"reaching phase (first {ZOOM} s)", fontsize=9)
    ax.legend(fontsize=8, loc="lower right")
    return _save(fig, path)


def switching_figure(results: Mapping[rp.Case, Result], plant: Plant, path: Path) -> Path:
    """Claim (g): force of leg 1 and the phi error of the SMC with sign / saturation /
    sigmoid (nominal), over a 0.1 s window of the steady phase."""
    fig, axes = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    styles = ((Switching.SIGN, "tab:orange", "-"), (None, "tab:blue", "-"),
              (Switching.SIGMOID, "tab:green", "--"))
    for sw, color, ls in styles:
        r = results.get(rp.Case("nominal", "smc", plant, switching=sw))
        if r is None:
            continue
        t_end = r.t[-1]
        sel = (r.t >= t_end - 0.1)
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


def breakdown_figure(metrics: Mapping[rp.Case, rp.CaseMetrics], plant: Plant,
                     path: Path) -> Path:
    """Claim (f): TRUE steady RMS error per axis, per uncertainty and sensing, SMC vs FL
    (log scale), with the nominal FL error and the reaching band for scale."""
    sensors = (Sensor.POSE, Sensor.ENCODERS) if plant is Plant.MUJOCO else (Sensor.POSE,)
    groups = [(lab, s) for s in sensors for lab in ("nominal", "geometric", "inertial",
                                                    "uncertain")]
    fig, axes = plt.subplots(1, 3, figsize=(11, 4), sharey=False)
    width = 0.38
    xs = np.arange(len(groups))
    for k, ax in enumerate(axes):
        for j, c in enumerate(("smc", "fl")):
            vals = []
            for lab, s in groups:
                m = metrics.get(rp.Case(lab, c, plant, s))
                vals.append(m.rms_steady[k] * E_SCALE if m is not None else np.nan)
            ax.bar(xs + (j - 0.5) * width, vals, width, color=STYLE[c]["color"],
                   label=STYLE[c]["label"])
        band = rp.scenario("nominal").reach_band[k] * E_SCALE
        ax.axhline(band, color="k", lw=0.8, ls="--", label="reaching band")
        ax.set_yscale("log")
        ax.set_xticks(xs)
        ax.set_xticklabels([f"{lab}\n{s.value}" for lab, s in groups], fontsize=7,
                           rotation=45, ha="right")
        ax.set_ylabel(f"steady RMS ${AXIS_TEX[k]}$ error ({E_UNIT[k]})")
        ax.grid(alpha=0.3, axis="y")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, loc="upper right", ncol=3)
    fig.suptitle(_title(plant, "Claim (f): true tracking error by uncertainty and sensing"),
                 fontsize=10, x=0.35)
    return _save(fig, path)


def encoder_bias_figure(results: Mapping[rp.Case, Result], plant: Plant,
                        path: Path) -> Path | None:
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
        ax.plot(t, believed[:, k] * E_SCALE, color="tab:purple", ls="--", lw=1.2,
                label="error the SMC believes (its FK)")
        sel = r.t >= min(1.0, 0.4 * r.t[-1])
        lim = 1.3 * max(np.max(np.abs(r.e[sel, k])), 1e-9) * E_SCALE
        ax.set_ylim(-lim, lim)
        ax.set_ylabel(f"${AXIS_TEX[k]}$ error ({E_UNIT[k]})")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right")
    axes[1].set_xlabel("t (s)")
    axes[0].set_title(_title(plant, "SMC with leg encoders, geometric-only uncertainty"),
                      fontsize=10)
    return _save(fig, path)


def write_figures(rep: rp.Reproduction, plant: Plant, out: Path) -> list[Path]:
    """Every figure of one plant into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    res = rep.results
    paths = []
    nominal = _pair(res, plant, "nominal")
    for k in range(3):
        paths.append(tracking_figure(nominal, k, plant, out / FIGURE_NAMES[k]))
    for leg in range(3):
        paths.append(force_figure(nominal, leg, plant, out / FIGURE_NAMES[3 + leg]))
    n = 6
    for label, first, _, what in ERROR_FIGS:
        pair = _pair(res, plant, label)
        sc = rp.scenario(label)
        onset = sc.disturbance.onset if sc.disturbance.kind != "none" else None
        for k in range(3):
            paths.append(error_figure(pair, k, plant, out / FIGURE_NAMES[n], number=first + k,
                                      what=what, onset=onset))
            n += 1
    paths.append(switching_figure(res, plant, out / EXTRA_NAMES[0]))
    paths.append(breakdown_figure(rep.metrics, plant, out / EXTRA_NAMES[1]))
    p = encoder_bias_figure(res, plant, out / EXTRA_NAMES[2])
    if p is not None:
        paths.append(p)
    return paths


# --------------------------------------------------------------------------------------------
# tables
# --------------------------------------------------------------------------------------------
def _f(v: float, scale: float = 1.0, digits: int = 3) -> str:
    if not math.isfinite(v):
        return "never" if v > 0 else "nan"
    return f"{v * scale:.{digits}g}"


def _tri(vals: Sequence[float], scale: float = E_SCALE) -> str:
    return " / ".join(_f(v, scale) for v in vals)


def metrics_markdown(rows: Sequence[rp.CaseMetrics]) -> str:
    """One table per plant; errors phi / theta in mrad, Zc in mm."""
    lines = []
    for plant in (Plant.MUJOCO, Plant.ANALYTIC):
        sel = [m for m in rows if m.case.plant is plant]
        if not sel:
            continue
        lines += [f"### {plant.value} plant", "",
                  "Errors are phi / theta (mrad) / Zc (mm), on the true state. Steady window: "
                  "second half of the run; steady-state error: signed mean over the last "
                  "fifth; chattering: total variation of F per second (steady window, mean "
                  "over legs).", "",
                  "| scenario | sensor | controller | RMS error | steady RMS error | steady "
                  "peak error | steady-state error | reaching time (s) | peak F (N) | RMS F "
                  "(N) | chattering (N/s) | status |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for m in sel:
            c = m.case
            lines.append(
                f"| {c.scenario} | {c.sensor.value} | {c.controller_label} | {_tri(m.rms)} | "
                f"{_tri(m.rms_steady)} | {_tri(m.peak_steady)} | {_tri(m.steady_error)} | "
                f"{_tri(m.reaching_time, 1.0)} | {m.peak_force:.0f} | {m.rms_force:.0f} | "
                f"{_f(m.chattering)} | {m.status} |")
        lines.append("")
    return "\n".join(lines)


def write_metrics(rows: Sequence[rp.CaseMetrics], out: Path) -> tuple[Path, Path]:
    csv_path, md_path = out / "metrics.csv", out / "metrics.md"
    dicts = [m.to_dict() for m in rows]
    with open(csv_path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(dicts[0]))
        w.writeheader()
        w.writerows(dicts)
    md_path.write_text("# Metrics\n\n" + metrics_markdown(rows), encoding="utf-8")
    return csv_path, md_path


def _cell(text: str) -> str:
    """Text for a Markdown table cell (pipes escaped)."""
    return text.replace("|", "\\|")


def claims_markdown(claims: Sequence[rp.ClaimCheck]) -> str:
    lines = ["| claim | plant | verdict | measured | paper's claim and criterion |",
             "|---|---|---|---|---|"]
    for c in claims:
        verdict = {True: "**holds**", False: "**does not hold**", None: "not run"}[c.holds]
        lines.append(f"| {_cell(c.claim)} | {c.plant} | {verdict} | {_cell(c.detail)} | "
                     f"{_cell(c.statement)} |")
    return "\n".join(lines) + "\n"


def write_claims(claims: Sequence[rp.ClaimCheck], out: Path) -> tuple[Path, Path]:
    md_path, json_path = out / "claims.md", out / "claims.json"
    md_path.write_text("# Claims\n\n" + claims_markdown(claims), encoding="utf-8")
    json_path.write_text(json.dumps([c.to_dict() for c in claims], indent=1),
                         encoding="utf-8")
    return md_path, json_path


def write_scenarios(out: Path, duration: float | None) -> Path:
    path = out / "scenarios.json"
    data = {lab: rp.scenario(lab).describe() for lab in rp.SCENARIO_LABELS}
    data["_run"] = {"duration_override_s": duration}
    path.write_text(json.dumps(data, indent=1), encoding="utf-8")
    return path


# --------------------------------------------------------------------------------------------
# main
# --------------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.add_argument("--plant", choices=("mujoco", "analytic", "both"), default="mujoco",
                   help="plant(s) to simulate (default mujoco)")
    p.add_argument("--quick", action="store_true",
                   help=f"{QUICK_DURATION} s per run instead of 10 s (pipeline test)")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.workers < 1:
        print("--workers must be >= 1", file=sys.stderr)
        return 2
    plants = [Plant.MUJOCO, Plant.ANALYTIC] if args.plant == "both" else [Plant(args.plant)]
    duration = QUICK_DURATION if args.quick else None
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    def progress(done: int, total: int, case: rp.Case) -> None:
        print(f"[{done:2d}/{total}] {case.key:<40} {time.perf_counter() - t0:6.1f} s",
              file=sys.stderr, flush=True)

    rep = rp.reproduce(plants, duration=duration, workers=args.workers, progress=progress)
    for plant in plants:
        write_figures(rep, plant, out if plant is Plant.MUJOCO else out / plant.value)
    rows = list(rep.metrics.values())
    write_metrics(rows, out)
    write_claims(rep.claims, out)
    write_scenarios(out, duration)
    total = time.perf_counter() - t0
    print(f"{len(rep.results)} runs in {rep.wall_time:.1f} s, all files in {total:.1f} s "
          f"-> {out}")
    for c in rep.claims:
        print(f"  ({c.plant:8}) {c.claim:<22} {c.verdict}")
    diverged = [m.case.key for m in rows if m.status != "ok"]
    if diverged:
        print(f"diverged runs: {', '.join(diverged)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
