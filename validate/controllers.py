"""The fair comparison of the six controllers (issue 19, "A fair comparison").

    python validate/controllers.py --out docs/controllers [--draws 200] [--mujoco-draws 12]
        [--budget 30] [--seed 2026] [--overwrite] [--quick]

1. **Tuning, one procedure for every controller.** Each controller has a low-dimensional
   parametrisation (:data:`FAMILIES`): a bandwidth ``omega`` (1/s) that scales its default gains
   the way the defaults' comments define them, plus at most one shape parameter. The same cost
   (:func:`cost`) over the same training runs (the scenarios ``nominal``, ``step``, ``sine``,
   ``uncertain``, full 10 s) is minimised by ``scipy.optimize.minimize`` (bounded Nelder-Mead
   in the logarithms of the parameters, started at the defaults, the same evaluation budget for
   every controller); each candidate is ONE batched ``simulate_batch`` call (4 runs) on the
   analytic plant.
2. **Held-out evaluation.** ``--draws`` Monte-Carlo draws (seeded; the tuning never saw them; the
   SAME draws for every controller): the controller's model anywhere in Table 1's box, a step or
   sine leg-force disturbance of random amplitude, onset, frequency and leg weights, and white
   pose / rate sensor noise (:func:`draws`), on the analytic plant; the first ``--mujoco-draws``
   of them also on the MuJoCo plant (the MuJoCo plant costs ~25x the analytic one per run).
   Each controller with its tuned gains and with its default ("paper") gains.
3. **Report** (``--out``): ``controllers.csv`` (one row per controller and gains, header first)
   with its sidecar ``controllers.json`` (settings, tuning records, per-draw costs, paired
   tests), ``controllers.png`` (Pareto panels) and ``report.md``. Every file is written under a
   temporary name and renamed when complete; existing files of those names are not replaced
   without ``--overwrite`` (exit 2, before any run).

SIGINT / SIGTERM stop it with exit 130 / 143 and one line (no partial file is left).
"""

from __future__ import annotations

import argparse
import csv
import io
import itertools
import math
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from rps3_mj.cli.session import Interrupted, catch_signals
from rps3_mj.files import Outputs, dumps_strict
from rps3_mj.model.kinematics import X_NAMES
from rps3_mj.sim.batch import simulate_batch
from rps3_mj.sim.scenario import CONTROLLER_NAMES, Scenario
from rps3_mj.studies import scenarios
from rps3_mj.studies.statistics import paired_test, proportion
from rps3_mj.studies.tuning import (
    DIVERGED_COST,
    DRAWS_TEXT,
    FAMILIES,
    HELD_OUT_S,
    SCALE,
    SETTLE_S,
    STEADY_S,
    SUCCESS_BAND,
    TRAINING,
    W_PEAK,
    W_SATURATION,
    W_TV,
    RunMetrics,
    draws,
    run_metrics,
    simulate_runs,
    tune,
)


def evaluate(
    name: str, gains: Any, cases: Sequence[Scenario], dists, noise, *, duration: float, plant: str
) -> RunMetrics:
    """The held-out metrics of controller ``name`` with ``gains`` (one batched call)."""
    batch = simulate_runs(
        name, gains, cases, duration=duration, plant=plant, disturbances=dists, noise=noise
    )
    return run_metrics(batch, scenarios.FORCE_LIMIT)


def step_offsets(tuning: Sequence[dict], *, duration: float) -> list[dict]:
    """The steady offset (mean TRUE error over the last STEADY_S, rad, rad, m) of FL, FLI and
    SMC, default and tuned gains, in the training scenario ``step`` (100 N on every leg from
    2 s, exact model, no noise): ONE batched call, the controllers mixed."""
    step = scenarios.get("step")
    todo = [
        (t["controller"], which, FAMILIES[t["controller"]].gains(tuple(t[key].values())))
        for t in tuning
        if t["controller"] in ("fl", "fli", "smc")
        for which, key in (("default", "default_parameters"), ("tuned", "parameters"))
    ]
    if not todo:
        return []
    m = run_metrics(_simulate_mixed(todo, step, duration=duration), scenarios.FORCE_LIMIT)
    return [
        {"controller": c, "gains": w, "steady_offset": m.steady[i], "ok": bool(m.ok[i])}
        for i, (c, w, _) in enumerate(todo)
    ]


