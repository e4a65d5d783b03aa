"""Speed of the project against its references, measured in one run (issue 11).

Every line is measured against its reference IN THE SAME RUN (the machine is shared, timings
are noisy: the load average is printed with the results) and the summary is printed last as

    name: ratio (project X, reference Y)

* ``closed_loop``: the 10 s SMC ``nominal`` run, B = 1, on the MuJoCo plant (pose sensor) vs
  raw ``mj_step`` of the same model (its integrator and dt are named on the line) for the same
  number of steps, replaying the forces of the closed-loop run open loop. Goal <= 1.5.
* ``custom_law``: the example user law (``docs/examples/pd_gravity.py``) compiled in the loop
  vs the built-in SMC, the same run on MuJoCo (goal <= 1.2); ``custom_law_python`` the same
  law as a Python object in the general loop vs compiled.
* ``effects``: the same run on MuJoCo with every implementation effect on (delay, actuator
  lag, force-rate limit, encoder resolution, pose and rate noise) vs the default run, both
  the compiled loop (``rps3_mj.sim.period``). Goal <= 1.3.
* ``closed_loop_kernel``: cold compile vs cached load (s) of the one control period's numba
  kernel (``rps3_mj.sim.period``) on the MuJoCo plant, each in a fresh process.
* ``closed_loop_batch``: B runs (default 64, initial off-track varied per run) on the MuJoCo
  plant vs B x the raw ``mj_step`` time / the thread count. Goal <= 1.2.
  ``closed_loop_threads``: the same batch on 1 vs 2 threads (the ratio is the speed-up;
  goal >= 1.7).
* ``analytic_batch``: N closed-loop 10 s runs (default 1,000) of the analytic plant, the
  controller's model perturbed per run (R, r, m_p, I by +-10 %), SMC, dt = control_dt, as one
  ``simulate_batch`` call (the compiled analytic loop on the numba backend) after a short
  warm-up call (numba's cache load); reference: the goal of 10 s wall. Also prints runs/s, us
  per run-step, the CPU time (less load-dependent than the wall time on a shared machine) and
  the feasibility-screen time; ``--analytic-repeat N`` takes the best of N.
* ``analytic_kernel``: cold compile vs cached load (s) of the compiled analytic loop's numba
  kernel (``rps3_mj.sim.analytic_rollout``), each in a fresh process.
* ``batched_dynamics``: ``validate/bench_dynamics.py``'s ``measure()`` (skipped if absent).
* ``simulate_cli``: the bare ``rps3 simulate`` end to end (a subprocess, best of two: the first
  fills numba's cache if it is empty); reference: goal 5 s.
* ``cold_start``: the bare ``rps3 simulate`` end to end with an empty numba cache (a fresh
  install's first run: every kernel compiled) vs the same command warm (the cache it filled),
  each a fresh process with ``NUMBA_CACHE_DIR`` pointing at one new temporary folder; the
  warm figure is the best of two runs. Goal: ratio <= 2.5.
* ``paper_figures``: the full ``validate/paper_figures.py --plant both`` run; reference: goal
  60 s.
* ``render``: frames/s at 640x480 of ``rps3_mj.outputs.video.render_video`` including the
  H.264 encoding; the ratio is reference (goal 60 frames/s) time per frame over ours... i.e.
  ``goal fps / measured fps`` (<= 1 meets the goal).
* ``report``: ``rps3 report`` from a fresh ``git clone`` of the last commit; reference: goal 60 s.

Without the batch API (``rps3_mj.sim.batch``, before issue 11) the batch lines run the runs one
by one on a subset and extrapolate (marked ``extrapolated``). ``--profile`` adds a cProfile
summary of a B = 1 MuJoCo closed-loop run and, for the compiled MuJoCo loop, where its
control period goes (raw mj_step, the MuJoCo state read, the control law, the rest). Never imported by the tests (no timing assertions).

Usage: ``python validate/bench.py [--only closed_loop,analytic_batch,...] [--quick]
[--analytic-runs 1000] [--batch 64] [--batch-duration 2] [--profile]``
"""

from __future__ import annotations

import argparse
import cProfile
import importlib.util
import io
import os
import pstats
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
from benchlib import Line

ROOT = Path(__file__).resolve().parent.parent
LINES = (
    "closed_loop",
    "custom_law",
    "effects",
    "closed_loop_kernel",
    "closed_loop_batch",
    "analytic_batch",
    "analytic_kernel",
    "batched_dynamics",
    "simulate_cli",
    "cold_start",
    "paper_figures",
    "render",
    "report",
)


def _load_script(name: str, path: Path):
    """Import a sibling script as a module (registered, so its dataclasses work)."""
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def _load() -> str:
    a, b, c = os.getloadavg()
    return f"load {a:.2f} {b:.2f} {c:.2f} on {os.cpu_count()} cores"


def _batch_api():
    """``rps3_mj.sim.batch.simulate_batch`` or None (before issue 11)."""
    try:
        from rps3_mj.sim.batch import simulate_batch
    except ImportError:
        return None
    return simulate_batch


