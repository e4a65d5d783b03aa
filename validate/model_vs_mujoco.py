"""Model vs MuJoCo: the analytic 3-RPS model (rps3_mj.kinematics/dynamics) against the MJCF model.

Usage: python validate/model_vs_mujoco.py --out DIR [--states 200] [--quick]

Writes DIR/report.md (Markdown with PNG plots), DIR/results.json and CSV files with the raw
numbers. Sections: kinematics, Jacobians, dynamics (forward and inverse), constraint weighting,
open-loop trajectories per integrator/timestep, leg-mass sweep, warning-free rollout.
The check functions are also used, in a fast form, by tests/test_model_vs_mujoco.py.
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from scipy.integrate import solve_ivp

from rps3_mj import Params, dynamics as dyn, kinematics as kin, mjmodel as mm

#: Ixx != Iyy so that errors in the (Ixx - Iyy) terms show (conventions).
ASYM = Params(Ixx=4.0, Iyy=6.0, Izz=9.0)
#: Force-history hold interval (s): forces are piecewise constant on this grid in both models.
HOLD = 0.01


def random_states(rng: np.random.Generator, n: int, params: Params,
                  s_max: float = 1.0, f_max: float = 400.0) -> list[tuple[np.ndarray, ...]]:
    """n random (q, S, F): |phi|,|theta| <= 0.3 rad, Zc in [0.35, 0.7] m, |S_i| <= s_max m/s,
    F_i in [0, f_max] N (the platform weighs 490 N)."""
    x = np.column_stack([rng.uniform(-0.3, 0.3, n), rng.uniform(-0.3, 0.3, n),
                         rng.uniform(0.35, 0.7, n)])
    q = kin.full_pose(x, params)
    return [(q[k], rng.uniform(-s_max, s_max, 3), rng.uniform(0.0, f_max, 3)) for k in range(n)]


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def kinematics_check(model: mujoco.MjModel, states: list, params: Params) -> dict[str, float]:
    """Site positions vs B_i, loop gaps, leg lengths, FK vs the assembled pose (max errors, m)."""
    data = mujoco.MjData(model)
    out = {"site_vs_B": 0.0, "loop_gap": 0.0, "leg_length": 0.0, "fk_vs_pose": 0.0}
    for q, S, _ in states:
        mm.set_state(model, data, q, S)
        sites = mm.site_positions(model, data)
        B = kin.ball_positions(q, params)
        out["site_vs_B"] = max(out["site_vs_B"], float(np.abs(sites["tip"] - B).max()),
                               float(np.abs(sites["ball"] - B).max()))
        out["loop_gap"] = max(out["loop_gap"], float(mm.loop_violation(model, data).max()))
        l, _ = mm.leg_state(model, data)
        out["leg_length"] = max(out["leg_length"],
                                float(np.abs(l - kin.leg_lengths(q, params)).max()))
        q_mj, _ = mm.platform_pose(model, data)
        q_fk = kin.forward_kinematics(l, params, guess=mm.home_pose(params))
        out["fk_vs_pose"] = max(out["fk_vs_pose"], float(np.abs(q_fk - q_mj).max()))
    return out


def jacobian_check(model: mujoco.MjModel, states: list, params: Params) -> dict[str, float]:
    """Analytic N vs MuJoCo's (mj_jacSite/mj_jacBody null space), and W N_mj = I (max abs)."""
    data = mujoco.MjData(model)
    out = {"N": 0.0, "W_N_mj": 0.0}
    for q, _, _ in states:
        mm.set_state(model, data, q, np.zeros(3))
        N_mj = mm.mj_natural_complement(model, data)
        out["N"] = max(out["N"], float(np.abs(N_mj - kin.natural_complement(q, params)).max()))
        out["W_N_mj"] = max(out["W_N_mj"], float(
            np.abs(kin.leg_jacobian(q, params) @ N_mj - np.eye(3)).max()))
    return out


