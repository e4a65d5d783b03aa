"""Speed of the physics core (rps3_mj.model.core) against its references, measured in one run.

Every line compares the project with its reference IN THE SAME RUN (the machine is shared and
timings are noisy; the load average is printed) and the summary is printed last as

    name: ratio (project X, reference Y)

* ``batched_dynamics``: ``dynamics.forward_dynamics`` (the validated public call) on N states
  (default 100,000) in one call vs N ``mj_forward`` calls of the stiffened MuJoCo model
  (``rps3_mj.mj.builder.build()``, the same states and forces; only mj_forward is timed).
* ``batched_dynamics_kernel``: the same without the input checks (``core.fill(..., forces=F)``).
* ``batched_dynamics_goal``: the public call against the goal of 0.2 us/state;
  ``batched_dynamics_short``: the same on 10,000 states, best of 30 calls (short calls are
  often scheduled uncontended on a shared machine, so this is closest to its own speed).
* ``batched_dynamics_numpy``: the same kernel executed by numpy (``backend="numpy"``) vs numba.
* ``batched_dynamics_pinocchio``: vs Pinocchio's ``constraintDynamics`` when ``pin`` is
  importable (not built here: reported as skipped).
* ``controller_terms``: one state, ``TaskModel.terms`` (adapter over the core) vs the old scalar
  TaskModel (tests/oracle_task_model.py, the implementation it replaced), us per call.
* ``controller_eval``: one state, ``SlidingModeController.compute`` vs one raw ``mj_step`` of
  the shipped model (its integrator and dt named); goal <= 15/44 (~15 us against ~44 us).
* ``single_state_numpy``: ``core.fill`` on one state, numpy path vs numba path (why numba).
* ``numba_cold_start``: first call in a fresh process with an empty numba cache (compile) and
  with the cache filled (reload), vs a plain ``import rps3_mj`` in a fresh process.

Usage: ``python validate/bench_dynamics.py [--n 100000] [--quick]``. Never imported by the
tests (no timing assertions). ``validate/bench.py`` calls :func:`measure`.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from benchlib import Line, best, per_call

ROOT = Path(__file__).resolve().parent.parent


def _states(n: int, seed: int = 0):
    from rps3_mj import Params
    from rps3_mj.model import core

    p = Params()
    rng = np.random.default_rng(seed)
    x = np.column_stack(
        [rng.uniform(-0.3, 0.3, n), rng.uniform(-0.3, 0.3, n), rng.uniform(0.4, 0.7, n)]
    )
    xd = rng.normal(0.0, [0.5, 0.5, 0.1], (n, 3))
    d = core.fill(core.model(p), x, xd, task=True, what=core.POSE)
    F = rng.uniform(0.0, 400.0, (n, 3))
    return p, x, xd, np.array(d.q), np.array(d.S), F


def _mj_forward_time(
    p, q, S, F, n_states: int = 2000, calls: int = 100_000, repeat: int = 3
) -> tuple[float, str]:
    """mj_forward time per call (s): the best of ``repeat`` loops of ``calls`` calls cycling
    through ``n_states`` states, minus the same loop's state copies alone (the same statistic
    as the project's batched call)."""
    import mujoco

    from rps3_mj.mj import builder, state

    m = builder.build(p, visual=False)
    d = mujoco.MjData(m)
    k = min(n_states, len(q))
    qpos = np.empty((k, m.nq))
    qvel = np.empty((k, m.nv))
    ctrl = np.empty((k, m.nu))
    for i in range(k):
        state.apply_leg_forces(m, d, F[i])
        state.set_state(m, d, q[i], S[i], params=p)
        qpos[i], qvel[i], ctrl[i] = d.qpos, d.qvel, d.ctrl
    fwd = mujoco.mj_forward

    def loop(call: bool) -> None:
        for c in range(calls):
            i = c % k
            d.qpos[:] = qpos[i]
            d.qvel[:] = qvel[i]
            d.ctrl[:] = ctrl[i]
            if call:
                fwd(m, d)

    t = best(lambda: loop(True), repeat) - best(lambda: loop(False), repeat)
    integ = mujoco.mjtIntegrator(m.opt.integrator).name.replace("mjINT_", "")
    return t / calls, f"{integ}, {m.nv} dof"


def bench_batched(n: int) -> list[Line]:
    from rps3_mj.model import core, dynamics

    p, _x, _xd, q, S, F = _states(n)
    dynamics.forward_dynamics(q[:10], S[:10], F[:10], p)  # compile / load the kernel
    t_pub = best(lambda: dynamics.forward_dynamics(q, S, F, p), 5) / n
    m = core.model(p)
    t_ker = best(lambda: core.fill(m, q, S, forces=F, what=0), 5) / n
    # short calls are often scheduled uncontended on a shared machine: their best is the
    # closest to the machine's own speed
    n_s = min(n, 10_000)
    t_short = best(lambda: dynamics.forward_dynamics(q[:n_s], S[:n_s], F[:n_s], p), 30) / n_s
    n_np = min(n, 20_000)
    t_np = (
        best(lambda: core.fill(m, q[:n_np], S[:n_np], forces=F[:n_np], what=0, backend="numpy"), 2)
        / n_np
    )
    t_mj, what = _mj_forward_time(p, q, S, F, calls=min(n, 100_000))
    us = 1e6
    lines = [
        Line(
            "batched_dynamics",
            t_pub / t_mj,
            f"{t_pub * us:.3f} us/state",
            f"{t_mj * us:.2f} us/state",
            f"forward_dynamics on {n} states in one call vs mj_forward ({what}, stiffened loops)",
        ),
        Line(
            "batched_dynamics_kernel",
            t_ker / t_mj,
            f"{t_ker * us:.3f} us/state",
            f"{t_mj * us:.2f} us/state",
            "core.fill(forces=F), no input checks",
        ),
        Line(
            "batched_dynamics_goal",
            t_pub / 0.2e-6,
            f"{t_pub * us:.3f} us/state",
            "goal 0.2 us/state",
            "the public call",
        ),
        Line(
            "batched_dynamics_short",
            t_short / 0.2e-6,
            f"{t_short * us:.3f} us/state",
            "goal 0.2 us/state",
            f"the public call on {n_s} states, best of 30 (the least contended)",
        ),
        Line(
            "batched_dynamics_numpy",
            t_np / t_ker,
            f"{t_np * us:.3f} us/state (numpy path)",
            f"{t_ker * us:.3f} us/state (numba)",
            f"{n_np} states",
        ),
    ]
    try:
        import pinocchio  # noqa: F401

        lines.append(
            Line(
                "batched_dynamics_pinocchio",
                float("nan"),
                "skipped",
                "-",
                "pin is importable but the closed-loop Pinocchio model is not built here",
            )
        )
    except ImportError:
        lines.append(
            Line(
                "batched_dynamics_pinocchio",
                float("nan"),
                "skipped",
                "-",
                "pin (Pinocchio) not installed",
            )
        )
    return lines