def _raw_mj_step(
    model,
    p,
    x0: np.ndarray,
    forces: np.ndarray,
    n_sub: int = 1,
    clock: Callable[[], float] = time.perf_counter,
) -> float:
    """Seconds (of ``clock``) for raw ``mj_step`` replaying ``forces`` (one row per control
    step)."""
    import mujoco

    from rps3_mj.mj.state import set_state
    from rps3_mj.model import kinematics as kin

    data = mujoco.MjData(model)
    q = kin.full_pose(x0, p)
    set_state(model, data, q, np.zeros(3), params=p)
    ctrl = data.ctrl
    step = mujoco.mj_step
    t0 = clock()
    for F in forces:
        ctrl[:] = F
        for _ in range(n_sub):
            step(model, data)
    return clock() - t0


def _mj_model(p, dt: float):
    from rps3_mj.mj import builder

    m = builder.build(p, visual=False)
    m.opt.timestep = dt
    return m


def _integrator_name(model) -> str:
    import mujoco

    return mujoco.mjtIntegrator(int(model.opt.integrator)).name.replace("mjINT_", "")


# ----------------------------------------------------------------------------------------------
# lines
# ----------------------------------------------------------------------------------------------
def bench_closed_loop(duration: float, repeat: int = 2) -> list[Line]:
    from rps3_mj.sim.loop import run_scenario
    from rps3_mj.studies import scenarios

    sc = scenarios.get("nominal")
    model = _mj_model(sc.plant_params, sc.dt)
    run_scenario(sc, "smc", plant="mujoco", duration=0.05, mj_model=model)  # warm up
    proj = proj_cpu = float("inf")
    for _ in range(repeat):  # best of `repeat` (shared machine)
        t0, c0 = time.perf_counter(), time.process_time()
        res = run_scenario(sc, "smc", plant="mujoco", duration=duration, mj_model=model)
        proj = min(proj, time.perf_counter() - t0)
        proj_cpu = min(proj_cpu, time.process_time() - c0)
    steps = len(res) - 1
    n_sub = round(sc.control_dt / sc.dt)
    raw = min(
        _raw_mj_step(model, sc.plant_params, sc.x0, res.F[:-1], n_sub) for _ in range(repeat + 1)
    )
    raw_cpu = min(
        _raw_mj_step(model, sc.plant_params, sc.x0, res.F[:-1], n_sub, clock=time.process_time)
        for _ in range(repeat + 1)
    )
    name = f"{_integrator_name(model)}, dt {sc.dt * 1e3:g} ms"
    return [
        Line(
            "closed_loop",
            proj / raw,
            f"{proj:.2f} s = {proj / steps * 1e6:.0f} us/step",
            f"raw mj_step {raw:.2f} s = {raw / (steps * n_sub) * 1e6:.0f} us/step",
            f"{duration:g} s SMC nominal, {steps} control steps, {name}, best of "
            f"{repeat}, {_loop_name()}; in CPU time {proj_cpu / raw_cpu:.2f}x "
            f"({proj_cpu:.2f} s vs {raw_cpu:.2f} s)",
        )
    ]


def bench_custom_law(duration: float, repeat: int = 2) -> list[Line]:
    """The example user law (``docs/examples/pd_gravity.py``) in the compiled loop on MuJoCo vs
    the built-in SMC, same horizon (goal <= 1.2); and the same law as a Python controller
    object in the general loop vs compiled (a shorter run, same per-step comparison)."""
    from rps3_mj.control.law import CompiledLaw
    from rps3_mj.sim.batch import simulate_batch
    from rps3_mj.studies import scenarios

    example = _load_script("pd_gravity_example", ROOT / "docs" / "examples" / "pd_gravity.py")
    sc = scenarios.get("nominal")
    kw = dict(x0=sc.x0, plant_params=sc.plant_params, plant="mujoco")

    def user() -> CompiledLaw:
        return CompiledLaw(example.pd_gravity, sc.controller_params, [20000.0, 1600.0])

    def best(make, d: float, loop: str = "auto") -> float:
        simulate_batch(make(), sc.reference, duration=0.05, loop=loop, **kw)  # compile / warm
        t = float("inf")
        for _ in range(repeat):
            t0 = time.perf_counter()
            simulate_batch(make(), sc.reference, duration=d, loop=loop, **kw)
            t = min(t, time.perf_counter() - t0)
        return t

    t_user, t_smc = best(user, duration), best(lambda: sc.controller("smc"), duration)
    short = min(duration, 1.0)
    t_py, t_c = best(user, short, "general"), best(user, short)
    return [
        Line(
            "custom_law",
            t_user / t_smc,
            f"pd_gravity compiled {t_user:.2f} s",
            f"built-in SMC {t_smc:.2f} s",
            f"{duration:g} s nominal on MuJoCo, best of {repeat}; goal <= 1.2",
        ),
        Line(
            "custom_law_python",
            t_py / t_c,
            f"as a Python object (general loop) {t_py:.2f} s",
            f"compiled {t_c:.2f} s",
            f"pd_gravity, {short:g} s nominal on MuJoCo, best of {repeat}",
        ),
    ]


