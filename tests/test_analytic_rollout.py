"""The compiled analytic loop (rps3_mj.sim.analytic_rollout) gives the samples of the general
numpy loop (the reference, forced with ``loop="general"``) on a mixed batch: FL and SMC
(saturation, sigmoid and sign switching), per-run plant and controller parameters (also legs
with mass), per-run gains, step and sine disturbances (table and formula), a saturating force
limit, sensor noise, two integration steps per control period, a run that diverges and one that
is infeasible; the dispatch picks it exactly when it applies."""

from __future__ import annotations

import dataclasses
import threading

import numpy as np
import pytest

from rps3_mj import LegParams, Params
from rps3_mj.control.controllers import FeedbackLinearization, SlidingModeController, Switching
from rps3_mj.model import core
from rps3_mj.sim import analytic_rollout
from rps3_mj.sim.batch import simulate_batch
from rps3_mj.sim.scenario import Disturbance
from rps3_mj.studies import scenarios

pytest.importorskip("numba")

NOM = scenarios.get("nominal")
UNC = Params.paper_uncertain()
LEGS = NOM.plant_params.replace(legs=LegParams())
# 5 N actuators cannot hold the 50 kg platform: the legs leave this stroke after ~0.1 s
STROKE = Params(l_min=0.40, l_max=0.70)
DT, CONTROL_DT, DURATION = 0.5e-3, 1e-3, 0.3
N = round(DURATION / CONTROL_DT) + 1


def _mixed():
    """Nine runs; run 5 diverges (stroke), run 8 is infeasible (x0 below the base)."""
    smc = NOM.smc_gains
    sign = dataclasses.replace(smc, switching=Switching.SIGN)
    sig = dataclasses.replace(smc, switching=Switching.SIGMOID, eps=(9.0, 9.0, 12.0))
    ctrls = [
        NOM.controller("smc"),  # 0
        FeedbackLinearization(UNC, NOM.fl_gains),  # 1
        SlidingModeController(UNC, dataclasses.replace(smc, gamma=(12.0, 12.0, 12.0))),
        FeedbackLinearization(LEGS, NOM.fl_gains),  # 3 legs model
        SlidingModeController(NOM.plant_params, sig),  # 4
        NOM.controller("fl"),  # 5 diverges
        SlidingModeController(UNC, smc),  # 6 saturates
        SlidingModeController(NOM.plant_params, sign),  # 7 sign
        NOM.controller("smc"),
    ]  # 8 infeasible
    x0 = np.array([NOM.x0] * 9)
    x0[1] += [0.01, 0.0, 0.0]
    x0[4] -= [0.0, 0.01, 0.01]
    x0[8] = [0.0, 0.0, -0.1]
    dist = [
        Disturbance(),
        Disturbance("step", 100.0, 0.0, 0.05),
        Disturbance(),
        Disturbance("sine", 50.0, 2.0, 0.0, (1.0, -0.5, 0.25)),
        Disturbance("step", 30.0),
        Disturbance(),
        Disturbance("sine", 80.0, 3.0, 0.1),
        Disturbance(),
        Disturbance(),
    ]
    limits = [None, None, 3000.0, None, 3000.0, 5.0, 400.0, None, None]
    plants = [
        NOM.plant_params,
        NOM.plant_params,
        UNC,
        LEGS,
        NOM.plant_params,
        STROKE,
        NOM.plant_params,
        NOM.plant_params,
        NOM.plant_params,
    ]
    noise = np.random.default_rng(7).normal(0.0, 1e-4, (9, N, 2, 3))
    noise[:, :, :, 2] *= 0.1
    return dict(
        controllers=ctrls,
        x0=x0,
        disturbance=dist,
        force_limit=limits,
        plant_params=plants,
        sensor_noise=noise,
    )


def _both(spy: bool = False, **kw):
    a = simulate_batch(
        reference=NOM.reference, duration=DURATION, dt=DT, control_dt=CONTROL_DT, loop="auto", **kw
    )
    b = simulate_batch(
        reference=NOM.reference,
        duration=DURATION,
        dt=DT,
        control_dt=CONTROL_DT,
        loop="general",
        **kw,
    )
    return a, b


def _assert_same(a, b, runs) -> None:
    assert a.status.tolist() == b.status.tolist()
    np.testing.assert_array_equal(a.samples, b.samples)
    np.testing.assert_array_equal(a.divergence_time, b.divergence_time)
    assert a.errors == b.errors
    assert [m["saturated_samples"] for m in a.metadata] == [
        m["saturated_samples"] for m in b.metadata
    ]
    assert a.arrays.keys() == b.arrays.keys()
    for name in a.arrays:
        x, y = a.arrays[name][runs], b.arrays[name][runs]
        np.testing.assert_array_equal(np.isnan(x), np.isnan(y), err_msg=name)
        # the two loops differ by round-off only (the first RK4 stage's 3x3 solve: LAPACK
        # vs the compiled elimination; both are bit-identical here), and the closed loop
        # does not amplify it over 0.3 s: 1e-12 relative + 1e-12 absolute (N, rad, m)
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12, err_msg=name)


