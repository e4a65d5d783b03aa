"""Benchmark the closed-loop simulation: cost of the controller loop against raw mj_step, and
the analytic plant's speed.

Prints (and with ``--out`` writes ``bench_simulate.csv``):

* raw ``mj_step`` time per step on the rps3 model (RK4, 1 ms), open loop;
* closed-loop time per control step on MuJoCo (pose sensor, encoder sensor) and the ratio to
  raw ``mj_step``;
* analytic plant steps/s (one step = RK4 with 4 model evaluations + 1 controller call);
* microbenchmarks: ``TaskModel.terms``, a controller call, and the batched reference
  ``dynamics.reduced_model`` on one state.

With ``--cli`` it instead prints where the bare ``rps3 simulate`` (the main job, a fresh
process, as ``validate/bench.py``'s ``simulate_cli``) spends its wall time: imports, the
simulation (``run_scenario``, with the numba kernels it loads, counted from numba's cache
log), the results (npz + csv) and the plots (drawn by the plot worker while the results are
written, or in-process), best of ``--repeat`` runs. The machine is shared: timings are noisy.

Usage: ``python validate/bench_simulate.py [--duration 2] [--out DIR] [--cli [--repeat 3]]``
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
from benchlib import per_call

_CLI_PROBE = """
import json, sys, time
t0 = time.perf_counter()
import rps3_mj.cli as cli
t_import = time.perf_counter() - t0
from rps3_mj.sim import loop, results
from rps3_mj.outputs import plot_worker
phases = {"import rps3_mj.cli": t_import}
def timed(owner, name, label):
    f = getattr(owner, name)
    def g(*a, **k):
        t = time.perf_counter()
        try:
            return f(*a, **k)
        finally:
            phases[label] = phases.get(label, 0.0) + time.perf_counter() - t
    setattr(owner, name, g)
