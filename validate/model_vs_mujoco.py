"""Model vs MuJoCo: the analytic 3-RPS model (rps3_mj.kinematics/dynamics) against the MJCF model.

Usage: python validate/model_vs_mujoco.py --out DIR [--states 200] [--quick]

Writes DIR/report.md (Markdown with PNG plots), DIR/results.json and CSV files with the raw
numbers. Sections: kinematics, Jacobians, dynamics (forward and inverse), constraint weighting,
open-loop trajectories per integrator/timestep, leg-mass sweep, warning-free rollout.
The checks are :mod:`rps3_mj.studies.model_vs_mujoco` (tests/test_model_vs_mujoco.py runs them in
a fast form); this script only runs them, plots and writes.
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from rps3_mj import Params
from rps3_mj.mj import builder
from rps3_mj.mj.loader import load
from rps3_mj.studies import model_vs_mujoco as mvm

#: the study's names, for scripts that imported them from here
ASYM, HOLD = mvm.ASYM, mvm.HOLD


@dataclass
class Context:
    """What every section reads (parameters, states, the default model, options) and the
    report it adds to: ``res`` (results.json) and ``md`` (report.md lines)."""

    out: Path
    quick: bool
    params: Params
    states: list
    model: mujoco.MjModel
    res: dict[str, Any] = field(default_factory=dict)
    md: list[str] = field(default_factory=list)
    open_loop: dict[str, Any] = field(default_factory=dict)  # start, amplitude, T, reference


def _plot(path: Path, fn: Any) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    fn(ax)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path.name


def _write_csv(path: Path, header: list[str], rows: list[list[Any]]) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


def header(ctx: Context) -> None:
    p = ctx.params
    ctx.res.update(
        {"mujoco": mujoco.__version__, "params": p.to_dict(), "settings": mvm.model_settings()}
    )
    ctx.md += [
        "# Analytic 3-RPS model vs MuJoCo",
        "",
        (
            f"MuJoCo {mujoco.__version__}; parameters {p} (Ixx != Iyy on purpose); "
            f"{len(ctx.states)} random states (seed {mvm.SEED}): |phi|, |theta| <= 0.3 rad, "
            "Zc in [0.35, 0.7] m, |S| <= 1 m/s, F in [0, 400] N. Model: `mjmodel.build()` "
            f"defaults (leg mass {builder.LEG_MASS:g} kg, invweight scale "
            f"{builder.INVWEIGHT_SCALE:g}, RK4 dt {builder.TIMESTEP:g} s, Newton tolerance 0 x "
            f"{builder.SOLVER_ITERATIONS} iterations)."
        ),
        "",
    ]


def kinematics_section(ctx: Context) -> None:
    ctx.res["kinematics"] = mvm.kinematics_check(ctx.model, ctx.states, ctx.params)
    ctx.md += ["## 1. Kinematics (max abs error)", "", "| quantity | max error |", "|---|---|"]
    ctx.md += [f"| {k} | {v:.2e} m |" for k, v in ctx.res["kinematics"].items()] + [""]
    ctx.md += [
        (
            "site_vs_B: MuJoCo's leg-tip and platform sites vs analytic B_i; loop_gap: "
            "tip-to-ball site distance after set_state; fk_vs_pose: analytic Newton FK from "
            "the MuJoCo leg lengths vs MuJoCo's platform pose (FK tolerance bound)."
        ),
        "",
    ]


def jacobian_section(ctx: Context) -> None:
    j = ctx.res["jacobians"] = mvm.jacobian_check(ctx.model, ctx.states, ctx.params)
    ctx.md += [
        "## 2. Jacobians",
        "",
        (
            f"- max |N_analytic - N_mujoco| = {j['N']:.2e} "
            "(N_mujoco: null space of the connect Jacobians from `mj_jacSite`, platform rows "
            "from `mj_jacBody`, rotational rows mapped by E^-1)"
        ),
        f"- max |W N_mujoco - I| = {j['W_N_mj']:.2e}",
        "",
    ]


def dynamics_section(ctx: Context) -> None:
    dres = mvm.dynamics_check(ctx.model, ctx.states, ctx.params)
    ctx.res["dynamics"] = {
        k: {"max": float(v.max()), "median": float(np.median(v))} for k, v in dres.items()
    }
    _write_csv(
        ctx.out / "dynamics.csv",
        ["state"] + list(dres),
        [[i] + [float(dres[k][i]) for k in dres] for i in range(len(ctx.states))],
    )
    fig = _plot(
        ctx.out / "dynamics.png",
        lambda ax: (
            [ax.semilogy(np.sort(v), label=k, marker=".", ls="") for k, v in dres.items()],
            ax.axhline(1e-6, color="k", ls="--", label="target 1e-6"),
            ax.set_xlabel("state (sorted)"),
            ax.set_ylabel("relative error"),
            ax.legend(),
        ),
    )
    ctx.md += [
        "## 3. Dynamics (relative error, 2-norm over the 3 legs)",
        "",
        "| comparison | max | median |",
        "|---|---|---|",
    ]
    ctx.md += [
        f"| {k} | {v['max']:.2e} | {v['median']:.2e} |" for k, v in ctx.res["dynamics"].items()
    ]
    ctx.md += [
        "",
        (
            "forward: `mj_forward` slide qacc vs `forward_dynamics`; rigid: exact "
            "rigid-loop solve from MuJoCo's M (`mj_fullM`), bias and connect Jacobians "
            "(`mj_jacSite`, `mj_jacDot`); inverse: `mj_inverse` (constraints disabled, then "
            "[A_slide; J]^T [F; lambda] = qfrc_inverse) vs `inverse_dynamics`; gravity: the "
            "same at rest. The floor ~3e-10 is the 1e-8 kg leg inertia (it scales with leg "
            "mass)."
        ),
        "",
        f"![dynamics]({fig})",
        "",
    ]


def weighting_section(ctx: Context) -> None:
    sub = ctx.states[: 40 if ctx.quick else 100]
    weighting = mvm.weighting_sweep(sub, ctx.params)
    ctx.res["invweight_scale"] = weighting
    _write_csv(ctx.out / "invweight_scale.csv", ["invweight_scale", "max_rel_err"], weighting)
    ctx.md += [
        "## Constraint weighting (`body_invweight0`)",
        "",
        "| invweight scale (x platform) | max rel. error of mj_forward |",
        "|---|---|",
    ]
    ctx.md += [f"| {s} | {e:.2e} |" for s, e in weighting] + [""]


def open_loop_reference(ctx: Context) -> None:
    """The analytic 1 s reference both open-loop sections compare with."""
    T, amp = 1.0, 20.0
    start = mvm.open_loop_start(ctx.params)
    ts, q_ref = mvm.analytic_rollout(*start, amp, T, ctx.params)
    ctx.open_loop = {"start": start, "amplitude": amp, "T": T, "t": ts, "q_ref": q_ref}


def open_loop_section(ctx: Context) -> None:
    ol_ref = ctx.open_loop
    configs = mvm.OPEN_LOOP_CONFIGS
    if ctx.quick:
        configs = configs[:2] + configs[3:4]
    ol = mvm.open_loop_comparison(
        ol_ref["start"], ol_ref["q_ref"], ol_ref["amplitude"], ol_ref["T"], ctx.params, configs
    )
    ts = ol_ref["t"]
    ctx.res["open_loop"] = {
        k: {
            "max_pose_err": float(v["pose_err"].max()),
            "max_loop_gap": float(v["gap"].max()),
            "warnings": v["warnings"],
        }
        for k, v in ol.items()
    }
    _write_csv(
        ctx.out / "open_loop.csv",
        ["t"] + [f"{k} pose_err" for k in ol] + [f"{k} loop_gap" for k in ol],
        [
            [float(ts[i])]
            + [float(v["pose_err"][i]) for v in ol.values()]
            + [float(v["gap"][i]) for v in ol.values()]
            for i in range(len(ts))
        ],
    )
    f1 = _plot(
        ctx.out / "open_loop_pose.png",
        lambda ax: (
            [ax.semilogy(ts, np.maximum(v["pose_err"], 1e-16), label=k) for k, v in ol.items()],
            ax.set_xlabel("t (s)"),
            ax.set_ylabel("max |q_mj - q_ref| (m, rad)"),
            ax.legend(fontsize=7),
        ),
    )
    f2 = _plot(
        ctx.out / "open_loop_loops.png",
        lambda ax: (
            [ax.semilogy(ts, np.maximum(v["gap"], 1e-17), label=k) for k, v in ol.items()],
            ax.set_xlabel("t (s)"),
            ax.set_ylabel("max loop gap (m)"),
            ax.legend(fontsize=7),
        ),
    )
    q0, S0, _ = ol_ref["start"]
    ctx.md += [
        "## 4. Open-loop trajectories (1 s)",
        "",
        (
            f"From q0 = {np.round(q0, 4).tolist()}, S0 = {S0.tolist()} m/s under static "
            f"forces plus {ol_ref['amplitude']:g} N quasi-random terms held for "
            f"{mvm.HOLD:g} s (identical in both models). Reference: the massless-leg model "
            "integrated with DOP853, rtol 1e-12. connect solref = 2 dt for each dt."
        ),
        "",
        "| integrator | max pose error | max loop gap (m) | warnings |",
        "|---|---|---|---|",
    ]
    ctx.md += [
        f"| {k} | {v['max_pose_err']:.2e} | {v['max_loop_gap']:.2e} | {v['warnings']} |"
        for k, v in ctx.res["open_loop"].items()
    ]
    ctx.md += ["", f"![pose]({f1})", "", f"![loops]({f2})", ""]


def leg_mass_section(ctx: Context) -> None:
    ol_ref = ctx.open_loop
    masses = mvm.LEG_MASSES if not ctx.quick else (1e-6, 1e-2, 1.0)
    sweep = mvm.leg_mass_sweep(
        ctx.states[:50],
        ol_ref["start"],
        ol_ref["q_ref"],
        ol_ref["amplitude"],
        ol_ref["T"],
        ctx.params,
        masses,
    )
    hdr = list(mvm.LEG_MASS_HEADER)
    _write_csv(ctx.out / "leg_mass.csv", hdr, sweep)
    sw = np.array(sweep)
    lm_res = ctx.res["leg_mass"] = {"rows": sweep, "header": hdr, **mvm.leg_mass_thresholds(sweep)}
    f3 = _plot(
        ctx.out / "leg_mass.png",
        lambda ax: (
            ax.loglog(sw[:, 0], sw[:, 5], "o-", label="accel. median (legs with gravity)"),
            ax.loglog(sw[:, 0], sw[:, 4], "o--", label="accel. max (legs with gravity)"),
            ax.loglog(sw[:, 0], sw[:, 2], "s-", label="accel. median (gravcomp)"),
            ax.loglog(sw[:, 0], sw[:, 6], "^-", label="1 s trajectory error (m, rad)"),
            ax.axhline(0.01, color="k", ls="--", label="1 %"),
            ax.set_xlabel("mass per leg (kg)"),
            ax.set_ylabel("analytic vs MuJoCo"),
            ax.legend(fontsize=7),
        ),
    )
    ctx.md += [
        "## 5. The massless-leg assumption: leg-mass sweep",
        "",
        (
            "Each leg: two uniform cylinders (0.6 x home length each), mass split equally. "
            "'gravcomp': leg gravity cancelled (inertia only); otherwise physical legs."
        ),
        "",
        (
            "| leg mass (kg) | acc. max (gc) | acc. median (gc) | traj. err (gc) | acc. max | "
            "acc. median | traj. err |"
        ),
        "|---|---|---|---|---|---|---|",
    ]
    ctx.md += ["| " + " | ".join(f"{v:.2e}" for v in row) + " |" for row in sweep]

    def fmt(v: float | None) -> str:
        return "n/a" if v is None else f"{v:.3g} kg"

    ctx.md += [
        "",
        (
            "The paper's model stops being good to 1 % (relative leg-acceleration error, "
            "log-log interpolated between swept masses) at a mass per leg of "
            f"{fmt(lm_res['first_mass_over_1pct_acc_median'])} (median over states) / "
            f"{fmt(lm_res['first_mass_over_1pct_acc_max'])} (worst state) for physical "
            f"legs, and {fmt(lm_res['first_mass_over_1pct_acc_median_gravcomp'])} / "
            f"{fmt(lm_res['first_mass_over_1pct_acc_max_gravcomp'])} when leg gravity is "
            "compensated (inertia only). Errors grow linearly with leg mass."
        ),
        "",
        f"![leg mass]({f3})",
        "",
    ]


def warnings_section(ctx: Context) -> None:
    ctx.res["warning_free"] = mvm.warning_free_rollout(load())
    ctx.md += [
        "## 6. Warning-free rollout",
        "",
        (
            "`mjmodel.load(models/scene_massless.xml)` (the default), 1 s from the `home` "
            "key under home ctrl +/- 50 N uniform noise held 10 ms:"
        ),
        "",
        "```",
        json.dumps(ctx.res["warning_free"], indent=1),
        "```",
        "",
    ]


SECTIONS = (
    header,
    kinematics_section,
    jacobian_section,
    dynamics_section,
    weighting_section,
    open_loop_reference,
    open_loop_section,
    leg_mass_section,
    warnings_section,
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--states", type=int, default=200, help="random states (>= 100)")
    parser.add_argument("--quick", action="store_true", help="fewer sweeps (smoke run)")
    args = parser.parse_args(argv)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.time()
    p = mvm.ASYM
    ctx = Context(
        out=out,
        quick=args.quick,
        params=p,
        states=mvm.random_states(np.random.default_rng(mvm.SEED), args.states, p),
        model=builder.build(p, visual=False),
    )
    for section in SECTIONS:
        section(ctx)
    ctx.res["elapsed_s"] = time.time() - t_start
    (out / "results.json").write_text(json.dumps(ctx.res, indent=1, default=float))
    (out / "report.md").write_text("\n".join(ctx.md))
    print(f"wrote {out / 'report.md'} in {ctx.res['elapsed_s']:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
