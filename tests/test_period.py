"""The one control period (rps3_mj.sim.period): a user's law in the compiled loop on both
plants, the actuation (hold, delay, force-rate limit), the encoder quantisation and the
first-order actuator lag on both plants."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rps3_mj.control import law
from rps3_mj.sim import period
from rps3_mj.sim.batch import simulate_batch
from rps3_mj.sim.effects import Implementation
from rps3_mj.studies import scenarios

NOM = scenarios.get("nominal")


def pd_gravity(meas, ref, gains, model, mem, out):
    """A user's law: task PD on the leg forces plus gravity compensation at the measured pose."""
    g = np.empty(3)
    law.gravity_forces(model, meas[0], g)
    J = np.empty((3, 3))
    law.leg_jacobian(model, meas[0], J)
    for i in range(3):
        f = g[i]
        for c in range(3):
            e = meas[0, c] - ref[0, c]
            ed = meas[1, c] - ref[1, c]
            f -= J[i, c] * (gains[0] * e + gains[1] * ed) * 100.0
        out[0, i] = f
    for c in range(3):
        out[1, c] = meas[2, c]  # the measured leg lengths, recorded as "s"


def _run(ctrl, plant, **kw):
    base = dict(x0=NOM.x0, duration=0.5, plant_params=NOM.plant_params, plant=plant)
    base.update(kw)
    return simulate_batch(ctrl, NOM.reference, **base)


SMC_ROW = list(NOM.controller("smc").law_spec().gains)  # smc_law's gains row


@pytest.mark.parametrize("plant", ["analytic", "mujoco"])
@pytest.mark.parametrize(
    "fn, gains", [(pd_gravity, [225.0, 30.0]), (law.smc_law, SMC_ROW)], ids=["pd", "smc_law"]
)
def test_a_user_law_runs_compiled_and_equals_its_python_path(plant, fn, gains, monkeypatch) -> None:
    """The compiled loop runs the user's law (spied: period.kernel is asked for it) and gives
    the samples of the general loop, which calls the same function as plain Python. A built-in
    law passed as a user's (law.smc_law) too: numba once inlined it into the kernel with NaN
    forces."""
    ctrl = law.CompiledLaw(fn, NOM.plant_params, gains)
    asked = []
    real = period.kernel

    def spy(fn, plant_):
        asked.append(fn)
        return real(fn, plant_)

    monkeypatch.setattr(period, "kernel", spy)
    fast = _run(ctrl, plant)
    assert asked == [fn]
    slow = _run(law.CompiledLaw(fn, NOM.plant_params, gains), plant, loop="general")
    assert fast.status[0] == slow.status[0] == "ok"
    for name in ("x", "xd", "F"):
        # compiled vs plain-Python arithmetic of the same law: rounding (libm vs numpy)
        scale = np.max(np.abs(slow.arrays[name]))
        np.testing.assert_allclose(
            fast.arrays[name], slow.arrays[name], rtol=0, atol=1e-11 * scale, err_msg=name
        )


def _actuate_reference(cmds, n_sub, n_delay, rate, dt):
    """The applied forces of a whole run, written independently of the kernel's ring buffer:
    every command repeated over its period, shifted by n_delay steps (the first command
    before), then the force-rate limit as a cumulative clip."""
    steps = np.repeat(cmds, n_sub, axis=0)
    shifted = np.concatenate([np.repeat(cmds[:1], n_delay, axis=0), steps])[: steps.shape[0]]
    out = np.empty_like(shifted)
    prev = cmds[0].copy()
    for s in range(shifted.shape[0]):
        prev = prev + np.clip(shifted[s] - prev, -rate * dt, rate * dt)
        out[s] = prev
    return out