def _simulate_mixed(todo: Sequence[tuple[str, str, Any]], case: Scenario, *, duration: float):
    """One batched call of several controllers (name, label, gains) on one scenario."""
    n = len(todo)
    return simulate_batch(
        [case.controller(c, g) for c, _, g in todo],
        case.reference,
        x0=np.tile(case.x0, (n, 1)),
        duration=duration,
        plant_params=case.plant_params,
        disturbance=case.disturbance,
        force_limit=scenarios.FORCE_LIMIT,
        record=["x", "x_ref", "F"],
    )


def summary_row(label: str, name: str, which: str, plant: str, m: RunMetrics) -> dict:
    """One table row: medians over the draws that finished, success with its interval."""
    ok = m.ok
    success = _success(m)
    prop = proportion(int(success.sum()), int(ok.size))
    row: dict[str, Any] = {
        "label": label,
        "controller": name,
        "gains": which,
        "plant": plant,
        "draws": int(ok.size),
        "finished": int(ok.sum()),
        "success": int(success.sum()),
        "success_rate": prop.rate,
        "success_low": prop.low,
        "success_high": prop.high,
        "cost_median": float(np.median(m.cost)),
    }
    med = lambda a: float(np.nanmedian(a)) if np.any(np.isfinite(a)) else math.nan  # noqa: E731
    for k, a in enumerate(X_NAMES):
        row[f"rms_{a}"] = med(m.rms[:, k] * SCALE[k])
        row[f"peak_{a}"] = med(m.peak[:, k] * SCALE[k])
        row[f"steady_{a}"] = med(np.abs(m.steady[:, k]) * SCALE[k])
    row["peak_force_N"] = med(m.peak_force)
    row["rms_force_N"] = med(m.rms_force)
    row["tv_N_per_s"] = med(m.tv)
    row["saturated_fraction"] = med(m.saturated)
    return row


COLUMNS = (
    ["label", "controller", "gains", "plant", "draws", "finished", "success", "success_rate"]
    + ["success_low", "success_high", "cost_median"]
    + [f"{k}_{a}" for k in ("rms", "peak", "steady") for a in X_NAMES]
    + ["peak_force_N", "rms_force_N", "tv_N_per_s", "saturated_fraction"]
)