def test_compiled_loop_equals_the_general_loop_on_a_mixed_batch() -> None:
    a, b = _both(**_mixed())
    assert a.status.tolist() == ["ok"] * 5 + ["diverged", "ok", "ok", "infeasible"]
    sat = [m["saturated_samples"] for m in b.metadata]
    assert sat[6] > 10 and sat[5] > 10  # the limit does clip
    assert 0.05 < b.divergence_time[5] < 0.2 and "stroke" in b.errors[5]
    s = b.arrays["s"][7]
    assert np.any(np.diff(np.sign(s[N // 2 :]), axis=0) != 0)  # sign switching chatters
    # every run but the sign-switching one to round-off; that one, where a round-off
    # difference can flip sgn(s) at a sample with s ~ 0, separately below
    _assert_same(a, b, [0, 1, 2, 3, 4, 5, 6, 8])
    x, y = a.arrays["e"][7], b.arrays["e"][7]
    if not np.array_equal(x, y):
        # a flipped sign moves the platform by at most eps dt^2 per flip: the tracking
        # errors agree to a small fraction of their size
        assert np.max(np.abs(x - y)) <= 0.05 * np.max(np.abs(y))


def test_formula_disturbances_equal_the_table() -> None:
    # more than 32 distinct disturbances: the batch passes no table and the compiled loop
    # evaluates the formula of disturbance_values itself
    B = 34
    dist = [
        Disturbance("sine", 40.0 + i, 1.0 + 0.1 * i, 0.01 * i, (1.0, 0.5, -0.5))
        if i % 2
        else Disturbance("step", 20.0 + i, 0.0, 0.005 * i)
        for i in range(B)
    ]
    ctrls = [NOM.controller("smc") if i % 3 else NOM.controller("fl") for i in range(B)]
    a, b = _both(
        controllers=ctrls,
        x0=NOM.x0,
        disturbance=dist,
        force_limit=600.0,
        plant_params=NOM.plant_params,
        record=("x", "F", "disturbance"),
    )
    _assert_same(a, b, list(range(B)))
    assert np.abs(a.arrays["disturbance"]).max() > 10.0


def test_a_wrong_compiled_loop_is_detected(monkeypatch) -> None:
    # the comparison is not vacuous: a compiled loop given the wrong force limit (1 % more)
    # differs from the general loop in the saturated run
    kw = _mixed()
    real = analytic_rollout.run

    def wrong(spec, out, **k):
        real(dataclasses.replace(spec, force_limit=spec.force_limit * 1.01), out, **k)

    monkeypatch.setattr(analytic_rollout, "run", wrong)
    a, b = _both(**kw)
    with pytest.raises(AssertionError):
        _assert_same(a, b, [6])


def _spy(monkeypatch) -> list:
    calls: list = []
    real = analytic_rollout.run

    def spy(spec, out, **k):
        calls.append(spec.size)
        real(spec, out, **k)

    monkeypatch.setattr(analytic_rollout, "run", spy)
    return calls


def test_dispatch_picks_the_compiled_loop_when_it_applies(monkeypatch) -> None:
    calls = _spy(monkeypatch)
    kw = dict(reference=NOM.reference, x0=NOM.x0, duration=0.02, plant_params=NOM.plant_params)
    simulate_batch([NOM.controller("smc"), NOM.controller("fl")], **kw)
    assert calls == [2]
    simulate_batch(NOM.controller("smc"), loop="general", **kw)
    simulate_batch(NOM.controller("smc"), sensor="encoders", **kw)
    with core.backend("numpy"):
        simulate_batch(NOM.controller("smc"), **kw)

    class MySMC(SlidingModeController):  # not exactly SMC: its compute may differ
        pass

    simulate_batch([NOM.controller("smc"), MySMC(NOM.plant_params, NOM.smc_gains)], **kw)
    # a disturbance given as a callable d(t): the general loop
    simulate_batch(NOM.controller("smc"), disturbance=lambda t: np.full(3, 5.0), **kw)
    assert calls == [2]


def test_progress_and_threads_match_the_general_loop() -> None:
    kw = dict(
        controllers=[NOM.controller("smc")] * 3,
        x0=NOM.x0,
        plant_params=NOM.plant_params,
        record=("x", "F"),
    )
    seen: dict[bool, list] = {True: [], False: []}
    for compiled in (True, False):
        simulate_batch(
            reference=NOM.reference,
            duration=0.25,
            loop="auto" if compiled else "general",
            progress=lambda t, d, c=compiled: seen[c].append((t, d)),
            **kw,
        )
    assert seen[True] == seen[False] and len(seen[True]) >= 90
    # from another thread (numba's prange must not be launched there): the same samples
    out = {}

    def work():
        out["b"] = simulate_batch(reference=NOM.reference, duration=0.05, **kw)

    th = threading.Thread(target=work)
    th.start()
    th.join()
    ref = simulate_batch(reference=NOM.reference, duration=0.05, loop="general", **kw)
    np.testing.assert_array_equal(out["b"].arrays["x"], ref.arrays["x"])
