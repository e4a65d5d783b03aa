"""The built-in laws fli, smc_i, pid and sta (rps3_mj.control.integral_action, .pid,
.super_twisting) through the law API, each by its defining property; the probe of a bad law;
the controllers by name (Scenario.controller)."""

from __future__ import annotations

import dataclasses
import math
import re
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import oracle_kinematics as ok
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rps3_mj import Params
from rps3_mj.control import law
from rps3_mj.control.controllers import SMCGains, Switching, TaskState
from rps3_mj.control.integral_action import (
    FLI_GAINS,
    SMC_I_GAINS,
    FeedbackLinearizationIntegral,
    FLIGains,
    IntegralSlidingMode,
    fli_law,
    smc_i_law,
)
from rps3_mj.control.pid import PID_GAINS, LegPID, pid_law
from rps3_mj.control.references import ReferenceSample
from rps3_mj.control.super_twisting import STA_GAINS, STAGains, SuperTwisting, sta_law
from rps3_mj.mj import analysis, builder
from rps3_mj.model import jit, kinematics
from rps3_mj.sim.loop import run_scenario
from rps3_mj.sim.scenario import CONTROLLER_NAMES
from rps3_mj.studies import scenarios

#: Ixx != Iyy so that errors in the (Ixx - Iyy) terms of the model are visible.
ASYM = Params(Ixx=4.0, Iyy=6.0, Izz=9.0)
NEW = {
    "fli": (FeedbackLinearizationIntegral, FLI_GAINS),
    "smc_i": (IntegralSlidingMode, SMC_I_GAINS),
    "pid": (LegPID, PID_GAINS),
    "sta": (SuperTwisting, STA_GAINS),
}

# a task pose inside the workspace (tilts up to ~11 deg, heave +-10 cm around the home height)
poses = st.tuples(st.floats(-0.2, 0.2), st.floats(-0.2, 0.2), st.floats(0.4, 0.6))
rates = st.tuples(*[st.floats(-1.0, 1.0)] * 3)
small = st.tuples(*[st.floats(-0.05, 0.05)] * 3)


def _call(fn, x, xd, ref, gains, mem, *, params=ASYM, force_limit=math.inf):
    """The law at the measured task state (x, x') with the legs measured by the model."""
    model = law.law_model(params, 1e-3, force_limit=force_limit)
    meas = np.zeros((4, 3))
    meas[0], meas[1] = x, xd
    law.leg_lengths(model, meas[0], meas[2])
    J = np.zeros((3, 3))
    law.leg_jacobian(model, meas[0], J)
    meas[3] = J @ meas[1]
    out = np.full((4, 3), np.nan)
    fn(meas, np.asarray(ref, dtype=float), np.asarray(gains, dtype=float), model, mem, out)
    return out


def _ref(x, xd=(0.0, 0.0, 0.0), xdd=(0.0, 0.0, 0.0)):
    return np.array([x, xd, xdd], dtype=float)


# --------------------------------------------------------------------------------------------
# fli
# --------------------------------------------------------------------------------------------
@settings(max_examples=40, deadline=None)
@given(poses, rates, small, rates, small)
def test_fli_with_zero_ki_is_fl_exactly(x, xd, e, rd, integral) -> None:
    """Ki = 0: the same forces, x''* and S'* as fl_law, bit for bit, whatever the integral."""
    kp, kd = (225.0, 150.0, 300.0), (30.0, 20.0, 40.0)
    ref = _ref(np.array(x) - e, rd, (0.3, -0.2, 0.1))
    mem = np.array(integral)
    fli = _call(fli_law, x, xd, ref, [*kp, *kd, 0.0, 0.0, 0.0], mem)
    fl = _call(law.fl_law, x, xd, ref, [*kp, *kd], np.zeros(0))
    np.testing.assert_array_equal(fli, fl)