def bench_effects(duration: float, repeat: int = 2) -> list[Line]:
    """A MuJoCo closed loop with every implementation effect on (delay, actuator lag,
    force-rate limit, encoder resolution, pose and rate noise; control period = plant step)
    vs the default run, same controller and horizon, best of ``repeat`` each (goal <= 1.3)."""
    from rps3_mj.sim.batch import simulate_batch
    from rps3_mj.sim.effects import Implementation
    from rps3_mj.studies import scenarios

    sc = scenarios.get("nominal")
    every = Implementation(
        delay=0.003,
        actuator_bandwidth=50.0,
        force_rate_limit=1e6,
        encoder_resolution=1e-6,
        pose_noise=1e-5,
        rate_noise=1e-4,
        seed=1,
    )
    kw = dict(x0=sc.x0, plant_params=sc.plant_params, plant="mujoco")
    times = {}
    for name, impl in (("default", None), ("effects", every)):
        simulate_batch(sc.controller("smc"), sc.reference, duration=0.05, implementation=impl, **kw)
        best = float("inf")
        for _ in range(repeat):
            t0 = time.perf_counter()
            r = simulate_batch(
                sc.controller("smc"), sc.reference, duration=duration, implementation=impl, **kw
            )
            best = min(best, time.perf_counter() - t0)
        times[name] = (best, str(r.status[0]))
    (t_e, st_e), (t_d, st_d) = times["effects"], times["default"]
    return [
        Line(
            "effects",
            t_e / t_d,
            f"all effects {t_e:.2f} s ({st_e})",
            f"default {t_d:.2f} s ({st_d})",
            f"{duration:g} s SMC nominal on MuJoCo, best of {repeat}: delay 3 ms, 50 Hz "
            "actuators, 1e6 N/s, 1 um encoders, pose/rate noise; goal <= 1.3",
        )
    ]


def _loop_name() -> str:
    """Which closed loop the MuJoCo lines run (the compiled one when it applies)."""
    try:
        from rps3_mj.sim import mujoco_rollout
    except ImportError:
        return "general loop"
    return "compiled MuJoCo loop" if mujoco_rollout.available() else "general loop"


_KERNEL_PROBE = """
import time
from rps3_mj.sim import mujoco_rollout
from rps3_mj.sim.batch import simulate_batch
from rps3_mj.studies import scenarios
sc = scenarios.get("nominal")
kw = dict(x0=sc.x0, duration=0.002, plant_params=sc.plant_params, plant="mujoco")
simulate_batch(sc.controller("smc"), sc.reference, loop="general", **kw)  # the rest warm
t0 = time.perf_counter()
simulate_batch(sc.controller("smc"), sc.reference, **kw)
t1 = time.perf_counter()
simulate_batch(sc.controller("smc"), sc.reference, **kw)
t2 = time.perf_counter()
print((t1 - t0) - (t2 - t1))
"""


def _probe_three_caches(probe: str, module: str) -> list[list[float]]:
    """The numbers ``probe`` (Python source) prints on its last line, in three fresh
    processes sharing one temporary numba cache: (1) nothing cached, (2) only the cache
    entries of ``module`` (a file stem, e.g. ``"mujoco_rollout"``) deleted, (3) all cached."""
    times = []
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for k in range(3):
            if k == 1:
                for f in Path(cache).rglob(f"{module}.*"):
                    f.unlink()
            out = subprocess.run(
                [sys.executable, "-c", probe], env=env, check=True, capture_output=True, text=True
            )
            times.append([float(v) for v in out.stdout.strip().splitlines()[-1].split()])
    return times


def bench_closed_loop_kernel() -> list[Line]:
    """Compile and load times of the compiled MuJoCo loop's numba kernel, each the first
    fast-loop call minus the second in a fresh process sharing one temporary numba cache:
    (1) nothing cached (a fresh machine: the general loop's warm-up compiles the control law
    first, which the kernel then reuses), (2) the kernel's own cache entry deleted, everything
    else cached (a changed mujoco_rollout.py), (3) everything cached."""
    from rps3_mj.sim import mujoco_rollout

    if not mujoco_rollout.available():
        return [
            Line(
                "closed_loop_kernel",
                float("nan"),
                "skipped",
                "-",
                "compiled MuJoCo loop unavailable here",
            )
        ]
    (fresh,), (own,), (cached,) = _probe_three_caches(_KERNEL_PROBE, "period")
    return [
        Line(
            "closed_loop_kernel",
            cached / own,
            f"cached load {cached:.2f} s",
            f"cold compile {own:.1f} s",
            f"numba kernel of the one control period (rps3_mj.sim.period) on the MuJoCo "
            f"plant, first call minus second; "
            f"on a fresh machine (nothing cached) {fresh:.1f} s more than the general "
            f"loop's own compile",
        )
    ]