timed(loop, "run_scenario", "simulation (run_scenario)")
timed(results.Result, "save", "results (npz + csv)")
timed(plot_worker.PlotWorker, "wait", "plots (waiting for the worker)")
t1 = time.perf_counter()
code = cli.main(["simulate", "--out", sys.argv[1]])
phases["main() total"] = time.perf_counter() - t1
phases["process total"] = time.perf_counter() - t0
sys.stderr.write("PHASES " + json.dumps(phases) + "\\n")
"""


def cli_breakdown(repeat: int = 3) -> list[tuple[str, float, str]]:
    """Wall time (s) per phase of the bare ``rps3 simulate`` in a fresh process (best run)."""
    import json
    import subprocess
    import tempfile

    best: dict[str, float] | None = None
    loads = saves = 0
    for _ in range(repeat):
        with tempfile.TemporaryDirectory() as tmp:
            env = dict(os.environ, NUMBA_DEBUG_CACHE="1")
            t0 = time.perf_counter()
            proc = subprocess.run(
                [sys.executable, "-c", _CLI_PROBE, str(Path(tmp) / "out")],
                capture_output=True,
                text=True,
                env=env,
                cwd=tmp,
                check=False,
            )
            wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise RuntimeError(f"rps3 simulate failed: {proc.stderr[-2000:]}")
        line = [ln for ln in proc.stderr.splitlines() if ln.startswith("PHASES ")][-1]
        phases = json.loads(line[len("PHASES ") :])
        phases["wall incl. interpreter start"] = wall
        if best is None or wall < best["wall incl. interpreter start"]:
            best = phases
            loads = proc.stdout.count("data loaded")
            saves = proc.stdout.count("data saved")
    assert best is not None
    rows = [(k, v, "s") for k, v in best.items()]
    rows.append(
        ("numba dispatchers loaded from the cache (compiled)", float(loads), f"(+{saves} compiled)")
    )
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=2.0, help="simulated time per run (s)")
    ap.add_argument("--out", type=Path, default=None, help="directory for bench_simulate.csv")
    ap.add_argument(
        "--cli",
        action="store_true",
        help="where the bare `rps3 simulate` spends its time (fresh processes)",
    )
    ap.add_argument("--repeat", type=int, default=3, help="--cli runs (the best is shown)")
    args = ap.parse_args(argv)
    if args.cli:
        rows = cli_breakdown(args.repeat)
        load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
        print(
            f"rps3 simulate (nominal, SMC + FL, MuJoCo, 10 s), best of {args.repeat}; "
            f"load {load:.1f} on {os.cpu_count()} cores (noisy)"
        )
        width = max(len(r[0]) for r in rows)
        for name, value, unit in rows:
            print(f"{name:<{width}}  {value:8.2f}  {unit}")
        return 0

    import mujoco

    from rps3_mj import Params
    from rps3_mj.control.controllers import TaskState
    from rps3_mj.mj import builder
    from rps3_mj.mj import state as mj_state
    from rps3_mj.model import dynamics, kinematics
    from rps3_mj.model.task_dynamics import TaskModel
    from rps3_mj.sim.loop import run_scenario
    from rps3_mj.studies import scenarios

    sc = scenarios.get("nominal")
    p = Params()
    rows: list[tuple[str, float, str]] = []

    # raw mj_step, open loop from the home pose with the static holding forces
    model = builder.build(p)
    data = mujoco.MjData(model)
    q0 = kinematics.full_pose(np.array([0.0, 0.0, 0.5]), p)
    mj_state.set_state(model, data, q0, np.zeros(3), params=p)
    _, Vt = dynamics.reduced_model(q0, np.zeros(3), p)
    mj_state.apply_leg_forces(model, data, Vt)
    n_raw = 2000
    t0 = time.perf_counter()
    for _ in range(n_raw):
        mujoco.mj_step(model, data)
    raw = (time.perf_counter() - t0) / n_raw
    rows.append(("mj_step (RK4, 1 ms), open loop", raw * 1e6, "us/step"))

    steps = round(args.duration / sc.control_dt)
    for label, plant, sensor in (
        ("closed loop MuJoCo, pose sensor", "mujoco", "pose"),
        ("closed loop MuJoCo, leg encoders + FK", "mujoco", "encoders"),
        ("closed loop analytic plant (RK4)", "analytic", "pose"),
    ):
        for kind in ("smc", "fl"):
            t0 = time.perf_counter()
            run_scenario(sc, kind, plant=plant, duration=args.duration, sensor=sensor)
            per = (time.perf_counter() - t0) / steps
            rows.append((f"{label}, {kind}", per * 1e6, "us/control step"))
            if plant == "mujoco":
                rows.append((f"  ratio to raw mj_step ({kind}, {sensor})", per / raw, "x"))
            else:
                rows.append((f"  analytic plant speed ({kind})", 1.0 / per, "steps/s"))
                rows.append((f"  real-time factor ({kind})", sc.control_dt / per, "x"))

    tm = TaskModel(p)
    x = np.array([0.05, -0.04, 0.52])
    xd = np.array([0.2, 0.1, 0.05])
    rows.append(
        ("TaskModel.terms (one state)", per_call(lambda: tm.terms(x, xd), 2000) * 1e6, "us/call")
    )
    ctrl = sc.controller("smc")
    st = TaskState(x, xd)
    ref = sc.reference(0.3)
    rows.append(
        ("SMC controller call", per_call(lambda: ctrl(0.3, st, ref), 2000) * 1e6, "us/call")
    )
    q, qd = kinematics.full_pose_rates(x, xd, p)
    S = kinematics.leg_rates(q, qd, p)
    rows.append(
        (
            "dynamics.reduced_model (batched reference, one state)",
            per_call(lambda: dynamics.reduced_model(q, S, p), 200) * 1e6,
            "us/call",
        )
    )

    width = max(len(r[0]) for r in rows)
    print(
        f"rps3 closed-loop benchmark ({args.duration:g} s simulated per run, "
        f"control {1 / sc.control_dt:g} Hz, dt {sc.dt * 1e3:g} ms; {os.cpu_count()} cores)"
    )
    for name, value, unit in rows:
        print(f"{name:<{width}}  {value:12.2f}  {unit}")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        with open(args.out / "bench_simulate.csv", "w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(["quantity", "value", "unit"])
            w.writerows(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