def test_fli_integrates_the_error_unless_saturated() -> None:
    """The memory is int(e) dt (forward Euler), held while a leg force exceeds the limit
    (conditional integration)."""
    x, ref = np.array([0.02, -0.01, 0.51]), _ref([0.0, 0.0, 0.5])
    e = x - ref[0]
    mem = np.zeros(3)
    out = _call(fli_law, x, np.zeros(3), ref, FLI_GAINS.row(), mem)
    np.testing.assert_array_equal(mem, e * 1e-3)
    assert np.max(np.abs(out[0])) > 100.0  # the forces at this state: ~ gravity + PD
    held = np.full(3, 0.5)
    _call(fli_law, x, np.zeros(3), ref, FLI_GAINS.row(), held, force_limit=100.0)
    np.testing.assert_array_equal(held, 0.5)


def test_fli_gains_need_a_stable_error_dynamics() -> None:
    assert FLI_GAINS.kp == (675.0, 675.0, 675.0) and FLI_GAINS.ki == (3375.0,) * 3
    with pytest.raises(ValueError, match="Kd Kp > Ki"):
        FLIGains(kp=225.0, kd=30.0, ki=7000.0)  # Routh: 30 x 225 = 6750 < 7000


# --------------------------------------------------------------------------------------------
# integral action removes the steady offset of a constant disturbance (analytic plant)
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def step_runs():
    """The step scenario's 100 N step from t = 0, starting on the reference, for 1 s (the
    general loop runs fli and smc_i through their plain-Python law)."""
    sc = scenarios.get("step")
    sc = dataclasses.replace(
        sc,
        initial_offset=(0.0, 0.0, 0.0),
        disturbance=dataclasses.replace(sc.disturbance, onset=0.0),
        duration=1.0,
    )
    return sc, {k: run_scenario(sc, k, plant="analytic") for k in ("fl", "fli", "smc", "smc_i")}


def test_integral_action_removes_the_step_offset(step_runs) -> None:
    """FL keeps e_Z = f_Z / Kp (f_Z: the task acceleration the 100 N step causes, ~6 m/s^2:
    ~26 mm); FL + I (triple pole at -15 1/s) removes it; SMC keeps its boundary-layer offset,
    SMC on the integral surface removes it."""
    sc, runs = step_runs
    f_z = sc.perturbation_bound()[2]  # |Mx^-1 J_x^T d| on Zc over the reference (m/s^2)
    fl_end = runs["fl"].x[-1, 2] - runs["fl"].x_ref[-1, 2]
    # at t = 1 s the double pole at -15 1/s has settled to (1 + 15 t) e^(-15 t) ~ 5e-6;
    # f_Z varies by a few % along the reference (the bound is the maximum): 10 %
    assert 0.9 * f_z / 225.0 < fl_end <= f_z / 225.0 * 1.001
    assert fl_end > 0.02
    fli_end = abs(runs["fli"].x[-1, 2] - runs["fli"].x_ref[-1, 2])
    # the linear triple-pole response to the step is f t^2/2 e^(-15 t) ~ 1 um at 1 s; what
    # remains (~14 um measured) comes from the reference moving the operating point: < 0.1 mm
    assert fli_end < 1e-4
    assert fli_end < fl_end / 200.0
    smc_end = abs(runs["smc"].x[-1, 2] - runs["smc"].x_ref[-1, 2])
    smci_end = abs(runs["smc_i"].x[-1, 2] - runs["smc_i"].x_ref[-1, 2])
    assert smc_end > 5e-4  # ~0.8 mm: f Phi / (gamma eps) inside the layer
    assert smci_end < smc_end / 100.0