def _batch_inputs(B: int):
    from rps3_mj.studies import scenarios

    sc = scenarios.get("nominal")
    rng = np.random.default_rng(11)
    x0 = sc.x0 + rng.uniform(-1.0, 1.0, (B, 3)) * np.array([0.02, 0.02, 0.01])
    return sc, x0


def bench_closed_loop_batch(B: int, duration: float, threads: int, rounds: int = 3) -> list[Line]:
    from rps3_mj.sim.loop import simulate

    sc, x0 = _batch_inputs(B)
    model = _mj_model(sc.plant_params, sc.dt)
    ctrl = sc.controller("smc")
    kw = dict(
        duration=duration,
        plant_params=sc.plant_params,
        plant="mujoco",
        dt=sc.dt,
        control_dt=sc.control_dt,
        force_limit=sc.force_limit,
    )
    steps = round(duration / sc.control_dt)
    n_sub = round(sc.control_dt / sc.dt)
    batch = _batch_api()
    out: list[Line] = []
    if batch is None:  # before the batch API: one by one on a subset, extrapolated
        n = min(B, 4)
        t0 = time.perf_counter()
        forces = []
        for i in range(n):
            r = simulate(ctrl, sc.reference, x0=x0[i], mj_model=model, **kw)
            forces.append(r.F[:-1])
        proj = (time.perf_counter() - t0) * B / n
        raw = (
            sum(_raw_mj_step(model, sc.plant_params, x0[i], forces[i], n_sub) for i in range(n))
            * B
            / n
        )
        out.append(
            Line(
                "closed_loop_batch",
                proj / raw,
                f"{proj:.2f} s one by one",
                f"{B} x raw mj_step {raw:.2f} s / 1 thread",
                f"B = {B}, {duration:g} s each, extrapolated from {n} runs",
            )
        )
        out.append(
            Line(
                "closed_loop_threads", 1.0, "no threads", "1 thread", "no batch API: 1 thread only"
            )
        )
        return out
    # interleaved rounds (the shared machine's load changes within seconds): each round
    # times the batch on every thread count, raw mj_step of n_raw runs one after the other,
    # and raw mj_step of nt runs on nt threads; the best of each over the rounds counts
    res = batch(
        [ctrl] * min(B, 4), sc.reference, x0=x0[: min(B, 4)], mj_model=model, record=("F",), **kw
    )  # warm (compiled kernel loaded)
    F = res.arrays["F"]
    n_raw = min(B, 8)
    counts = sorted({1, threads})
    nt = max(counts)
    times = {c: float("inf") for c in counts}
    cpu = {c: float("inf") for c in counts}  # process CPU time of the same calls
    raw1 = raw_par = raw_ser = raw_cpu = float("inf")
    from concurrent.futures import ThreadPoolExecutor

    def one(i: int) -> float:
        return _raw_mj_step(model, sc.plant_params, x0[i], F[i % F.shape[0], :steps], n_sub)

    with ThreadPoolExecutor(nt) as pool:
        for _ in range(rounds):
            for c in counts:
                t0, c0 = time.perf_counter(), time.process_time()
                res = batch(
                    [ctrl] * B, sc.reference, x0=x0, mj_model=model, threads=c, record=("F",), **kw
                )
                times[c] = min(times[c], time.perf_counter() - t0)
                cpu[c] = min(cpu[c], time.process_time() - c0)
            c0 = time.process_time()
            raw1 = min(raw1, sum(one(i) for i in range(n_raw)))
            raw_cpu = min(raw_cpu, time.process_time() - c0)
            t0 = time.perf_counter()
            list(pool.map(one, range(nt)))
            raw_par = min(raw_par, time.perf_counter() - t0)
            raw_ser = min(raw_ser, sum(one(i) for i in range(nt)))
    raw = raw1 * B / n_raw
    out.append(
        Line(
            "closed_loop_batch",
            times[nt] / (raw / nt),
            f"{times[nt]:.2f} s on {nt} threads",
            f"{B} x raw mj_step {raw:.2f} s / {nt} threads = {raw / nt:.2f} s",
            f"B = {B}, {duration:g} s each, {np.count_nonzero(res.ok)} ok, "
            f"{_loop_name()}, best of {rounds} interleaved rounds; in CPU time "
            f"{cpu[nt] / (raw_cpu * B / n_raw):.2f}x ({cpu[nt]:.2f} s vs "
            f"{raw_cpu * B / n_raw:.2f} s)",
        )
    )
    if nt > 1:
        out.append(
            Line(
                "closed_loop_threads",
                times[1] / times[nt],
                f"{nt} threads {times[nt]:.2f} s",
                f"1 thread {times[1]:.2f} s",
                f"speed-up, goal >= 1.7; raw mj_step on {nt} vs 1 threads in the same "
                f"rounds: {raw_ser / raw_par:.2f}x (what the shared machine gives); "
                f"CPU time {cpu[1]:.2f} s on 1 thread, {cpu[nt]:.2f} s on {nt} (equal: "
                f"the threads add no work and wait for no lock; the wall speed-up "
                f"then needs {nt} free cores)",
            )
        )
    return out


