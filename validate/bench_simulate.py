"""Benchmark the closed-loop simulation: cost of the controller loop against raw mj_step, and
the analytic plant's speed.

Prints (and with ``--out`` writes ``bench_simulate.csv``):

* raw ``mj_step`` time per step on the rps3 model (RK4, 1 ms), open loop;
* closed-loop time per control step on MuJoCo (pose sensor, encoder sensor) and the ratio to
  raw ``mj_step``;
* analytic plant steps/s (one step = RK4 with 4 model evaluations + 1 controller call);
* microbenchmarks: ``TaskModel.terms``, a controller call, and the batched reference
  ``dynamics.reduced_model`` on one state.

Usage: ``python validate/bench_simulate.py [--duration 2] [--out DIR]``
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

import numpy as np  # noqa: E402
from benchlib import per_call  # noqa: E402


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=2.0, help="simulated time per run (s)")
    ap.add_argument("--out", type=Path, default=None, help="directory for bench_simulate.csv")
    args = ap.parse_args(argv)

    import mujoco

    from rps3_mj import Params, dynamics, kinematics, mjmodel, scenarios
    from rps3_mj.controllers import TaskModel, TaskState
    from rps3_mj.simulate import run_scenario

    sc = scenarios.get("nominal")
    p = Params()
    rows: list[tuple[str, float, str]] = []

    # raw mj_step, open loop from the home pose with the static holding forces
    model = mjmodel.build(p)
    data = mujoco.MjData(model)
    q0 = kinematics.full_pose(np.array([0.0, 0.0, 0.5]), p)
    mjmodel.set_state(model, data, q0, np.zeros(3), params=p)
    _, Vt = dynamics.reduced_model(q0, np.zeros(3), p)
    mjmodel.apply_leg_forces(model, data, Vt)
    n_raw = 2000
    t0 = time.perf_counter()
    for _ in range(n_raw):
        mujoco.mj_step(model, data)
    raw = (time.perf_counter() - t0) / n_raw
    rows.append(("mj_step (RK4, 1 ms), open loop", raw * 1e6, "us/step"))

    steps = round(args.duration / sc.control_dt)
    for label, plant, sensor in (("closed loop MuJoCo, pose sensor", "mujoco", "pose"),
                                 ("closed loop MuJoCo, leg encoders + FK", "mujoco",
                                  "encoders"),
                                 ("closed loop analytic plant (RK4)", "analytic", "pose")):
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
    rows.append(("TaskModel.terms (one state)", per_call(lambda: tm.terms(x, xd), 2000) * 1e6,
                 "us/call"))
    ctrl = sc.controller("smc")
    st = TaskState(x, xd)
    ref = sc.reference(0.3)
    rows.append(("SMC controller call", per_call(lambda: ctrl(0.3, st, ref), 2000) * 1e6,
                 "us/call"))
    q, qd = kinematics.full_pose_rates(x, xd, p)
    S = kinematics.leg_rates(q, qd, p)
    rows.append(("dynamics.reduced_model (batched reference, one state)",
                 per_call(lambda: dynamics.reduced_model(q, S, p), 200) * 1e6, "us/call"))

    width = max(len(r[0]) for r in rows)
    print(f"rps3 closed-loop benchmark ({args.duration:g} s simulated per run, "
          f"control {1 / sc.control_dt:g} Hz, dt {sc.dt * 1e3:g} ms; {os.cpu_count()} cores)")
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