# --------------------------------------------------------------------------------------------
# smc_i
# --------------------------------------------------------------------------------------------
@settings(max_examples=30, deadline=None)
@given(poses, rates, small, small)
def test_smc_i_imposes_its_reaching_law_on_the_integral_surface(x, xd, e, integral) -> None:
    """s = e' + 2 lambda e + lambda^2 int(e) and, with the exact model,
    s' = e'' + 2 lambda e' + lambda^2 e = -eta s - eps sat(s / Phi) (e'' = x''* - x_r'')."""
    g = SMC_I_GAINS
    ref = _ref(np.array(x) - e, (0.1, 0.0, -0.05), (0.2, 0.1, 0.0))
    out = _call(smc_i_law, x, xd, ref, g.row(), np.array(integral))
    lam, eta, eps, phi = (np.array(v) for v in (g.lam, g.eta, g.eps, g.boundary))
    ev, ed = np.array(e), np.array(xd) - ref[1]
    s = ed + 2 * lam * ev + lam**2 * np.array(integral)
    np.testing.assert_allclose(out[1], s, rtol=1e-12, atol=1e-12)  # rounding of O(10) sums
    s_dot = (out[2] - ref[2]) + 2 * lam * ed + lam**2 * ev
    want = -eta * s - eps * np.clip(s / phi, -1, 1)
    np.testing.assert_allclose(s_dot, want, rtol=1e-10, atol=1e-9)


# --------------------------------------------------------------------------------------------
# pid
# --------------------------------------------------------------------------------------------
def _statics(x: np.ndarray, params: Params) -> np.ndarray:
    """Leg forces holding the platform at rest at x by virtual work, an independent path:
    J_x^T F = dU/dx with U = m_p g Zc (massless legs), J_x by central differences of the
    oracle's inverse kinematics."""
    h = 1e-6
    J = np.empty((3, 3))
    for j in range(3):
        dx = np.zeros(3)
        dx[j] = h
        lp = ok.leg_lengths(ok.full_pose(x + dx, params), params)
        lm = ok.leg_lengths(ok.full_pose(x - dx, params), params)
        J[:, j] = (lp - lm) / (2 * h)
    return np.linalg.solve(J.T, [0.0, 0.0, params.m_p * params.g])


@settings(max_examples=40, deadline=None)
@given(poses)
def test_pid_at_rest_on_the_reference_applies_the_gravity_forces(x) -> None:
    """At rest at x_r with l = l(x_r), S = 0 and no integral, F = G(x_r): the virtual-work
    statics of the platform (independent of the core), at every pose."""
    x = np.array(x)
    F = _call(pid_law, x, np.zeros(3), _ref(x), PID_GAINS.row(), np.zeros(3))[0]
    # central differences with h = 1e-6 m on lengths O(0.5 m): truncation ~1e-12,
    # rounding ~1e-16 / 1e-6 = 1e-10 relative
    np.testing.assert_allclose(F, _statics(x, ASYM), rtol=1e-7)


def test_pid_gravity_compensation_is_mujocos_static_leg_forces() -> None:
    """The same forces from the ground truth: MuJoCo's mj_inverse at rest (qfrc_bias, the
    constraint loads solved onto the legs, rps3_mj.mj.analysis.inverse_leg_forces)."""
    m = builder.build(ASYM, visual=False)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(5)
    for _ in range(5):
        x = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), rng.uniform(0.4, 0.6)])
        q = kinematics.full_pose(x, ASYM)
        F_mj, residual = analysis.inverse_leg_forces(m, d, q, np.zeros(3), np.zeros(3), params=ASYM)
        F = _call(pid_law, x, np.zeros(3), _ref(x), PID_GAINS.row(), np.zeros(3))[0]
        # two least-squares / linear solves on O(100 N) loads: measured 4e-15 relative
        assert residual < 1e-8
        np.testing.assert_allclose(F, F_mj, rtol=1e-10)


