"""The compiled MuJoCo closed loop (rps3_mj.sim.mujoco_rollout) against the general loop of
simulate_batch (forced with ``loop="general"``), the reference implementation: same samples,
statuses, messages, divergence times, saturated counts and progress calls on a mixed batch;
the dispatch picks it exactly when it applies; B = 1 through simulate / run_scenario.

Why not bit-identical: the compiled state read takes phi, theta from libm's atan2, the general
loop from numpy's (SIMD) arctan2, which differ by one unit in the last place for a few percent
of the arguments (measured: 1 ULP at sample 64 of the nominal run). Everything else is the
same arithmetic in the same order (the MuJoCo state stays identical until then), so the runs
agree to rounding amplified by the loop: x and l to ~1e-15, the forces (gains ~1e3 N per rad)
to ~1e-13 of their size. Hence each field is compared to 1e-12 of its own scale.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rps3_mj import Params, SimulationDiverged
from rps3_mj.control.controllers import FeedbackLinearization, SlidingModeController
from rps3_mj.model import core
from rps3_mj.sim import mujoco_rollout
from rps3_mj.sim.batch import simulate_batch
from rps3_mj.sim.loop import run_scenario, simulate
from rps3_mj.sim.results import ARRAY_FIELDS
from rps3_mj.sim.scenario import Disturbance
from rps3_mj.studies import scenarios

NOM = scenarios.get("nominal")
UNC = Params.paper_uncertain()
# 5 N actuators cannot hold the 50 kg platform: it falls out of the stroke after ~0.1 s
STROKE = Params(l_min=0.40, l_max=0.70)

pytestmark = pytest.mark.skipif(
    not mujoco_rollout.available(), reason="numba backend or MuJoCo's shared library unavailable"
)


def _assert_same(fast, general) -> None:
    """Same statuses, messages, divergence times, sample and saturation counts; every
    recorded field within 1e-12 of its scale (module docstring)."""
    assert fast.status.tolist() == general.status.tolist()
    assert fast.errors == general.errors
    np.testing.assert_array_equal(fast.samples, general.samples)
    np.testing.assert_array_equal(fast.divergence_time, general.divergence_time)
    assert [m["saturated_samples"] for m in fast.metadata] == [
        m["saturated_samples"] for m in general.metadata
    ]
    assert [m["integrator"] for m in fast.metadata] == [m["integrator"] for m in general.metadata]
    assert set(fast.arrays) == set(general.arrays)
    for name, ref in general.arrays.items():
        got = fast.arrays[name]
        np.testing.assert_array_equal(np.isnan(got), np.isnan(ref), err_msg=name)
        scale = max(1.0, float(np.nanmax(np.abs(ref), initial=0.0)))
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12 * scale, err_msg=name)


def _mixed():
    """Six runs: FL and SMC (two switching functions), per-run controller models and gains,
    a step and a sine disturbance, a saturating force limit, and a run that falls out of its
    stroke (run 4)."""
    g = dataclasses.replace(NOM.smc_gains, eps=(9.0, 9.0, 12.0))
    gsig = dataclasses.replace(NOM.smc_gains, switching="sigmoid")
    ctrls = [
        NOM.controller("smc"),
        FeedbackLinearization(UNC, NOM.fl_gains),
        SlidingModeController(UNC, g),
        NOM.controller("fl"),
        NOM.controller("fl"),
        SlidingModeController(NOM.plant_params, gsig),
    ]
    x0 = np.array(
        [
            NOM.x0,
            NOM.x0 + [0.01, 0.0, 0.0],
            NOM.x0 - [0.0, 0.01, 0.01],
            NOM.x0,
            NOM.x0,
            NOM.x0 + [0.0, 0.02, 0.0],
        ]
    )
    dist = [
        Disturbance(),
        Disturbance("step", 100.0, 0.0, 0.05),
        Disturbance(),
        Disturbance("sine", 50.0, 2.0, 0.0),
        Disturbance(),
        Disturbance("step", 30.0),
    ]
    limits = [3000.0, None, 250.0, 3000.0, 5.0, None]
    plants = [
        NOM.plant_params,
        NOM.plant_params,
        NOM.plant_params,
        NOM.plant_params,
        STROKE,
        NOM.plant_params,
    ]
    return dict(
        controllers=ctrls,
        reference=NOM.reference,
        x0=x0,
        plant_params=plants,
        disturbance=dist,
        force_limit=limits,
    )


@pytest.mark.parametrize("threads", [1, 2])
def test_fast_loop_equals_general_loop_on_a_mixed_batch(threads: int) -> None:
    runs = _mixed()
    n = 121  # 0.24 s at control_dt 2 ms: 2 MuJoCo steps each
    noise = np.random.default_rng(5).normal(0.0, 1e-4, (6, n, 2, 3))
    kw = dict(
        duration=0.24,
        plant="mujoco",
        dt=1e-3,
        control_dt=2e-3,
        sensor_noise=noise,
        threads=threads,
        **runs,
    )
    calls: dict[str, list] = {"fast": [], "general": []}
    fast = simulate_batch(**kw, progress=lambda t, d: calls["fast"].append((t, d)))
    general = simulate_batch(
        **kw, loop="general", progress=lambda t, d: calls["general"].append((t, d))
    )
    # the batch exercises what it claims to
    assert fast.status.tolist() == ["ok"] * 4 + ["diverged", "ok"]
    assert "stroke" in fast.errors[4] or "slide range" in fast.errors[4]
    assert fast.metadata[2]["saturated_samples"] > 0
    assert np.abs(fast.arrays["disturbance"][1]).max() == 100.0
    assert np.isnan(fast.arrays["s"][1]).all() and np.isfinite(fast.arrays["s"][0]).all()
    _assert_same(fast, general)
    assert calls["fast"] == calls["general"] and len(calls["fast"]) == 120  # every period


def test_fast_loop_with_many_distinct_disturbances_and_few_fields() -> None:
    """Over 32 distinct disturbances the general loop evaluates them per step, the fast loop
    per block: the same values; ``record`` limits the fields in both."""
    B = 34
    dist = [Disturbance("sine", 10.0 + i, 1.0 + 0.1 * i, 0.0) for i in range(B)]
    kw = dict(
        controllers=NOM.controller("smc"),
        reference=NOM.reference,
        x0=NOM.x0,
        plant_params=NOM.plant_params,
        disturbance=dist,
        duration=0.03,
        plant="mujoco",
        record=("F", "disturbance", "loop_violation"),
        threads=2,
    )
    fast = simulate_batch(**kw)
    general = simulate_batch(**kw, loop="general")
    assert set(fast.arrays) == {"F", "disturbance", "loop_violation"}
    assert np.abs(fast.arrays["disturbance"][-1]).max() > 0.0
    _assert_same(fast, general)


def test_mujoco_warning_in_the_fast_loop(tmp_path, monkeypatch) -> None:
    """An absurd disturbance (1e30 N from t = 10 ms) makes MuJoCo warn (bad qacc) in the
    step: the counters compared after every mj_step end the run with the general loop's
    message and time."""
    monkeypatch.chdir(tmp_path)  # MuJoCo appends the warning to ./MUJOCO_LOG.TXT
    kw = dict(
        controllers=NOM.controller("fl"),
        reference=NOM.reference,
        x0=NOM.x0,
        plant_params=NOM.plant_params,
        duration=0.05,
        plant="mujoco",
        disturbance=Disturbance("step", 1e30, 0.0, 0.01),
    )
    fast = simulate_batch(**kw)
    general = simulate_batch(**kw, loop="general")
    assert fast.status[0] == "diverged" and "MuJoCo warning: mjWARN_" in fast.errors[0]
    _assert_same(fast, general)


def test_dispatch_uses_the_fast_loop_only_where_it_applies(monkeypatch) -> None:
    used: list[int] = []
    real = mujoco_rollout.run

    def spy(spec, out):
        used.append(spec.size)
        real(spec, out)

    monkeypatch.setattr(mujoco_rollout, "run", spy)
    kw = dict(reference=NOM.reference, x0=NOM.x0, plant_params=NOM.plant_params, duration=0.01)
    simulate_batch(NOM.controller("smc"), plant="mujoco", **kw)
    assert used == [1]
    simulate_batch([NOM.controller("smc"), NOM.controller("fl")], plant="mujoco", **kw)
    assert used == [1, 2]
    # not for: the general loop forced, the analytic plant, the encoders, a controller that
    # is not exactly FL / SMC (its compute may differ from law_forces), the numpy backend
    simulate_batch(NOM.controller("smc"), plant="mujoco", loop="general", **kw)
    simulate_batch(NOM.controller("smc"), plant="analytic", **kw)
    simulate_batch(NOM.controller("smc"), plant="mujoco", sensor="encoders", **kw)

    class Tweaked(SlidingModeController):
        def compute(self, t, state, reference):
            out = super().compute(t, state, reference)
            return dataclasses.replace(out, F=out.F + 1.0)

    tweaked = Tweaked(NOM.plant_params, NOM.smc_gains)
    r = simulate_batch(tweaked, plant="mujoco", **kw)
    ref = simulate_batch(NOM.controller("smc"), plant="mujoco", loop="general", **kw)
    with core.backend("numpy"):
        simulate_batch(NOM.controller("smc"), plant="mujoco", **kw)
    assert used == [1, 2]
    # the fallback really ran the subclass's law (1 N more on every leg)
    np.testing.assert_allclose(r.arrays["F"][0, 0], ref.arrays["F"][0, 0] + 1.0, atol=1e-9)
    with pytest.raises(ValueError, match="loop must be"):
        simulate_batch(NOM.controller("smc"), plant="mujoco", loop="fast", **kw)


def test_single_run_through_simulate_and_run_scenario() -> None:
    """B = 1: simulate / run_scenario (now the fast loop) give the Result of the general
    loop, and a diverging single run raises SimulationDiverged with its partial result."""
    res = run_scenario(NOM, "smc", plant="mujoco", duration=0.3)
    ref = simulate_batch(
        NOM.controller("smc"),
        NOM.reference,
        x0=NOM.x0,
        xd0=NOM.xd0,
        duration=0.3,
        plant_params=NOM.plant_params,
        plant="mujoco",
        disturbance=NOM.disturbance,
        force_limit=NOM.force_limit,
        loop="general",
    )[0]
    assert len(res) == len(ref) == 301
    for name in ARRAY_FIELDS:
        a, b = getattr(res, name), getattr(ref, name)
        scale = max(1.0, float(np.nanmax(np.abs(b))))
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * scale, err_msg=name)
    kw = dict(x0=NOM.x0, duration=0.3, plant_params=STROKE, plant="mujoco", force_limit=5.0)
    with pytest.raises(SimulationDiverged) as fast:
        simulate(NOM.controller("fl"), NOM.reference, **kw)
    general = simulate_batch(NOM.controller("fl"), NOM.reference, loop="general", **kw)
    assert str(fast.value) == general.errors[0]
    assert fast.value.time == general.divergence_time[0]
    assert len(fast.value.result) == general.samples[0]


def test_kernel_loads_from_numba_cache_in_a_new_process() -> None:
    """The kernel is compiled once per source change, not once per process: numba keys its
    cache on the pickled closure values, so the kernel closes over nothing but the digest of
    its sources and plain module-level functions (the law, the plant's four: they pickle by
    name; a numba type or dispatcher there pickles with a per-process code: a miss every
    time), and a second process loads the entry the first (this one) saved."""
    import inspect
    import subprocess
    import sys

    from rps3_mj.control.law import smc_law
    from rps3_mj.sim import period

    fn = period.kernel(smc_law, mujoco_rollout.plant())
    simulate_batch(
        NOM.controller("smc"),
        NOM.reference,
        x0=NOM.x0,
        duration=0.002,
        plant_params=NOM.plant_params,
        plant="mujoco",
    )  # compiled or loaded
    cells = [c.cell_contents for c in (fn.py_func.__closure__ or ())]
    assert all(type(v) is int or inspect.isfunction(v) for v in cells), cells
    code = (
        "from rps3_mj import scenarios; from rps3_mj.sim import mujoco_rollout as mr; "
        "from rps3_mj.sim.batch import simulate_batch; sc = scenarios.get('nominal'); "
        "simulate_batch(sc.controller('smc'), sc.reference, x0=sc.x0, duration=0.002, "
        "plant_params=sc.plant_params, plant='mujoco'); from rps3_mj.sim import period; "
        "from rps3_mj.control.law import smc_law; "
        "s = period.kernel(smc_law, mr.plant()).stats; "
        "print(sum(s.cache_hits.values()), sum(s.cache_misses.values()))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True
    ).stdout.split()
    assert out == ["1", "0"], out


def test_state_read_formula_against_a_solve() -> None:
    """task_state_terms (the compiled loop's state read, via task_state_from_frames) gives
    the pose and Euler rates of platform_pose, which takes euler_angles of the rotation and
    solves E(phi, theta) eul' = omega: a second algorithm, on a moving state."""
    import mujoco

    from rps3_mj.mj import state
    from rps3_mj.sim.plants import MujocoPlant

    plant = MujocoPlant(NOM.plant_params, NOM.x0 + [0.03, -0.02, 0.0], [0.4, -0.3, 0.05], dt=1e-3)
    m, d, ix = plant.model, plant.data, plant.index
    for _ in range(20):
        mujoco.mj_step(m, d)
    q, qd = state.platform_pose(m, d)  # recomputes the kinematics first
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_BODY, ix.platform, vel, 0)
    x, xd = state.task_state_from_frames(d.xmat[ix.platform], d.xpos[ix.platform], vel)
    # a 3x3 solve against a closed form: rounding only (rates ~0.5 rad/s)
    np.testing.assert_allclose(x, q[[3, 4, 2]], rtol=0, atol=1e-14)
    np.testing.assert_allclose(xd, qd[[3, 4, 2]], rtol=0, atol=1e-13)
    assert np.abs(xd).min() > 1e-3  # a moving state, not a trivial one