def _perturbed_controllers(n: int, seed: int = 12):
    from rps3_mj.control.controllers import SlidingModeController
    from rps3_mj.studies import scenarios

    sc = scenarios.get("nominal")
    p = sc.plant_params
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        f = 1.0 + rng.uniform(-0.1, 0.1, 6)
        ixx, iyy = p.Ixx * f[3], p.Iyy * f[4]
        believed = p.replace(
            R=p.R * f[0],
            r=p.r * f[1],
            m_p=p.m_p * f[2],
            Ixx=ixx,
            Iyy=iyy,
            Izz=min(p.Izz * f[5], ixx + iyy),
        )  # triangle inequality
        out.append(SlidingModeController(believed, sc.smc_gains))
    return sc, out


def bench_analytic_batch(n_runs: int, duration: float, repeat: int = 1) -> list[Line]:
    """The 1,000-run analytic batch (best of ``repeat``), with its CPU time (the machine is
    shared: wall time is the load's, CPU time less so) and the loop that ran it."""
    from rps3_mj.sim.loop import simulate

    sc, ctrls = _perturbed_controllers(n_runs)
    kw = dict(
        duration=duration,
        plant_params=sc.plant_params,
        plant="analytic",
        dt=sc.dt,
        control_dt=sc.control_dt,
        force_limit=sc.force_limit,
    )
    steps = round(duration / sc.control_dt)
    batch = _batch_api()
    goal = 10.0 * duration / 10.0 * n_runs / 1000.0
    if batch is None:
        n = min(n_runs, 2)
        t0 = time.perf_counter()
        for c in ctrls[:n]:
            simulate(c, sc.reference, x0=sc.x0, **kw)
        wall = (time.perf_counter() - t0) * n_runs / n
        note = f"extrapolated from {n} runs one by one"
        ok = n_runs
    else:
        batch(ctrls[:2], sc.reference, x0=sc.x0, record=("e",), **dict(kw, duration=0.01))
        wall = cpu = checks = float("inf")
        for _ in range(max(1, repeat)):
            t0, c0 = time.perf_counter(), time.process_time()
            res = batch(ctrls, sc.reference, x0=sc.x0, record=("e",), **kw)
            w = time.perf_counter() - t0
            if w < wall:
                wall, cpu, checks = w, time.process_time() - c0, res.check_time_s
        ok = int(np.count_nonzero(res.ok))
        note = (
            f"one batch ({_analytic_loop_name()}; cpu {cpu:.1f} s = "
            f"{cpu / (n_runs * steps) * 1e6:.2f} us/run-step over all threads), of which "
            f"~{checks:.1f} s the feasibility checks ({n_runs} distinct controller "
            f"geometries, one batched screen), best of {max(1, repeat)}"
        )
    return [
        Line(
            "analytic_batch",
            wall / goal,
            f"{wall:.1f} s wall",
            f"goal {goal:.3g} s",
            f"{n_runs} runs x {duration:g} s, {n_runs / wall:.1f} runs/s, "
            f"{wall / (n_runs * steps) * 1e6:.2f} us/run-step, {ok} ok, {note}",
        )
    ]


def _analytic_loop_name() -> str:
    try:
        from rps3_mj.sim import analytic_rollout  # noqa: F401
    except ImportError:
        return "general loop"
    from rps3_mj.model import core

    return (
        "compiled analytic loop, rps3_mj.sim.analytic_rollout"
        if core.active_backend() == "numba"
        else "general loop"
    )


_ANALYTIC_PROBE = """
import time
from rps3_mj.sim.batch import simulate_batch
from rps3_mj.studies import scenarios
sc = scenarios.get("nominal")
kw = dict(x0=sc.x0, duration=0.002, plant_params=sc.plant_params, plant="analytic")
c = [sc.controller("smc"), sc.controller("fl")]
t0 = time.perf_counter()
simulate_batch(c, sc.reference, loop="general", **kw)   # core, control law, screen kernels
t1 = time.perf_counter()
simulate_batch(c, sc.reference, **kw)
t2 = time.perf_counter()
simulate_batch(c, sc.reference, **kw)
t3 = time.perf_counter()
print(t1 - t0, (t2 - t1) - (t3 - t2))
"""