def test_pid_is_decentralised_on_the_encoders() -> None:
    """Each leg's force reacts to its own encoder only: a leg-length error d on leg i adds
    Kp_i d to F_i alone, a rate error adds Kd_i d'; the integral adds Ki_i int."""
    x = np.array([0.05, -0.04, 0.52])
    model = law.law_model(ASYM, 1e-3)
    meas = np.zeros((4, 3))
    meas[0] = x
    law.leg_lengths(model, x, meas[2])
    ref = _ref(x)
    g = PID_GAINS.row()
    base = np.full((4, 3), np.nan)
    pid_law(meas, ref, g, model, np.zeros(3), base)
    for i in range(3):
        for row, gain, d in ((2, PID_GAINS.kp[i], -1e-3), (3, PID_GAINS.kd[i], 2e-3)):
            m2 = meas.copy()
            m2[row, i] += d
            out = np.full((4, 3), np.nan)
            pid_law(m2, ref, g, model, np.zeros(3), out)
            want = base[0].copy()
            want[i] += -gain * d  # e_l = l_r - l, e_l' = l_r' - S
            np.testing.assert_allclose(out[0], want, rtol=1e-12, atol=1e-9)
    mem = np.array([1e-3, 0.0, 0.0])
    out = np.full((4, 3), np.nan)
    pid_law(meas, ref, g, model, mem.copy(), out)
    np.testing.assert_allclose(out[0] - base[0], [PID_GAINS.ki[0] * 1e-3, 0, 0], atol=1e-9)


# --------------------------------------------------------------------------------------------
# sta
# --------------------------------------------------------------------------------------------
def test_sta_force_is_continuous_across_the_surface() -> None:
    """Across s = 0 the STA force changes by O(k1 sqrt(|s|)), the sign-SMC force jumps by
    ~2 eps in task acceleration (M~ J_x x 2 eps in force)."""
    x_r = np.array([0.03, -0.02, 0.5])
    e = np.array([0.01, -0.005, 0.002])
    ed = -15.0 * e  # on the surface s = e' + gamma e = 0 (gamma = 15 for both laws)
    sign = SMCGains(gamma=15.0, eta=2.0, beta=30.0, eps=8.0, switching=Switching.SIGN)
    smc_row = [*sign.gamma, *sign.eta, *sign.beta, *sign.eps, *sign.boundary, 1.0]
    jumps = {}
    for name, fn, row in (("sta", sta_law, STA_GAINS.row()), ("smc", law.smc_law, smc_row)):
        for d in (1e-6, 1e-10):
            F = [
                _call(fn, x_r + e, ed + sgn * d, _ref(x_r), row, np.zeros(3))[0]
                for sgn in (1.0, -1.0)
            ]
            jumps[name, d] = np.max(np.abs(F[0] - F[1]))
    assert jumps["smc", 1e-10] > 100.0  # ~ M~ J_x 2 eps: hundreds of N
    # STA: 2 k1 sqrt(d) |M~ J_x| ~ 2 x 22 x 1e-5 x 40 ~ 0.02 N at d = 1e-10 ...
    assert jumps["sta", 1e-10] < 0.1
    # ... and it shrinks as sqrt(d) (plus the linear gamma e' part): 1e-4 x in d -> ~1e-2 x
    assert jumps["sta", 1e-10] < 0.02 * jumps["sta", 1e-6]


def test_sta_reaches_the_surface_in_finite_time_and_stays() -> None:
    """From |s0| = gamma |e0| = 1.5 (the nominal scenario's off-track), s enters the band
    |s| <= 2 k2 dt^2 = 1.6e-4 by t = 0.2 s and stays in it: the sampled super-twisting
    algorithm's accuracy is O(dt^2) (Levant 1993; ~1e-4 measured), where an exponential
    reaching at the surface's 15 1/s would still be at 1.5 e^-3 ~ 0.07."""
    sc = dataclasses.replace(scenarios.get("nominal"), duration=0.4)
    r = run_scenario(sc, "sta", plant="analytic")
    band = 2.0 * max(STA_GAINS.k2) * sc.control_dt**2
    s = np.abs(r.s)
    assert np.max(s[0]) == pytest.approx(1.5)
    assert np.all(s[r.t >= 0.2] < band)