def bench_single(quick: bool) -> list[Line]:
    import mujoco

    from rps3_mj import Params
    from rps3_mj.control.controllers import SlidingModeController, SMCGains, TaskState
    from rps3_mj.control.references import ReferenceSample
    from rps3_mj.mj import builder, state
    from rps3_mj.model import core
    from rps3_mj.model.task_dynamics import TaskModel

    sys.path.insert(0, str(ROOT / "tests"))
    from oracle_task_model import TaskModel as OldTaskModel

    reps = 2000 if quick else 20000
    p = Params()
    x = np.array([0.08, -0.06, 0.48])
    xd = np.array([0.1, 0.3, -0.02])
    tm, old = TaskModel(p), OldTaskModel(p)
    t_new = per_call(lambda: tm.terms(x, xd), reps)
    t_old = per_call(lambda: old.terms(x, xd), reps // 4)
    smc = SlidingModeController(p, SMCGains(gamma=15.0, eta=2.0, beta=30.0, eps=8.0, boundary=0.02))
    st = TaskState(x=x, xd=xd)
    ref = ReferenceSample(x=x + 0.01, xd=xd, xdd=np.zeros(3))
    t_ctrl = per_call(lambda: smc.compute(0.0, st, ref), reps)
    m = builder.build(p, visual=False)
    d = mujoco.MjData(m)
    q = core.fill(core.model(p), x, xd, task=True, what=core.POSE)
    state.set_state(m, d, q.q, q.S, params=p)
    t_step = per_call(lambda: mujoco.mj_step(m, d), reps)
    mc = core.model(p)
    t_fill = per_call(lambda: core.fill(mc, x, xd, task=True), reps)
    t_fill_np = per_call(lambda: core.fill(mc, x, xd, task=True, backend="numpy"), reps // 20)
    integ = mujoco.mjtIntegrator(m.opt.integrator).name.replace("mjINT_", "")
    us = 1e6
    return [
        Line(
            "controller_terms",
            t_new / t_old,
            f"{t_new * us:.1f} us/call",
            f"{t_old * us:.1f} us/call (old scalar TaskModel)",
            "TaskModel.terms, one state",
        ),
        Line(
            "controller_eval",
            t_ctrl / t_step,
            f"{t_ctrl * us:.1f} us/call",
            f"{t_step * us:.1f} us/mj_step ({integ}, dt {m.opt.timestep:g} s)",
            "SlidingModeController.compute, one state; goal ratio <= 0.34 (~15 us vs ~44 us)",
        ),
        Line(
            "single_state_numpy",
            t_fill_np / t_fill,
            f"{t_fill_np * us:.1f} us (numpy path)",
            f"{t_fill * us:.1f} us (numba)",
            "core.fill, one state",
        ),
    ]


def _fresh_process_time(code: str, env: dict[str, str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-c", code], env=env, check=True, cwd=ROOT, stdout=subprocess.DEVNULL
    )
    return time.perf_counter() - t0


def bench_cold_start() -> list[Line]:
    code = (
        "from rps3_mj import Params; from rps3_mj.model import core; "
        "core.fill(core.model(Params()), [0.0, 0.0, 0.5], task=True)"
    )
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        t_import = _fresh_process_time("import rps3_mj", env)
        t_compile = _fresh_process_time(code, env)
        t_reload = _fresh_process_time(code, env)
    return [
        Line(
            "numba_cold_start",
            t_compile / t_import,
            f"{t_compile:.2f} s first call (compile)",
            f"{t_import:.2f} s import rps3_mj",
            "fresh process, empty numba cache",
        ),
        Line(
            "numba_cached_start",
            t_reload / t_import,
            f"{t_reload:.2f} s first call (cache)",
            f"{t_import:.2f} s import rps3_mj",
            "fresh process, numba cache filled",
        ),
    ]


def measure(n: int = 100_000, quick: bool = False) -> list[Line]:
    """All lines (see the module docstring); ``quick`` uses 10,000 states and fewer repeats."""
    if quick:
        n = min(n, 10_000)
    return bench_batched(n) + bench_single(quick) + bench_cold_start()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000, help="states of the batched line")
    ap.add_argument("--quick", action="store_true", help="10,000 states, fewer repeats")
    args = ap.parse_args(argv)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines = measure(args.n, args.quick)
    print(f"load average {load:.2f} on {os.cpu_count()} cores (timings are noisy)")
    for line in lines:
        print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