def bench_analytic_kernel() -> list[Line]:
    """Compile and load times of the compiled analytic loop's numba kernel
    (``rps3_mj.sim.analytic_rollout``), each the first compiled call minus the second in a
    fresh process sharing one temporary numba cache: (1) nothing cached (a fresh machine;
    the general-loop warm-up before it compiles the core, the control law and the
    feasibility screen, also reported), (2) the kernel's own cache entry deleted, (3)
    everything cached."""
    from rps3_mj.model import core

    if core.active_backend() != "numba":
        return [Line("analytic_kernel", float("nan"), "skipped", "-", "numba backend off")]
    (warm0, fresh), (_, own), (warm2, cached) = _probe_three_caches(_ANALYTIC_PROBE, "period")
    return [
        Line(
            "analytic_kernel",
            cached / own,
            f"cached load {cached:.2f} s",
            f"cold compile {own:.1f} s",
            f"numba kernel of the one control period (rps3_mj.sim.period) on the analytic "
            f"plant, first call minus second; "
            f"on a fresh machine {fresh:.1f} s, after {warm0:.1f} s for the general "
            f"loop's first call (core, control law, feasibility screen; {warm2:.2f} s "
            f"cached)",
        )
    ]


def bench_batched_dynamics() -> list[Line]:
    path = ROOT / "validate" / "bench_dynamics.py"
    if not path.is_file():
        return [
            Line(
                "batched_dynamics",
                float("nan"),
                "skipped",
                "-",
                "validate/bench_dynamics.py is absent",
            )
        ]
    mod = _load_script("bench_dynamics", path)
    if not hasattr(mod, "measure"):
        return [
            Line(
                "batched_dynamics",
                float("nan"),
                "skipped",
                "-",
                "validate/bench_dynamics.py has no measure()",
            )
        ]
    out = mod.measure()
    lines = []
    for item in out if isinstance(out, (list, tuple)) else [out]:
        if isinstance(item, Line):
            lines.append(item)
        elif isinstance(item, str):
            lines.append(Line("batched_dynamics", float("nan"), item, "-"))
        else:  # anything printable with name/ratio/project/reference
            lines.append(
                Line(
                    getattr(item, "name", "batched_dynamics"),
                    float(getattr(item, "ratio", float("nan"))),
                    str(getattr(item, "project", item)),
                    str(getattr(item, "reference", "-")),
                    str(getattr(item, "note", "")),
                )
            )
    return lines