def table_csv(rows: Sequence[dict]) -> str:
    """The summary table, header first (errors in mrad / mrad / mm, medians over draws)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for r in rows:
        w.writerow(
            [
                f"{r[c]:.6g}" if isinstance(r[c], float) else ("" if r[c] is None else r[c])
                for c in COLUMNS
            ]
        )
    return buf.getvalue()


# --------------------------------------------------------------------------------------------
# the figure and the report
# --------------------------------------------------------------------------------------------
def figure(rows: Sequence[dict], title: str) -> bytes:
    """Pareto panels, held-out analytic medians: accuracy vs effort, accuracy vs smoothness."""
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.6), constrained_layout=True)
    colors = dict(
        zip(CONTROLLER_NAMES, plt.rcParams["axes.prop_cycle"].by_key()["color"], strict=False)
    )
    for r in rows:
        if r["plant"] != "analytic":
            continue
        acc = math.sqrt(np.mean([r[f"rms_{a}"] ** 2 for a in X_NAMES]))
        kw = dict(
            color=colors[r["controller"]],
            marker="o" if r["gains"] == "tuned" else "s",
            mfc=None if r["gains"] == "tuned" else "none",
            ms=8,
            ls="",
        )
        for a, x in ((ax[0], r["rms_force_N"]), (ax[1], r["tv_N_per_s"])):
            a.plot(x, acc, **kw)
            a.annotate(r["label"], (x, acc), fontsize=7, xytext=(4, 3), textcoords="offset points")
    ax[0].set_xlabel("RMS leg force (N), median over draws")
    ax[1].set_xlabel("force total variation (N/s), median over draws")
    ax[1].set_xscale("log")
    for a in ax:
        a.set_ylabel("RMS error after 1 s, RMS over axes (mrad | mm)")
        a.set_yscale("log")
        a.grid(True, alpha=0.3, which="both")
    ax[0].set_title("accuracy vs effort (filled: tuned, open: default gains)")
    ax[1].set_title("accuracy vs smoothness")
    fig.suptitle(title)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def _f(v: Any, fmt: str = ".3g") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def _gain_text(v: Any) -> str:
    """A gain as text: one number if the three axes agree, else the three."""
    vals = [float(x) for x in (v if isinstance(v, (list, tuple)) else [v])]
    if all(x == vals[0] for x in vals):
        return f"{vals[0]:.4g}"
    return "(" + ", ".join(f"{x:.4g}" for x in vals) + ")"


def report_md(payload: dict) -> str:
    """report.md: settings, tuning, the table, the ranking with its tests, paper vs tuned."""
    st = payload["settings"]
    lines = [
        "# Fair comparison of the six controllers",
        "",
        (
            f"Generated by `python validate/controllers.py {' '.join(st['argv'])}` in "
            f"{payload['wall_time_s']:.0f} s on this 2-core machine (tuning "
            f"{payload['tuning_time_s']:.0f} s, held-out analytic "
            f"{payload['analytic_time_s']:.0f} s, "
            f"MuJoCo subset {payload['mujoco_time_s']:.0f} s; numba caches warm)."
        ),
        "",
        "## Tuning (one procedure)",
        "",
        (
            f"Cost J = RMS error after {SETTLE_S:g} s over runs and axes (mrad, mrad, mm) + "
            f"{W_TV:g} x force total variation (N/s) + {W_SATURATION:g} x fraction of time at the "
            f"{scenarios.FORCE_LIMIT:g} N limit + {W_PEAK:g} x relative excess of peak |F| over "
            f"it (the training plant does not clip, so the excess is measured; the held-out plant "
            f"clips and pays the saturation term); {DIVERGED_COST:g} if a run diverges. Training "
            f"runs: {', '.join(TRAINING)} ({st['train_duration_s']:g} s each, analytic plant, one "
            f"batched call per candidate). Optimiser: scipy.optimize.minimize, bounded "
            f"Nelder-Mead on log parameters from the defaults, budget {st['budget']} evaluations "
            f"per controller."
        ),
        "",
        (
            "| controller | parametrisation | default -> tuned parameters | J default -> tuned | "
            "evaluations (runs) | s |"
        ),
        "|---|---|---|---|---|---|",
    ]
    for t in payload["tuning"]:
        pars = ", ".join(
            f"{k} {t['default_parameters'][k]:.3g} -> {v:.3g}" for k, v in t["parameters"].items()
        )
        lines.append(
            f"| {t['controller']} | {t['rule']} | {pars} | {t['default_cost']:.3g} -> "
            f"{t['cost']:.3g} | {t['evaluations']} ({t['runs']}) | {t['seconds']:.0f} |"
        )
    lines += [
        "",
        "Tuned gains (per axis phi, theta, Zc; PID per leg; SI units of each record):",
        "",
    ]
    for t in payload["tuning"]:
        g = "; ".join(f"{k} {_gain_text(v)}" for k, v in t["gains"].items() if k != "switching")
        lines.append(f"- {t['controller']}: {g}")
    n_eval = sum(t["evaluations"] for t in payload["tuning"])
    lines += [
        "",
        (
            f"Total: {n_eval} cost evaluations, {sum(t['runs'] for t in payload['tuning'])} "
            f"simulated runs, {payload['tuning_time_s']:.0f} s."
        ),
        "",
        "## Held-out evaluation",
        "",
        f"{st['draws']} draws (seed {st['seed']}), {st['held_out_duration_s']:g} s each, "
        "the same for every "
        "controller: " + payload["draws_description"],
        (
            f"Success: the run finishes and its peak |true error| over the last {STEADY_S:g} s is "
            f"within ({', '.join(f'{b * 1e3:g}' for b in SUCCESS_BAND)}) mrad / mrad / mm on every "
            "axis (the scenarios' reaching band); 95% Wilson intervals. Errors on the TRUE state "
            "(not the noisy measurement); medians over the draws."
        ),
        "",
        (
            "| controller | plant | success | J median | RMS e phi/theta/Zc | peak e | "
            "steady offset | peak F (N) | RMS F (N) | TV (N/s) |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in payload["rows"]:
        tri = {k: " / ".join(_f(r[f"{k}_{a}"]) for a in X_NAMES) for k in ("rms", "peak", "steady")}
        succ = (
            f"{r['success']}/{r['draws']} [{_f(r['success_low'], '.2f')}, "
            f"{_f(r['success_high'], '.2f')}]"
        )
        lines.append(
            f"| {r['label']} | {r['plant']} | {succ} | {_f(r['cost_median'])} | {tri['rms']} | "
            f"{tri['peak']} | {tri['steady']} | {_f(r['peak_force_N'], '.0f')} | "
            f"{_f(r['rms_force_N'], '.0f')} | {_f(r['tv_N_per_s'])} |"
        )
    if payload["plant_check"]:
        nm = payload["settings"]["mujoco_draws"]
        lines += [
            "",
            f"MuJoCo vs analytic plant on the same first {nm} draws (tuned gains), per-draw J:",
            "",
        ]
        lines += [
            f"- {c['controller']}: median {c['median_cost_analytic']:.4g} (analytic) vs "
            f"{c['median_cost_mujoco']:.4g} (MuJoCo), largest relative difference "
            f"{c['max_relative_difference']:.2g}"
            for c in payload["plant_check"]
        ]
    if payload["step_offsets"]:
        lines += [
            "",
            (
                "Steady offset in the training scenario `step` (100 N on every leg from 2 s, exact "
                f"model, no noise; mean true error over the last {STEADY_S:g} s, mrad / mrad / mm):"
            ),
            "",
        ]
        lines += [
            f"- {o['controller']} {o['gains']}: "
            + " / ".join(f"{v * k:.3g}" for v, k in zip(o["steady_offset"], SCALE, strict=True))
            for o in payload["step_offsets"]
        ]
    lines += ["", "## Ranking (tuned, analytic, by median held-out cost J)", ""]
    for s in payload["ranking_tests"]:
        lines.append(f"- {s['text']}")
    lines += ["", "## Ranking by accuracy alone (tuned, analytic, median RMS error after 1 s)", ""]
    for s in payload["ranking_accuracy_tests"]:
        lines.append(f"- {s['text']}")
    lines += ["", "## Paper / default gains vs tuned gains", ""]
    for s in payload["gain_tests"]:
        lines.append(f"- {s['text']}")
    lines += ["", "## Claims (c)-(g): the method or the gains?", ""]
    lines += [f"- {c}" for c in payload["claims"]]
    return "\n".join(lines) + "\n"


#: The paper's claims judged here (rps3_mj.studies.paper.STATEMENTS has their full text), each
#: a criterion on the held-out draws of one kind (analytic plant): (claim, draws, statement).
CLAIMS = (
    ("c", "all", "SMC's actuator forces are lower than FL's: median peak |F| SMC < FL"),
    (
        "d",
        "step",
        (
            "under a step FL leaves a steady Zc offset beyond the 1 mm band, SMC does not: median "
            "|steady Zc offset| FL > 1 mm >= SMC"
        ),
    ),
    (
        "e",
        "sine",
        "under a sine SMC tracks more accurately than FL: median RMS error SMC < FL on every axis",
    ),
    (
        "f",
        "all",
        "with parameter errors FL degrades and SMC stays accurate: success SMC >= 0.9 > FL",
    ),
)


def _claim_holds(claim: str, fl: RunMetrics, smc: RunMetrics, mask: np.ndarray) -> bool:
    """Whether claim (c)-(f) of :data:`CLAIMS` holds for this FL and SMC on the masked draws."""
    med = lambda a: np.nanmedian(a[mask], axis=0)  # noqa: E731
    if claim == "c":
        return bool(med(smc.peak_force) < med(fl.peak_force))
    if claim == "d":
        f, s = med(np.abs(fl.steady[:, 2])), med(np.abs(smc.steady[:, 2]))
        return bool(f > SUCCESS_BAND[2] >= s)
    if claim == "e":
        return bool(np.all(med(smc.rms) < med(fl.rms)))
    rate = lambda m: float(np.mean(_success(m)[mask]))  # noqa: E731
    return bool(rate(smc) >= 0.9 > rate(fl))


def _success(m: RunMetrics) -> np.ndarray:
    """(B,) finished and peak |true error| over the last STEADY_S within SUCCESS_BAND."""
    peak = np.where(np.isfinite(m.steady_peak), m.steady_peak, np.inf)
    return m.ok & np.all(peak <= SUCCESS_BAND, axis=1)


def judge_claims(metrics: dict[tuple[str, str], RunMetrics], kinds: np.ndarray) -> list[dict]:
    """Claims (c)-(f) with the paper's gains and with the tuned gains (both FL and SMC), and
    what that makes them about: holds with both -> the METHOD; with the paper's gains only ->
    the GAINS; with the tuned only -> the gains too (the paper's gains hid it); with neither ->
    not reproduced here. (g) (sign vs saturation) is a switching-function claim: every SMC
    here saturates, so it is not judged. ``kinds``: (B,) each draw's disturbance kind."""
    out = []
    for claim, which, statement in CLAIMS:
        mask = np.ones(kinds.shape, bool) if which == "all" else kinds == which
        paper = _claim_holds(claim, metrics[("fl", "default")], metrics[("smc", "default")], mask)
        tuned = _claim_holds(claim, metrics[("fl", "tuned")], metrics[("smc", "tuned")], mask)
        about = {
            (True, True): "method",
            (True, False): "gains",
            (False, True): "gains",
            (False, False): "not reproduced",
        }[(paper, tuned)]
        out.append(
            {
                "claim": claim,
                "draws": which,
                "n": int(mask.sum()),
                "statement": statement,
                "holds_paper_gains": paper,
                "holds_tuned_gains": tuned,
                "about": about,
            }
        )
    return out


def claim_lines(judged: Sequence[dict], by: dict[tuple[str, str], dict]) -> list[str]:
    """report.md lines for :func:`judge_claims` with the numbers behind them."""
    yes = lambda v: "holds" if v else "fails"  # noqa: E731
    lines = [
        f"({j['claim']}) {j['statement']} [{j['draws']} draws, n = {j['n']}]: paper gains "
        f"{yes(j['holds_paper_gains'])}, tuned gains {yes(j['holds_tuned_gains'])} -> "
        + (
            "not reproduced here."
            if j["about"] == "not reproduced"
            else f"about the **{j['about']}**."
        )
        for j in judged
    ]
    lines.append(
        "(g) the sign function chatters, saturation / sigmoid reduce it: about the switching "
        "function (the method); not judged here (every SMC of this study saturates)."
    )
    lines.append(
        "Integral action: steady |Zc offset| (median, all draws) FL paper "
        f"{by[('fl', 'default')]['steady_Zc']:.3g} mm, FL tuned "
        f"{by[('fl', 'tuned')]['steady_Zc']:.3g} mm, FLI default "
        f"{by[('fli', 'default')]['steady_Zc']:.3g} mm, FLI tuned "
        f"{by[('fli', 'tuned')]['steady_Zc']:.3g} mm."
    )
    return lines


# --------------------------------------------------------------------------------------------
# main
# --------------------------------------------------------------------------------------------
OUTPUT_NAMES = ("controllers.csv", "controllers.json", "controllers.png", "report.md")


def run(args: argparse.Namespace, argv: Sequence[str], outputs: Outputs) -> int:
    t_start = time.perf_counter()
    files = [args.out / n for n in OUTPUT_NAMES]
    args.out.mkdir(parents=True, exist_ok=True)
    train_duration = 1.5 if args.quick else scenarios.DURATION
    held = 1.5 if args.quick else HELD_OUT_S
    cases = [scenarios.get(n) for n in TRAINING]
    names = list(args.controllers)

    tuning = []
    t0 = time.perf_counter()
    for name in names:
        rec = tune(FAMILIES[name], cases, duration=train_duration, budget=args.budget)
        tuning.append(rec)
        print(
            f"tuned {name:>5}: {rec['parameters']} J {rec['default_cost']:.4g} -> "
            f"{rec['cost']:.4g} ({rec['evaluations']} evaluations, {rec['seconds']:.1f} s)",
            flush=True,
        )
    tuning_time = time.perf_counter() - t0

    hcases, dists, noise = draws(args.draws, args.seed, held)
    rows, per_draw, metrics = [], {}, {}
    t0 = time.perf_counter()
    for rec in tuning:
        name, fam = rec["controller"], FAMILIES[rec["controller"]]
        for which, p in (("tuned", rec["parameters"]), ("default", rec["default_parameters"])):
            m = evaluate(
                name,
                fam.gains(tuple(p.values())),
                hcases,
                dists,
                noise,
                duration=held,
                plant="analytic",
            )
            label = f"{name} {which}"
            rows.append(summary_row(label, name, which, "analytic", m))
            per_draw[f"{label} analytic"] = m.cost
            metrics[(name, which)] = m
        print(f"held-out {name:>5} analytic [{time.perf_counter() - t0:6.1f} s]", flush=True)
    offsets = step_offsets(tuning, duration=train_duration)
    analytic_time = time.perf_counter() - t0

    t0 = time.perf_counter()
    nm = min(args.mujoco_draws, args.draws)
    plant_check: list[dict] = []
    if nm:
        for rec in tuning:
            name, fam = rec["controller"], FAMILIES[rec["controller"]]
            m = evaluate(
                name,
                fam.gains(tuple(rec["parameters"].values())),
                hcases[:nm],
                dists[:nm],
                noise[:nm],
                duration=held,
                plant="mujoco",
            )
            rows.append(summary_row(f"{name} tuned", name, "tuned", "mujoco", m))
            per_draw[f"{name} tuned mujoco"] = m.cost
            a = metrics[(name, "tuned")].cost[:nm]
            # the analytic plant stands in for MuJoCo: how far apart the same draws land
            plant_check.append(
                {
                    "controller": name,
                    "median_cost_analytic": float(np.median(a)),
                    "median_cost_mujoco": float(np.median(m.cost)),
                    "max_relative_difference": float(
                        np.max(np.abs(m.cost - a) / np.maximum(np.abs(a), 1e-12))
                    ),
                }
            )
            print(f"held-out {name:>5} mujoco [{time.perf_counter() - t0:6.1f} s]", flush=True)
    mujoco_time = time.perf_counter() - t0

    # the ranking of the tuned controllers and a paired test for each adjacent pair
    order = sorted(names, key=lambda c: float(np.median(metrics[(c, "tuned")].cost)))
    ranking = []
    for a, b in itertools.pairwise(order):
        pt = paired_test(metrics[(a, "tuned")].cost, metrics[(b, "tuned")].cost)
        ranking.append(
            {
                "a": a,
                "b": b,
                **pt.__dict__,
                "text": f"J: {pt.text(a, b)}, median J {np.median(metrics[(a, 'tuned')].cost):.3g}"
                f" vs {np.median(metrics[(b, 'tuned')].cost):.3g}",
            }
        )

    def accuracy(m: RunMetrics) -> np.ndarray:
        """(B,) per-draw RMS error after SETTLE_S, RMS over axes (mrad|mm); inf if diverged."""
        return np.where(m.ok, np.sqrt(np.mean((m.rms * SCALE) ** 2, axis=1)), np.inf)

    order_acc = sorted(names, key=lambda c: float(np.median(accuracy(metrics[(c, "tuned")]))))
    ranking_acc = []
    for a, b in itertools.pairwise(order_acc):
        xa, xb = accuracy(metrics[(a, "tuned")]), accuracy(metrics[(b, "tuned")])
        pt = paired_test(xa, xb)
        ranking_acc.append(
            {
                "a": a,
                "b": b,
                **pt.__dict__,
                "text": f"RMS error: {pt.text(a, b)}, median {np.median(xa):.3g} vs "
                f"{np.median(xb):.3g} mrad|mm",
            }
        )
    gain_tests = []
    for c in names:
        pt = paired_test(metrics[(c, "tuned")].cost, metrics[(c, "default")].cost)
        gain_tests.append(
            {
                "controller": c,
                **pt.__dict__,
                "text": f"{c}: J {pt.text('tuned', 'default')}, median "
                f"{np.median(metrics[(c, 'tuned')].cost):.3g} vs "
                f"{np.median(metrics[(c, 'default')].cost):.3g}",
            }
        )
    by = {(r["controller"], r["gains"]): r for r in rows if r["plant"] == "analytic"}
    kinds = np.array([d.kind.value for d in dists])
    have = all((c, w) in by for c in ("fl", "fli", "smc") for w in ("tuned", "default"))
    judged = judge_claims(metrics, kinds) if have else []
    claims = claim_lines(judged, by) if have else []
    payload = {
        "settings": {
            "argv": list(argv),
            "controllers": names,
            "training": list(TRAINING),
            "train_duration_s": train_duration,
            "held_out_duration_s": held,
            "draws": args.draws,
            "mujoco_draws": nm,
            "seed": args.seed,
            "budget": args.budget,
            "settle_s": SETTLE_S,
            "steady_s": STEADY_S,
            "w_tv": W_TV,
            "w_saturation": W_SATURATION,
            "force_limit_N": scenarios.FORCE_LIMIT,
            "success_band": SUCCESS_BAND,
            "units": {"errors": "mrad, mrad, mm", "forces": "N", "tv": "N/s", "cost": "mrad|mm"},
        },
        "draws_description": DRAWS_TEXT,
        "tuning": tuning,
        "tuning_time_s": tuning_time,
        "analytic_time_s": analytic_time,
        "mujoco_time_s": mujoco_time,
        "rows": rows,
        "per_draw_cost": per_draw,
        "plant_check": plant_check,
        "step_offsets": offsets,
        "ranking": order,
        "ranking_tests": ranking,
        "ranking_accuracy": order_acc,
        "ranking_accuracy_tests": ranking_acc,
        "gain_tests": gain_tests,
        "claims": claims,
        "claims_judged": judged,
    }
    payload["wall_time_s"] = time.perf_counter() - t_start
    title = f"held-out draws (n = {args.draws}, analytic plant), controllers tuned by one cost"
    for path, data in zip(
        files,
        (table_csv(rows), dumps_strict(payload, indent=1), figure(rows, title), report_md(payload)),
        strict=True,
    ):
        with outputs.write(path) as tmp:
            if isinstance(data, bytes):
                tmp.write_bytes(data)
            else:
                tmp.write_text(data, encoding="utf-8")
    best = rows[[r["label"] for r in rows].index(f"{order[0]} tuned")]
    print(
        f"controllers: ranking {' < '.join(order)} (best {order[0]}: success "
        f"{best['success']}/{best['draws']}); wrote {args.out} in "
        f"{payload['wall_time_s']:.0f} s"
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, type=Path)
    ap.add_argument("--draws", type=int, default=200, help="held-out draws (default 200)")
    ap.add_argument("--mujoco-draws", type=int, default=12, help="of them on MuJoCo too")
    ap.add_argument("--budget", type=int, default=30, help="cost evaluations per controller")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--controllers", default=",".join(CONTROLLER_NAMES))
    ap.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    ap.add_argument(
        "--quick", action="store_true", help="smoke run: 1.5 s runs, budget 3, 8 draws, 2 on MuJoCo"
    )
    args = ap.parse_args(argv)
    args.controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    bad = [c for c in args.controllers if c not in FAMILIES]
    if bad:
        print(
            f"error: --controllers: unknown {', '.join(bad)}; expected some of "
            f"{', '.join(CONTROLLER_NAMES)}",
            file=sys.stderr,
        )
        return 2
    if args.quick:
        args.draws, args.mujoco_draws, args.budget = (
            min(args.draws, 8),
            min(args.mujoco_draws, 2),
            3,
        )
    for name in ("draws", "budget"):
        if getattr(args, name) < 1:
            print(f"error: --{name} must be >= 1, got {getattr(args, name)}", file=sys.stderr)
            return 2
    if args.mujoco_draws < 0:
        print(f"error: --mujoco-draws must be >= 0, got {args.mujoco_draws}", file=sys.stderr)
        return 2
    outputs = Outputs(overwrite=args.overwrite)
    try:  # before any run: a file in the way is known now
        outputs.check([args.out / n for n in OUTPUT_NAMES])
    except FileExistsError as exc:
        print(f"error: --out: {exc}", file=sys.stderr)
        return 2
    with catch_signals():
        try:
            return run(args, argv, outputs)
        except KeyboardInterrupt as exc:
            signum = exc.signum if isinstance(exc, Interrupted) else int(signal.SIGINT)
            print(
                f"controllers: interrupted ({signal.Signals(signum).name}); no file "
                "left half-written",
                file=sys.stderr,
            )
            return 128 + signum


if __name__ == "__main__":
    raise SystemExit(main())