def test_sta_integrates_v_with_the_control_period() -> None:
    """v' = -k2 sgn(s): one period moves v by -k2 sgn(s) dt per axis."""
    ref = _ref([0.0, 0.0, 0.5])
    v = np.array([0.1, -0.2, 0.3])
    mem = v.copy()
    out = _call(sta_law, [0.01, -0.01, 0.5], [0.0, 0.0, 0.0], ref, STA_GAINS.row(), mem)
    np.testing.assert_allclose(mem, v - np.array(STA_GAINS.k2) * np.sign(out[1]) * 1e-3)


def test_sta_default_gains_meet_levants_condition() -> None:
    assert STA_GAINS.levant_condition(40.0)
    assert not STA_GAINS.levant_condition(45.0)
    assert not STAGains(gamma=15.0, k1=10.0, k2=44.0).levant_condition(40.0)


# --------------------------------------------------------------------------------------------
# every law is finite over the workspace
# --------------------------------------------------------------------------------------------
@settings(max_examples=40, deadline=None)
@given(st.sampled_from(sorted(NEW)), poses, rates, small, rates, small)
def test_every_law_is_finite_over_the_workspace(name, x, xd, e, rd, mem) -> None:
    cls, gains = NEW[name]
    ctrl = cls(ASYM, gains)
    ref = _ref(np.array(x) - e, rd, (1.0, -1.0, 0.5))
    spec = ctrl.law_spec()
    out = _call(spec.function, x, xd, ref, spec.gains, np.array(mem))
    assert np.all(np.isfinite(out[0]))


# --------------------------------------------------------------------------------------------
# the controllers: by name, as objects
# --------------------------------------------------------------------------------------------
def test_scenario_builds_every_controller_by_name() -> None:
    sc = scenarios.get("step")
    assert set(CONTROLLER_NAMES) == {"smc", "fl", "fli", "pid", "sta", "smc_i"}
    for name in CONTROLLER_NAMES:
        c = sc.controller(name)
        assert c.name == name and c.to_dict()["controller"] == name
    c = sc.controller("fli")
    spec = c.law_spec()
    assert spec.function is fli_law and spec.memory == 3
    np.testing.assert_array_equal(spec.gains, FLI_GAINS.row())
    assert c.force_limit == sc.force_limit and c.control_dt == sc.control_dt
    with pytest.raises(ValueError, match=r"unknown controller 'pd'; expected one of smc, fl, fli"):
        sc.controller("pd")


def test_controller_memory_restarts_at_t_zero() -> None:
    """Simulated twice, a controller gives the same forces: its memory restarts at t = 0."""
    sc = scenarios.get("nominal")
    c = sc.controller("fli")
    r = sc.reference(np.array([0.0, 1e-3, 2e-3]))

    def forces():
        return [
            c.compute(
                t,
                TaskState(r.x[k] + 0.01, r.xd[k]),
                ReferenceSample(r.x[k], r.xd[k], r.xdd[k]),
            ).F
            for k, t in enumerate((0.0, 1e-3, 2e-3))
        ]

    first, again = forces(), forces()
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first[1], first[2])  # the integral moved the force


# --------------------------------------------------------------------------------------------
# a bad law: one line, at setup
# --------------------------------------------------------------------------------------------
def _raises(meas, ref, gains, model, mem, out):
    raise ZeroDivisionError("division by zero\nsecond line")


def _nan(meas, ref, gains, model, mem, out):
    out[0, :] = np.nan


def _silent(meas, ref, gains, model, mem, out):
    pass


def _two(meas, ref):
    pass


def _bad_field(meas, ref, gains, model, mem, out):
    out[0, :] = model.mass


def _bad_shape(meas, ref, gains, model, mem, out):
    out[0] = np.zeros(4)