def dynamics_check(model: mujoco.MjModel, states: list, params: Params) -> dict[str, Any]:
    """Relative errors of leg accelerations and forces, per state (arrays) and their max.

    ``forward``: mj_forward slide qacc vs forward_dynamics; ``rigid``: the exact rigid solve from
    MuJoCo's M, bias and loop Jacobians vs forward_dynamics; ``inverse``: mj_inverse forces vs
    inverse_dynamics at S_dot = forward_dynamics(F); ``gravity``: the same at S = S_dot = 0.
    """
    data = mujoco.MjData(model)
    rows = {"forward": [], "rigid": [], "inverse": [], "gravity": []}
    for q, S, F in states:
        a = dyn.forward_dynamics(q, S, F, params)
        rows["forward"].append(_rel(mm.slide_accelerations(model, data, q, S, F), a))
        rows["rigid"].append(_rel(mm.rigid_slide_accelerations(model, data, q, S, F), a))
        F_mj, _ = mm.inverse_leg_forces(model, data, q, S, a)
        rows["inverse"].append(_rel(F_mj, dyn.inverse_dynamics(q, S, a, params)))
        G_mj, _ = mm.inverse_leg_forces(model, data, q, np.zeros(3), np.zeros(3))
        rows["gravity"].append(_rel(G_mj, dyn.inverse_dynamics(q, np.zeros(3), np.zeros(3),
                                                               params)))
    return {k: np.array(v) for k, v in rows.items()}


def force_history(t: float, F0: np.ndarray, amplitude: float) -> np.ndarray:
    """Piecewise-constant (on the HOLD grid) quasi-random leg forces around F0 (N)."""
    tk = np.floor(t / HOLD + 1e-9) * HOLD
    return F0 + amplitude * np.array([np.sin(2 * np.pi * 1.3 * tk), np.cos(3.1 * tk),
                                      np.sin(5.0 * tk + 1.0)])


def analytic_rollout(q0: np.ndarray, S0: np.ndarray, F0: np.ndarray, amplitude: float,
                     T: float, params: Params) -> tuple[np.ndarray, np.ndarray]:
    """Reference: the massless-leg model integrated with DOP853 (rtol 1e-12) interval by
    interval of the force grid. Returns times (n,) and poses (n, 6) on the HOLD grid."""
    xi = list(kin.X_INDEX)
    ts = np.arange(int(round(T / HOLD)) + 1) * HOLD
    y = np.concatenate([q0[xi], S0])
    poses = [q0]
    for a, b in zip(ts[:-1], ts[1:]):
        F = force_history(a, F0, amplitude)

        def rhs(_t: float, y: np.ndarray, F: np.ndarray = F) -> np.ndarray:
            q = kin.full_pose(y[:3], params)
            xd = (kin.natural_complement(q, params) @ y[3:])[xi]
            return np.concatenate([xd, dyn.forward_dynamics(q, y[3:], F, params)])

        y = solve_ivp(rhs, (a, b), y, method="DOP853", rtol=1e-12, atol=1e-13).y[:, -1]
        poses.append(kin.full_pose(y[:3], params))
    return ts, np.array(poses)


def mujoco_rollout(model: mujoco.MjModel, q0: np.ndarray, S0: np.ndarray, F0: np.ndarray,
                   amplitude: float, T: float,
                   params: Params | None = None) -> dict[str, np.ndarray]:
    """mj_step from (q0, S0) under the same force history; pose and loop gap on the HOLD grid.

    Returns times, poses (n, 6), loop gaps (n,) and the summed data.warning counters."""
    data = mujoco.MjData(model)
    mm.set_state(model, data, q0, S0, params=params)
    dt = model.opt.timestep
    n = int(round(T / dt))
    every = int(round(HOLD / dt))
    poses, gaps = [], []
    for k in range(n + 1):
        if k % every == 0:
            poses.append(mm.platform_pose(model, data)[0])
            gaps.append(float(mm.loop_violation(model, data).max()))
        if k < n:
            mm.apply_leg_forces(model, data, force_history(k * dt, F0, amplitude))
            mujoco.mj_step(model, data)
    return {"t": np.arange(len(poses)) * HOLD, "q": np.array(poses), "gap": np.array(gaps),
            "warnings": int(data.warning.number.sum())}