@settings(max_examples=40, deadline=None)
@given(
    n_sub=st.integers(1, 5),
    n_delay=st.integers(0, 17),
    rate=st.sampled_from([math.inf, 50.0, 5000.0]),
    seed=st.integers(0, 2**16),
)
def test_actuation_hold_delay_and_rate_limit(n_sub, n_delay, rate, seed) -> None:
    """period.actuate (plain Python here: the same source the kernel inlines) applies the
    command of instant floor((s - n_delay) / n_sub), the first one before, rate-limited."""
    dt = 1e-3
    n = 12
    cmds = np.random.default_rng(seed).normal(0.0, 100.0, (n, 3))
    grid = period.Grid(
        n,
        n_sub,
        dt,
        n_sub * dt,
        n_delay,
        False,
        math.isfinite(rate),
        False,
        False,
        period.DIST_ZERO,
    )
    act = period.actuation(1, grid, np.array([rate]), None)
    got = np.empty((n * n_sub, 3))
    U = np.empty((n_sub, 3))
    for k in range(n):
        period.actuate(0, k, grid, act, cmds[k].copy(), U)
        got[k * n_sub : (k + 1) * n_sub] = U
    want = _actuate_reference(cmds, n_sub, n_delay, rate, dt)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)  # sums of a few 100 N values


def test_encoder_resolution_quantises_the_measured_legs() -> None:
    """The law sees l_q = res round(l / res) of the true leg lengths (recorded l)."""
    res = 1e-4
    ctrl = law.CompiledLaw(pd_gravity, NOM.plant_params, [225.0, 30.0])
    r = _run(ctrl, "analytic", implementation=Implementation(encoder_resolution=res))
    l_meas, l_true = r.arrays["s"][0], r.arrays["l"][0]
    np.testing.assert_array_equal(l_meas, res * np.round(l_true / res))
    assert np.max(np.abs(l_meas - l_true)) <= res / 2 + 1e-15
    assert np.max(np.abs(l_meas - l_true)) > res / 10  # not vacuous: the legs move


def test_the_two_plants_agree_with_the_actuator_lag() -> None:
    """A first-order lag: MuJoCo's own dyntype="filter" actuator on one plant, the actuator
    state integrated with the RK4 of the analytic plant on the other. They agree as closely
    as without the lag (measured 5.3e-9 without, 6.1e-9 at 20 Hz, 1.2e-8 at 5 Hz over 2 s),
    while the lag changes the run by far more than that."""
    ctrl = NOM.controller("fl")
    ideal = [_run(ctrl, p, duration=1.0) for p in ("analytic", "mujoco")]
    lag = [
        _run(ctrl, p, duration=1.0, implementation=Implementation(actuator_bandwidth=5.0))
        for p in ("analytic", "mujoco")
    ]
    base = np.max(np.abs(ideal[0].arrays["x"] - ideal[1].arrays["x"]))
    with_lag = np.max(np.abs(lag[0].arrays["x"] - lag[1].arrays["x"]))
    effect = np.max(np.abs(lag[0].arrays["x"] - ideal[0].arrays["x"]))
    # the plants' own disagreement (the soft loop constraints of MuJoCo) sets the scale: the
    # lag may at most triple it (measured 2.2x at 5 Hz)
    assert with_lag <= 3.0 * base + 1e-12, (with_lag, base)
    assert effect > 1e3 * with_lag, (effect, with_lag)


def test_the_general_loop_refuses_what_only_the_compiled_loop_runs() -> None:
    with pytest.raises(ValueError, match="compiled loop only"):
        _run(
            NOM.controller("fl"),
            "analytic",
            loop="general",
            implementation=Implementation(delay=0.002),
        )


def python_only(meas, ref, gains, model, mem, out):
    """Runs as Python, but numba cannot compile it (a Python object in the loop)."""
    box = {"k": object()}
    for c in range(3):
        out[0, c] = 100.0 + len(box)


def test_a_law_numba_cannot_compile_is_refused_in_one_line_when_made() -> None:
    """The probe compiles the law (the loop would, once a run starts): one line naming the law
    and what numba cannot do, no numba traceback, before anything runs."""
    with pytest.raises(ValueError) as err:
        law.CompiledLaw(python_only, NOM.plant_params, [1.0])
    msg = str(err.value)
    assert "\n" not in msg and "'python_only'" in msg and "numba cannot compile" in msg, msg
    assert "Untyped global name 'object'" in msg, msg