def _timed_subprocess(cmd: Sequence[str], cwd: Path) -> float:
    env = dict(os.environ)
    t0 = time.perf_counter()
    subprocess.run(
        list(cmd),
        cwd=cwd,
        env=env,
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    return time.perf_counter() - t0


def bench_simulate_cli() -> list[Line]:
    """The bare ``rps3 simulate`` as a user runs it again: best of two fresh processes (the
    first fills numba's cache when it is empty, e.g. on a fresh checkout: that run is the
    ``cold_start`` line's subject, not this one's)."""
    with tempfile.TemporaryDirectory() as tmp:

        def once(k: int) -> float:
            code = (
                "import sys; from rps3_mj.cli import main; "
                f"sys.exit(main(['simulate', '--out', {str(Path(tmp) / f'out{k}')!r}]))"
            )
            return _timed_subprocess([sys.executable, "-c", code], Path(tmp))

        wall = min(once(0), once(1))
    return [
        Line(
            "simulate_cli",
            wall / 5.0,
            f"{wall:.1f} s",
            "goal 5 s",
            "rps3 simulate (nominal, SMC + FL, MuJoCo, 10 s) end to end, best of 2",
        )
    ]


def bench_cold_start() -> list[Line]:
    """Cold (empty numba cache) vs warm ``rps3 simulate``, fresh processes, one run."""
    with tempfile.TemporaryDirectory() as tmp:
        cache = Path(tmp) / "numba_cache"
        cache.mkdir()
        env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))

        def once(k: int) -> float:
            code = (
                "import sys; from rps3_mj.cli import main; "
                f"sys.exit(main(['simulate', '--out', {str(Path(tmp) / f'out{k}')!r}]))"
            )
            t0 = time.perf_counter()
            subprocess.run(
                [sys.executable, "-c", code],
                cwd=tmp,
                env=env,
                check=True,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            return time.perf_counter() - t0

        cold = once(0)
        warm = min(once(1), once(2))
    return [
        Line(
            "cold_start",
            cold / warm,
            f"cold {cold:.1f} s",
            f"warm {warm:.1f} s",
            "rps3 simulate (nominal, SMC + FL, MuJoCo, 10 s), empty numba cache vs the "
            "cache it filled, fresh processes; goal <= 2.5",
        )
    ]


def bench_paper_figures(quick: bool) -> list[Line]:
    args = ["--plant", "both"] + (["--quick"] if quick else [])
    with tempfile.TemporaryDirectory() as tmp:
        wall = _timed_subprocess(
            [
                sys.executable,
                str(ROOT / "validate" / "paper_figures.py"),
                "--out",
                str(Path(tmp) / "figs"),
                *args,
            ],
            Path(tmp),
        )
    goal = 60.0
    return [
        Line(
            "paper_figures",
            wall / goal,
            f"{wall:.1f} s",
            f"goal {goal:.0f} s",
            "validate/paper_figures.py " + " ".join(args),
        )
    ]


def bench_report() -> list[Line]:
    """``rps3 report`` from a fresh clone of this checkout's last commit (no __pycache__,
    no numba cache, the committed docs/), one run."""
    with tempfile.TemporaryDirectory() as tmp:
        clone = Path(tmp) / "clone"
        subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
        code = (
            "import sys; from rps3_mj.cli import main; "
            f"sys.exit(main(['report', '--out', {str(Path(tmp) / 'report.html')!r}]))"
        )
        env = dict(os.environ, PYTHONPATH=str(clone))
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-c", code],
            cwd=tmp,
            env=env,
            check=True,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        wall = time.perf_counter() - t0
    goal = 60.0
    return [
        Line(
            "report",
            wall / goal,
            f"{wall:.1f} s",
            f"goal {goal:.0f} s",
            "rps3 report (the committed docs/) from a fresh clone",
        )
    ]


def bench_render(seconds: float = 2.0) -> list[Line]:
    from rps3_mj.outputs import video as render

    mod = _load_script("bench_render", ROOT / "validate" / "bench_render.py")
    ep = mod.synthetic_episode(seconds)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        stats = render.render_video(ep, Path(tmp) / "bench.mp4", size=(640, 480))
        wall = time.perf_counter() - t0
    fps = stats.frames / wall
    return [
        Line(
            "render",
            60.0 / fps,
            f"{fps:.1f} frames/s",
            "goal 60 frames/s",
            f"640x480, {stats.frames} frames incl. encoding, {stats.backend}",
        )
    ]


def profile_closed_loop(duration: float, top: int = 14) -> str:
    from rps3_mj.sim.loop import run_scenario
    from rps3_mj.studies import scenarios

    sc = scenarios.get("nominal")
    model = _mj_model(sc.plant_params, sc.dt)
    prof = cProfile.Profile()
    prof.enable()
    run_scenario(sc, "smc", plant="mujoco", duration=duration, mj_model=model)
    prof.disable()
    buf = io.StringIO()
    st = pstats.Stats(prof, stream=buf)
    st.sort_stats("tottime").print_stats(top)
    lines = [ln for ln in buf.getvalue().splitlines() if ln.strip()]
    keep = [ln for ln in lines if "ncalls" in ln or ln[:1].isspace() or ln[:1].isdigit()]
    return "\n".join(keep[-(top + 1) :])


def profile_mujoco_loop(duration: float) -> str:
    """Per control period of the compiled MuJoCo loop (B = 1, SMC nominal): the whole loop,
    its parts measured alone (raw mj_step; mj_kinematics + mj_comPos + mj_comVel +
    mj_objectVelocity through the bindings, so with their call overhead; the compiled
    control law), the per-run setup spread over the steps, and the rest (recording, checks,
    limits: the difference). All in process CPU time (the shared machine's load distorts wall
    times by 2x within seconds; CPU time counts only this process's execution)."""
    import mujoco

    from rps3_mj.control import law
    from rps3_mj.model import core
    from rps3_mj.sim.loop import run_scenario
    from rps3_mj.sim.plants import MujocoPlant
    from rps3_mj.studies import scenarios

    clock = time.process_time
    sc = scenarios.get("nominal")
    model = _mj_model(sc.plant_params, sc.dt)
    run_scenario(sc, "smc", plant="mujoco", duration=0.05, mj_model=model)  # warm up

    def wall(d: float) -> float:
        t_best = float("inf")
        for _ in range(3):
            t0 = clock()
            run_scenario(sc, "smc", plant="mujoco", duration=d, mj_model=model)
            t_best = min(t_best, clock() - t0)
        return t_best

    steps = round(duration / sc.control_dt)
    setup = wall(sc.control_dt)
    loop = (wall(duration) - setup) / steps
    res = run_scenario(sc, "smc", plant="mujoco", duration=duration, mj_model=model)
    raw = (
        min(_raw_mj_step(model, sc.plant_params, sc.x0, res.F[:-1], clock=clock) for _ in range(3))
        / steps
    )
    plant = MujocoPlant(sc.plant_params, sc.x0, np.zeros(3), dt=sc.dt, model=model)
    m, d, vel = plant.model, plant.data, np.zeros(6)
    body = mujoco.mjtObj.mjOBJ_BODY
    kin, cpos, cvel, ovel = (
        mujoco.mj_kinematics,
        mujoco.mj_comPos,
        mujoco.mj_comVel,
        mujoco.mj_objectVelocity,
    )
    pid = plant.index.platform

    def read() -> None:
        kin(m, d)
        cpos(m, d)
        cvel(m, d)
        ovel(m, d, body, pid, vel, 0)

    n = 50000
    t_read = float("inf")
    for _ in range(3):
        t0 = clock()
        for _ in range(n):
            read()
        t_read = min(t_read, (clock() - t0) / n)
    spec = sc.controller("smc").law_spec()
    meas = np.zeros((n, 4, 3))
    meas[:, 0] = sc.x0
    ref = sc.reference(np.zeros(1))
    refs = np.broadcast_to(np.stack([ref.x[0], ref.xd[0], ref.xdd[0]]), (n, 3, 3)).copy()
    cm = core.model(spec.model)
    flags = core.LEGS if cm.has_legs else 0
    gains = spec.gains.reshape(1, -1)
    law.evaluate(spec.function, meas[:10], refs[:10], gains, cm.kpar, flags=flags)  # compile
    t_law = float("inf")
    for _ in range(3):
        t0 = clock()
        law.evaluate(spec.function, meas, refs, gains, cm.kpar, flags=flags)
        t_law = min(t_law, (clock() - t0) / n)
    rest = loop - raw - t_read - t_law
    us = 1e6
    rows = [
        ("whole control period", loop),
        ("raw mj_step (RK4)", raw),
        ("state read (4 MuJoCo calls, via the bindings)", t_read),
        ("control law (smc_law via law.evaluate, compiled)", t_law),
        ("the rest (sample, limit, checks, per-block Python)", rest),
    ]
    text = [f"  {name:52s} {t * us:7.1f} us  {100 * t / loop:5.1f} %" for name, t in rows]
    text.append(
        f"  per-run setup (validation, feasibility, MjData, state) {setup * 1e3:.0f} ms "
        f"= {setup / steps * us:.1f} us/step over {duration:g} s"
    )
    return "\n".join(text)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--only", default=",".join(LINES), help=f"comma-separated subset of {', '.join(LINES)}"
    )
    ap.add_argument(
        "--quick",
        action="store_true",
        help="short runs (1 s closed loop, 100 analytic runs, B = 16, "
        "paper figures --quick); not the issue's numbers",
    )
    ap.add_argument("--duration", type=float, default=10.0, help="closed_loop run (s)")
    ap.add_argument("--batch", type=int, default=64, help="B of closed_loop_batch")
    ap.add_argument(
        "--batch-duration",
        type=float,
        default=2.0,
        help="simulated time per run of closed_loop_batch (s)",
    )
    ap.add_argument("--threads", type=int, default=2, help="threads of closed_loop_batch")
    ap.add_argument("--analytic-runs", type=int, default=1000)
    ap.add_argument("--analytic-duration", type=float, default=10.0)
    ap.add_argument(
        "--analytic-repeat", type=int, default=1, help="analytic_batch: best of this many batches"
    )
    ap.add_argument(
        "--profile",
        action="store_true",
        help="cProfile summary of a 2 s B = 1 MuJoCo closed-loop run",
    )
    args = ap.parse_args(argv)
    only = [s.strip() for s in args.only.split(",") if s.strip()]
    unknown = set(only) - set(LINES)
    if unknown:
        ap.error(f"unknown line(s) {sorted(unknown)}; known: {', '.join(LINES)}")
    if args.quick:
        args.duration, args.batch, args.analytic_runs = 1.0, 16, 100
        args.batch_duration, args.analytic_duration = 1.0, 2.0
    import rps3_mj

    print(f"rps3_mj from {Path(rps3_mj.__file__).parent}; {_load()}")
    jobs: dict[str, Callable[[], list[Line]]] = {
        "closed_loop": lambda: bench_closed_loop(args.duration),
        "custom_law": lambda: bench_custom_law(args.duration),
        "effects": lambda: bench_effects(args.duration),
        "closed_loop_kernel": bench_closed_loop_kernel,
        "closed_loop_batch": lambda: bench_closed_loop_batch(
            args.batch, args.batch_duration, args.threads
        ),
        "analytic_batch": lambda: bench_analytic_batch(
            args.analytic_runs, args.analytic_duration, args.analytic_repeat
        ),
        "analytic_kernel": bench_analytic_kernel,
        "batched_dynamics": bench_batched_dynamics,
        "simulate_cli": bench_simulate_cli,
        "cold_start": bench_cold_start,
        "paper_figures": lambda: bench_paper_figures(args.quick),
        "render": bench_render,
        "report": bench_report,
    }
    lines: list[Line] = []
    for name in LINES:
        if name not in only:
            continue
        t0 = time.perf_counter()
        try:
            got = jobs[name]()
        except Exception as exc:  # noqa: BLE001 - a broken line must not hide the others
            got = [Line(name, float("nan"), "failed", "-", f"{type(exc).__name__}: {exc}")]
        for ln in got:
            print(f"  {ln}   [{time.perf_counter() - t0:.0f} s, {_load()}]", flush=True)
        lines += got
    if args.profile:
        print("\nprofile of a 2 s B = 1 MuJoCo closed-loop SMC run (top by own time):")
        print(profile_closed_loop(2.0))
        if _loop_name() == "compiled MuJoCo loop":
            print(
                "\nwhere a control period of the compiled MuJoCo loop goes (B = 1, 2 s SMC, "
                "CPU time):"
            )
            print(profile_mujoco_loop(2.0))
    print(f"\nsummary ({_load()}):")
    for ln in lines:
        print(ln)
    return 0


if __name__ == "__main__":
    sys.exit(main())