@pytest.mark.parametrize(
    "fn, match",
    [
        (_raises, r"law '_raises' raised ZeroDivisionError .*: division by zero second line$"),
        (_nan, r"law '_nan' returned leg forces out\[0\] = \[nan, nan, nan\]"),
        (_silent, r"law '_silent' returned leg forces out\[0\] = \[nan, nan, nan\]"),
        (_two, r"law '_two' must take the 6 arguments \(meas, ref, gains, model, mem, out\)"),
        (_bad_field, r"law '_bad_field' raised AttributeError .*'mass'"),
        (_bad_shape, r"law '_bad_shape' raised ValueError"),
    ],
)
def test_a_bad_law_is_one_line_at_setup(fn, match) -> None:
    with pytest.raises(ValueError, match=match) as info:
        law.CompiledLaw(fn, Params(), [1.0])
    assert "\n" not in str(info.value)
    with pytest.raises(ValueError, match=match):
        law.probe(law.LawSpec(fn, law.LawSpec.row([1.0]), 0, fn.__name__, Params()))


def test_probe_passes_the_built_in_laws() -> None:
    for name in CONTROLLER_NAMES[2:]:
        law.probe(scenarios.get("nominal").controller(name).law_spec())


def test_the_example_user_law_runs(tmp_path) -> None:
    """docs/examples/pd_gravity.py as a script: exit 0, one line, the error shrinks."""
    script = Path(__file__).resolve().parents[1] / "docs" / "examples" / "pd_gravity.py"
    proc = subprocess.run(
        [sys.executable, str(script), "--duration", "0.2"],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("pd_gravity on the analytic plant"), proc.stdout
    first, last = (
        np.array(v.split(), dtype=float) for v in re.findall(r"\[([^\]]*)\]", proc.stdout)
    )
    np.testing.assert_array_equal(first, [100.0, 100.0, 50.0])  # the scenario's off-track
    assert np.all(last < first / 10.0), proc.stdout  # PD at 25 1/s: settled within 0.2 s


def _one_law_factory(digest: int, fn):
    def one_law(meas, ref, gains, model, mem, out):
        if digest == 0:
            return
        fn(meas, ref, gains, model, mem, out)

    return one_law


def test_the_laws_compile_and_equal_their_python() -> None:
    """Every built-in law compiles with numba (called as the period's kernel calls it: a
    closure value) and computes what its plain Python does, bit for bit (forces, s, x''*,
    S'* and the memory update)."""
    law.register_jitables()
    deps = (*law.jit_modules(), sys.modules[__name__])
    model = law.law_model(ASYM, 1e-3, force_limit=3000.0)
    meas = np.zeros((4, 3))
    meas[0], meas[1] = [0.05, -0.03, 0.52], [0.1, 0.2, -0.1]
    law.leg_lengths(model, meas[0], meas[2])
    J = np.zeros((3, 3))
    law.leg_jacobian(model, meas[0], J)
    meas[3] = J @ meas[1]
    ref = _ref([0.0, 0.0, 0.5], [0.1, 0.0, 0.05], [0.3, 0.1, -0.2])
    for name, (cls, gains) in NEW.items():
        spec = cls(ASYM, gains).law_spec()
        g = spec.gains
        kernel = jit.compile_cached(_one_law_factory, deps, args=(spec.function,))
        mem_c, mem_p = np.array([0.01, -0.02, 0.003]), np.array([0.01, -0.02, 0.003])
        out_c, out_p = np.full((4, 3), np.nan), np.full((4, 3), np.nan)
        kernel(meas, ref, g, model, mem_c, out_c)
        spec.function(meas, ref, g, model, mem_p, out_p)
        np.testing.assert_array_equal(out_c, out_p, err_msg=name)
        np.testing.assert_array_equal(mem_c, mem_p, err_msg=name)
        assert np.all(np.isfinite(out_c[0])), name