def open_loop_start(params: Params) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Initial state off the home pose with leg rates, and the static forces F0 there (N)."""
    q0 = kin.full_pose([0.05, -0.03, 0.5], params)
    S0 = np.array([0.05, -0.02, 0.03])
    F0 = dyn.inverse_dynamics(q0, np.zeros(3), np.zeros(3), params)
    return q0, S0, F0


def warning_free_rollout(model: mujoco.MjModel, T: float = 1.0, amplitude: float = 50.0,
                         seed: int = 0) -> dict[str, Any]:
    """1 s from the home keyframe under bounded quasi-random forces (home ctrl + uniform noise
    held 10 ms, |noise| <= amplitude N), as MuJoCo Menagerie's model test; the counters of every
    data.warning entry, finiteness and the largest loop gap."""
    rng = np.random.default_rng(seed)
    data = mujoco.MjData(model)
    key = model.key("home").id
    mujoco.mj_resetDataKeyframe(model, data, key)
    ctrl0 = model.key_ctrl[key].copy()
    n = int(round(T / model.opt.timestep))
    every = int(round(HOLD / model.opt.timestep))
    gap = 0.0
    for k in range(n):
        if k % every == 0:
            data.ctrl[:] = ctrl0 + rng.uniform(-amplitude, amplitude, model.nu)
            gap = max(gap, float(mm.loop_violation(model, data).max()))
        mujoco.mj_step(model, data)
    return {"warnings": {mujoco.mjtWarning(i).name: int(c)
                         for i, c in enumerate(data.warning.number)},
            "finite": bool(np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))),
            "max_loop_gap": gap, "final_Zc": float(mm.platform_pose(model, data)[0][2])}


# ----------------------------------------------------------------------------------------------
# report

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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--states", type=int, default=200, help="random states (>= 100)")
    parser.add_argument("--quick", action="store_true", help="fewer sweeps (smoke run)")
    args = parser.parse_args(argv)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.time()
    p = ASYM
    rng = np.random.default_rng(20170621)
    states = random_states(rng, args.states, p)
    model = mm.build(p, visual=False)
    res: dict[str, Any] = {"mujoco": mujoco.__version__, "params": p.to_dict(),
                           "settings": {"leg_mass": mm.LEG_MASS,
                                        "invweight_scale": mm.INVWEIGHT_SCALE,
                                        "timestep": mm.TIMESTEP, "integrator": "RK4",
                                        "solver": "Newton", "tolerance": 0.0,
                                        "iterations": mm.SOLVER_ITERATIONS,
                                        "solref": list(mm.EQ_SOLREF),
                                        "solimp": list(mm.EQ_SOLIMP)}}
    md = ["# Analytic 3-RPS model vs MuJoCo", "",
          f"MuJoCo {mujoco.__version__}; parameters {p} (Ixx != Iyy on purpose); "
          f"{len(states)} random states (seed 20170621): |phi|, |theta| <= 0.3 rad, "
          "Zc in [0.35, 0.7] m, |S| <= 1 m/s, F in [0, 400] N. Model: `mjmodel.build()` "
          f"defaults (leg mass {mm.LEG_MASS:g} kg, invweight scale {mm.INVWEIGHT_SCALE:g}, "
          f"RK4 dt {mm.TIMESTEP:g} s, Newton tolerance 0 x {mm.SOLVER_ITERATIONS} iterations).",
          ""]

    # 1. kinematics
    res["kinematics"] = kinematics_check(model, states, p)
    md += ["## 1. Kinematics (max abs error)", "", "| quantity | max error |", "|---|---|"]
    md += [f"| {k} | {v:.2e} m |" for k, v in res["kinematics"].items()] + [""]
    md += ["site_vs_B: MuJoCo's leg-tip and platform sites vs analytic B_i; loop_gap: tip-to-ball "
           "site distance after set_state; fk_vs_pose: analytic Newton FK from the MuJoCo leg "
           "lengths vs MuJoCo's platform pose (FK tolerance bound).", ""]

    # 2. Jacobians
    res["jacobians"] = jacobian_check(model, states, p)
    md += ["## 2. Jacobians", "", f"- max |N_analytic - N_mujoco| = {res['jacobians']['N']:.2e} "
           "(N_mujoco: null space of the connect Jacobians from `mj_jacSite`, platform rows from "
           "`mj_jacBody`, rotational rows mapped by E^-1)",
           f"- max |W N_mujoco - I| = {res['jacobians']['W_N_mj']:.2e}", ""]

    # 3. dynamics
    dres = dynamics_check(model, states, p)
    res["dynamics"] = {k: {"max": float(v.max()), "median": float(np.median(v))}
                       for k, v in dres.items()}
    _write_csv(out / "dynamics.csv", ["state"] + list(dres),
               [[i] + [float(dres[k][i]) for k in dres] for i in range(len(states))])
    fig = _plot(out / "dynamics.png", lambda ax: (
        [ax.semilogy(np.sort(v), label=k, marker=".", ls="") for k, v in dres.items()],
        ax.axhline(1e-6, color="k", ls="--", label="target 1e-6"),
        ax.set_xlabel("state (sorted)"), ax.set_ylabel("relative error"), ax.legend()))
    md += ["## 3. Dynamics (relative error, 2-norm over the 3 legs)", "",
           "| comparison | max | median |", "|---|---|---|"]
    md += [f"| {k} | {v['max']:.2e} | {v['median']:.2e} |" for k, v in res["dynamics"].items()]
    md += ["", "forward: `mj_forward` slide qacc vs `forward_dynamics`; rigid: exact rigid-loop "
           "solve from MuJoCo's M (`mj_fullM`), bias and connect Jacobians (`mj_jacSite`, "
           "`mj_jacDot`); inverse: `mj_inverse` (constraints disabled, then "
           "[A_slide; J]^T [F; lambda] = qfrc_inverse) vs `inverse_dynamics`; gravity: the same "
           "at rest. The floor ~3e-10 is the 1e-8 kg leg inertia (it scales with leg mass).",
           "", f"![dynamics]({fig})", ""]

    # constraint weighting
    scales = [None, 1e-2, 1e-4, 1e-6, 1e-8]
    sub = states[: 40 if args.quick else 100]
    weighting = []
    for sc in scales:
        m = mm.build(p, visual=False, invweight_scale=sc)
        d = mujoco.MjData(m)
        errs = [_rel(mm.slide_accelerations(m, d, q, S, F), dyn.forward_dynamics(q, S, F, p))
                for q, S, F in sub]
        weighting.append(["default" if sc is None else sc, float(np.max(errs))])
    res["invweight_scale"] = weighting
    _write_csv(out / "invweight_scale.csv", ["invweight_scale", "max_rel_err"], weighting)
    md += ["## Constraint weighting (`body_invweight0`)", "",
           "| invweight scale (x platform) | max rel. error of mj_forward |", "|---|---|"]
    md += [f"| {s} | {e:.2e} |" for s, e in weighting] + [""]

    # 4. open loop
    T = 1.0
    q0, S0, F0 = open_loop_start(p)
    amp = 20.0
    ts, q_ref = analytic_rollout(q0, S0, F0, amp, T, p)
    configs = [("RK4", 2e-3), ("RK4", 1e-3), ("RK4", 5e-4), ("Euler", 1e-3), ("Euler", 2.5e-4),
               ("implicitfast", 1e-3), ("implicit", 1e-3)]
    if args.quick:
        configs = configs[:2] + configs[3:4]
    ol = {}
    for integ, dt in configs:
        m = mm.build(p, visual=False, integrator=integ, timestep=dt, solref=(2 * dt, 1.0))
        r = mujoco_rollout(m, q0, S0, F0, amp, T)
        err = np.abs(r["q"] - q_ref).max(axis=1)
        ol[f"{integ} dt={dt:g}"] = {"pose_err": err, "gap": r["gap"], "warnings": r["warnings"]}
    res["open_loop"] = {k: {"max_pose_err": float(v["pose_err"].max()),
                            "max_loop_gap": float(v["gap"].max()), "warnings": v["warnings"]}
                        for k, v in ol.items()}
    _write_csv(out / "open_loop.csv", ["t"] + [f"{k} pose_err" for k in ol]
               + [f"{k} loop_gap" for k in ol],
               [[float(ts[i])] + [float(v["pose_err"][i]) for v in ol.values()]
                + [float(v["gap"][i]) for v in ol.values()] for i in range(len(ts))])
    f1 = _plot(out / "open_loop_pose.png", lambda ax: (
        [ax.semilogy(ts, np.maximum(v["pose_err"], 1e-16), label=k) for k, v in ol.items()],
        ax.set_xlabel("t (s)"), ax.set_ylabel("max |q_mj - q_ref| (m, rad)"),
        ax.legend(fontsize=7)))
    f2 = _plot(out / "open_loop_loops.png", lambda ax: (
        [ax.semilogy(ts, np.maximum(v["gap"], 1e-17), label=k) for k, v in ol.items()],
        ax.set_xlabel("t (s)"), ax.set_ylabel("max loop gap (m)"), ax.legend(fontsize=7)))
    md += ["## 4. Open-loop trajectories (1 s)", "",
           f"From q0 = {np.round(q0, 4).tolist()}, S0 = {S0.tolist()} m/s under static forces "
           f"plus {amp:g} N quasi-random terms held for {HOLD:g} s (identical in both models). "
           "Reference: the massless-leg model integrated with DOP853, rtol 1e-12. connect "
           "solref = 2 dt for each dt.", "",
           "| integrator | max pose error | max loop gap (m) | warnings |", "|---|---|---|---|"]
    md += [f"| {k} | {v['max_pose_err']:.2e} | {v['max_loop_gap']:.2e} | {v['warnings']} |"
           for k, v in res["open_loop"].items()]
    md += ["", f"![pose]({f1})", "", f"![loops]({f2})", ""]

    # 5. leg-mass sweep
    masses = [1e-6, 1e-4, 1e-2, 1e-1, 0.3, 1.0, 5.0] if not args.quick else [1e-6, 1e-2, 1.0]
    sub = states[:50]
    sweep = []
    for lm in masses:
        row = [lm]
        for gc in (True, False):
            m = mm.build(p, visual=False, leg_mass=lm, leg_gravcomp=gc)
            d = mujoco.MjData(m)
            errs = [_rel(mm.slide_accelerations(m, d, q, S, F), dyn.forward_dynamics(q, S, F, p))
                    for q, S, F in sub]
            r = mujoco_rollout(m, q0, S0, F0, amp, T)
            row += [float(np.max(errs)), float(np.median(errs)),
                    float(np.abs(r["q"] - q_ref).max())]
        sweep.append(row)
    hdr = ["leg_mass", "acc_max_gc", "acc_med_gc", "traj_gc", "acc_max", "acc_med", "traj"]
    _write_csv(out / "leg_mass.csv", hdr, sweep)
    sw = np.array(sweep)

    def threshold(col: int) -> float | None:
        """Leg mass where the error crosses 1 %, log-log interpolated between swept masses."""
        over = np.nonzero(sw[:, col] > 0.01)[0]
        if not over.size or over[0] == 0:
            return None
        k = over[0]
        lx, ly = np.log(sw[k - 1:k + 1, 0]), np.log(sw[k - 1:k + 1, col])
        return float(np.exp(lx[0] + (np.log(0.01) - ly[0]) * (lx[1] - lx[0]) / (ly[1] - ly[0])))

    res["leg_mass"] = {"rows": sweep, "header": hdr,
                       "first_mass_over_1pct_acc_median": threshold(5),
                       "first_mass_over_1pct_acc_median_gravcomp": threshold(2),
                       "first_mass_over_1pct_acc_max": threshold(4),
                       "first_mass_over_1pct_acc_max_gravcomp": threshold(1)}
    f3 = _plot(out / "leg_mass.png", lambda ax: (
        ax.loglog(sw[:, 0], sw[:, 5], "o-", label="accel. median (legs with gravity)"),
        ax.loglog(sw[:, 0], sw[:, 4], "o--", label="accel. max (legs with gravity)"),
        ax.loglog(sw[:, 0], sw[:, 2], "s-", label="accel. median (gravcomp)"),
        ax.loglog(sw[:, 0], sw[:, 6], "^-", label="1 s trajectory error (m, rad)"),
        ax.axhline(0.01, color="k", ls="--", label="1 %"),
        ax.set_xlabel("mass per leg (kg)"), ax.set_ylabel("analytic vs MuJoCo"),
        ax.legend(fontsize=7)))
    md += ["## 5. The massless-leg assumption: leg-mass sweep", "",
           "Each leg: two uniform cylinders (0.6 x home length each), mass split equally. "
           "'gravcomp': leg gravity cancelled (inertia only); otherwise physical legs.", "",
           "| leg mass (kg) | acc. max (gc) | acc. median (gc) | traj. err (gc) | acc. max | "
           "acc. median | traj. err |", "|---|---|---|---|---|---|---|"]
    md += ["| " + " | ".join(f"{v:.2e}" for v in row) + " |" for row in sweep]
    lm_res = res["leg_mass"]

    def fmt(v: float | None) -> str:
        return "n/a" if v is None else f"{v:.3g} kg"

    md += ["", "The paper's model stops being good to 1 % (relative leg-acceleration error, "
           "log-log interpolated between swept masses) at a mass per leg of "
           f"{fmt(lm_res['first_mass_over_1pct_acc_median'])} (median over states) / "
           f"{fmt(lm_res['first_mass_over_1pct_acc_max'])} (worst state) for physical legs, and "
           f"{fmt(lm_res['first_mass_over_1pct_acc_median_gravcomp'])} / "
           f"{fmt(lm_res['first_mass_over_1pct_acc_max_gravcomp'])} when leg gravity is "
           "compensated (inertia only). Errors grow linearly with leg mass.", "",
           f"![leg mass]({f3})", ""]

    # 6. warnings
    res["warning_free"] = warning_free_rollout(mm.load())
    md += ["## 6. Warning-free rollout", "",
           "`mjmodel.load(models/scene_massless.xml)` (the default), 1 s from the `home` key under home ctrl +/- 50 N "
           "uniform noise held 10 ms:", "", "```", json.dumps(res["warning_free"], indent=1),
           "```", ""]

    res["elapsed_s"] = time.time() - t_start
    (out / "results.json").write_text(json.dumps(res, indent=1, default=float))
    (out / "report.md").write_text("\n".join(md))
    print(f"wrote {out / 'report.md'} in {res['elapsed_s']:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
