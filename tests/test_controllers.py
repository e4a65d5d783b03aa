"""FL / SMC controllers: behaviour (closed-loop error dynamics, Lyapunov decrease, reaching
time from the integrated s-dynamics), the model terms against the oracle TaskModel they replaced
(tests/oracle_task_model.py), and batches (per-run states, references, gains and model
parameters) against the same runs one by one. Ixx != Iyy so that errors in the (Ixx - Iyy)
terms cannot hide.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from oracle_task_model import TaskModel as OracleTaskModel
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from rps3_mj import Params
from rps3_mj.control.controllers import (
    FeedbackLinearization,
    FLGains,
    SlidingModeController,
    SMCGains,
    Switching,
    TaskState,
    matched_perturbation_bound,
)
from rps3_mj.control.references import ReferenceSample, SinusoidalReference
from rps3_mj.model import dynamics as dyn
from rps3_mj.model import kinematics as kin
from rps3_mj.model.task_dynamics import ModelTerms, TaskModel

# Ixx != Iyy, non-paper geometry: every term of the model matters.
ASYM = Params(R=0.42, r=0.27, m_p=37.0, Ixx=3.0, Iyy=5.5, Izz=7.0)


def _states(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    x = np.column_stack(
        [rng.uniform(-0.35, 0.35, n), rng.uniform(-0.35, 0.35, n), rng.uniform(0.3, 0.7, n)]
    )
    xd = rng.normal(0.0, [1.0, 1.0, 0.3], (n, 3))
    return x, xd


@pytest.mark.parametrize("params", [Params(), ASYM], ids=["paper", "asymmetric"])
def test_task_model_matches_the_oracle(params: Params) -> None:
    """The adapter over the core against the scalar TaskModel it replaced, batched and single."""
    rng = np.random.default_rng(4)
    x, xd = _states(rng, 40)
    tm, old = TaskModel(params), OracleTaskModel(params)
    batch = tm.terms(x, xd)
    Mt, Vt = TaskModel.reduced(batch)
    for k in range(len(x)):
        m = old.terms(x[k], xd[k])
        Mt_o, Vt_o = OracleTaskModel.reduced(m)
        one = tm.terms(x[k], xd[k])
        for field in ModelTerms._fields:
            # the same closed forms in another order: rounding, amplified by cond(J_x) < 30
            np.testing.assert_allclose(
                getattr(batch, field)[k],
                getattr(m, field),
                rtol=1e-12,
                atol=1e-12 * np.abs(getattr(m, field)).max(),
            )
            np.testing.assert_array_equal(getattr(one, field), getattr(batch, field)[k])
        np.testing.assert_allclose(Mt[k], Mt_o, rtol=1e-12, atol=1e-12 * np.abs(Mt_o).max())
        np.testing.assert_allclose(Vt[k], Vt_o, rtol=1e-12, atol=1e-12 * np.abs(Vt_o).max())


def test_forward_matches_forward_dynamics() -> None:
    rng = np.random.default_rng(5)
    x, xd = _states(rng, 10)
    F = rng.normal(150.0, 80.0, (10, 3))
    tm = TaskModel(ASYM)
    q, qd = kin.full_pose_rates(x, xd, ASYM)
    S = kin.leg_rates(q, qd, ASYM)
    S_dot = dyn.forward_dynamics(q, S, F, ASYM)
    for k in range(10):
        m = tm.terms(x[k], xd[k])
        xdd = tm.forward(x[k], xd[k], F[k])
        # S' = J_x x'' + J_x' x' (leg kinematics); 1e-9 relative as above
        np.testing.assert_allclose(
            m.J @ xdd + m.Jd_xd, S_dot[k], rtol=1e-9, atol=1e-9 * np.abs(S_dot[k]).max()
        )


def _ref() -> ReferenceSample:
    return ReferenceSample(
        x=np.array([0.05, -0.03, 0.52]),
        xd=np.array([0.2, -0.1, 0.05]),
        xdd=np.array([-0.4, 0.3, 0.1]),
    )


SMC = SMCGains(gamma=15.0, eta=2.0, beta=30.0, eps=(8.0, 8.0, 10.0), boundary=0.02)


@pytest.mark.parametrize(
    "ctrl",
    [
        FeedbackLinearization(ASYM, FLGains.critically_damped(15.0)),
        SlidingModeController(ASYM, SMC),
    ],
    ids=["fl", "smc"],
)
def test_exact_model_produces_commanded_acceleration(ctrl) -> None:
    """With the plant = the controller's model, F yields exactly x'' = x''* (eq. 42-43)."""
    state = TaskState(x=np.array([0.08, -0.06, 0.48]), xd=np.array([0.1, 0.3, -0.02]))
    out = ctrl.compute(0.3, state, _ref())
    q, qd = kin.full_pose_rates(state.x, state.xd, ASYM)
    S = kin.leg_rates(q, qd, ASYM)
    S_dot = dyn.forward_dynamics(q, S, out.F, ASYM)
    # rounding of two model evaluations (1e-9 relative, see above)
    np.testing.assert_allclose(S_dot, out.S_dot_star, rtol=1e-9, atol=1e-9)
    xdd = TaskModel(ASYM).forward(state.x, state.xd, out.F)
    np.testing.assert_allclose(xdd, out.xdd_star, rtol=1e-9, atol=1e-9)
    # no hidden state: the same call gives the same answer, __call__ returns F
    np.testing.assert_array_equal(ctrl(0.3, state, _ref()), out.F)


def test_fl_closed_loop_is_the_linear_error_dynamics() -> None:
    """With the plant = the controller's model, FL makes each axis e'' + Kd e' + Kp e = 0:
    the simulated error equals the exact solution exp(A t) e0 of that linear system."""
    kp, kd = np.array([100.0, 200.0, 300.0]), np.array([20.0, 25.0, 30.0])
    fl = FeedbackLinearization(ASYM, FLGains(kp=kp, kd=kd))
    ref = SinusoidalReference(
        mean=(0.0, 0.0, 0.5), amplitude=(0.1, 0.08, 0.03), frequency=(0.5, 0.4, 0.7)
    )
    plant = TaskModel(ASYM)
    e0, ed0 = np.array([0.03, -0.02, 0.01]), np.array([0.1, 0.05, -0.02])
    r0 = ref(0.0)

    def rhs(t, y):
        x, xd = y[:3], y[3:]
        F = fl(t, TaskState(x=x, xd=xd), ref(t))
        return np.concatenate([xd, plant.forward(x, xd, F)])

    T = 0.6
    sol = solve_ivp(
        rhs,
        (0.0, T),
        np.concatenate([r0.x + e0, r0.xd + ed0]),
        method="DOP853",
        rtol=1e-11,
        atol=1e-12,
    )
    rT = ref(T)
    for k in range(3):
        A = np.array([[0.0, 1.0], [-kp[k], -kd[k]]])
        want = expm(A * T) @ [e0[k], ed0[k]]
        # integrator tolerance 1e-11 on states of O(0.5): 1e-9 absolute
        np.testing.assert_allclose(
            [sol.y[k, -1] - rT.x[k], sol.y[3 + k, -1] - rT.xd[k]], want, atol=1e-9
        )
    assert np.all(np.isnan(fl.compute(0.0, TaskState(x=r0.x, xd=r0.xd), r0).s))


@settings(max_examples=60, deadline=None)
@given(
    st.tuples(*[st.floats(-0.05, 0.05)] * 3),
    st.tuples(*[st.floats(-1.0, 1.0)] * 3),
    st.sampled_from(list(Switching)),
)
def test_smc_lyapunov_function_decreases(e, ed, switching) -> None:
    """eqs. (48)-(50) redone: with the exact model, outside the boundary layer
    s s' <= -eta s^2 - eps |s| on every axis (beta >= eta gamma), s' = e'' + gamma e'."""
    g = SMCGains(gamma=15.0, eta=2.0, beta=30.0, eps=8.0, boundary=0.02, switching=switching)
    ctrl = SlidingModeController(ASYM, g)
    ref = _ref()
    e, ed = np.array(e), np.array(ed)
    out = ctrl.compute(0.0, TaskState(x=ref.x + e, xd=ref.xd + ed), ref)
    s = out.s
    s_dot = (out.xdd_star - ref.xdd) + 15.0 * ed  # e'' = x''* - x''_r (exact model)
    level = np.tanh(1.0) if switching is Switching.SIGMOID else 1.0
    outside = np.abs(s) > (0.0 if switching is Switching.SIGN else 0.02)
    # outside the layer |sw| >= sw(Phi) = level; rounding of O(100) products: 1e-9
    bound = -2.0 * s**2 - level * 8.0 * np.abs(s)
    assert np.all((s * s_dot <= bound + 1e-9) | ~outside)


def test_sliding_variable_vanishes_on_the_surface() -> None:
    """s = 0 exactly where e' = -gamma e (eq. 41), per axis gamma."""
    ctrl = SlidingModeController(
        Params(), SMCGains(gamma=(15.0, 10.0, 20.0), eta=2.0, beta=50.0, eps=8.0)
    )
    ref = _ref()
    e = np.array([0.01, -0.02, 0.003])
    out = ctrl.compute(
        0.0, TaskState(x=ref.x + e, xd=ref.xd - np.array([15.0, 10.0, 20.0]) * e), ref
    )
    np.testing.assert_allclose(out.s, 0.0, atol=1e-15)
    np.testing.assert_allclose(ctrl.sliding_variable(e, np.zeros(3)), [0.15, -0.2, 0.06])


def test_switching_functions() -> None:
    """The switching functions of the law the controllers and the loops run (law.smc_law): at
    e = 0 the law gives e''* = -(eta + gamma) s - eps sw(s) with s = e', so sw(s) is read back
    from the commanded acceleration and compared with its definition."""
    from rps3_mj.control import law

    s = np.array([-1.0, -0.01, 0.0, 0.005, 0.5])
    width, gamma, eta, eps = 0.02, 15.0, 2.0, 8.0
    model = law.law_model(Params(), 1e-3)
    for code, want in (
        (law.SMC_SIGN, [-1, -1, 0, 1, 1]),
        (law.SMC_SATURATION, [-1, -0.5, 0, 0.25, 1]),
        (law.SMC_SIGMOID, np.tanh(s / width)),
    ):
        gains = np.array([gamma] * 3 + [eta] * 3 + [30.0] * 3 + [eps] * 3 + [width] * 3 + [code])
        got = []
        for si in s:
            meas = np.zeros((4, 3))
            meas[0] = [0.0, 0.0, 0.5]  # at the reference: e = 0
            meas[1, 0] = si  # e' = s on the phi axis
            ref = np.zeros((3, 3))
            ref[0] = meas[0]
            out = np.full((4, 3), np.nan)
            law.smc_law(meas, ref, gains, model, np.zeros(0), out)
            got.append(-(out[2, 0] + (eta + gamma) * si) / eps)
        # the read-back is exact up to the rounding of (eta + gamma) s (|s| <= 1, 17 s < 20)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(gamma=15.0, eta=2.0, beta=2.0, eps=8.0), "beta > eta"),
        (dict(gamma=15.0, eta=2.0, beta=20.0, eps=8.0), "beta >= eta \\* gamma"),
        (dict(gamma=0.0, eta=2.0, beta=30.0, eps=8.0), "gamma must be finite and > 0"),
        (dict(gamma=15.0, eta=-1.0, beta=30.0, eps=8.0), "eta must be finite and > 0"),
        (dict(gamma=15.0, eta=2.0, beta=30.0, eps=(8.0, 8.0)), "eps must be a scalar or 3"),
        (dict(gamma=15.0, eta=2.0, beta=30.0, eps=8.0, boundary=0.0), "boundary"),
    ],
)
def test_bad_smc_gains_raise(kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        SMCGains(**kwargs)


def test_eps_must_exceed_perturbation_bound() -> None:
    with pytest.raises(ValueError, match=r"eps > f_m .* on Zc"):
        SlidingModeController(Params(), SMC, perturbation_bound=(1.0, 1.0, 12.0))
    c = SlidingModeController(Params(), SMC, perturbation_bound=(1.0, 2.0, 5.0))
    np.testing.assert_allclose(c.margin, [8.0, 4.0, 2.0])
    assert c.to_dict()["eps_margin"] == [8.0, 4.0, 2.0]


def test_bad_fl_gains_raise() -> None:
    with pytest.raises(ValueError, match="kp must be finite and > 0"):
        FLGains(kp=(1.0, -1.0, 1.0), kd=1.0)
    g = FLGains.critically_damped(15.0)
    assert g.kp == (225.0, 225.0, 225.0) and g.kd == (30.0, 30.0, 30.0)


def test_matched_perturbation_bound_against_reference_dynamics() -> None:
    """f = J_x^-1 M~^-1 d: the task acceleration a leg-force disturbance d adds."""
    rng = np.random.default_rng(6)
    x, xd = _states(rng, 8)
    d = np.array([100.0, 100.0, 100.0])
    q, qd = kin.full_pose_rates(x, xd, ASYM)
    S = kin.leg_rates(q, qd, ASYM)
    Mt, _ = dyn.reduced_model(q, S, ASYM)
    f = np.linalg.solve(kin.task_jacobian(q, ASYM), np.linalg.solve(Mt, d)[..., None])[..., 0]
    np.testing.assert_allclose(
        matched_perturbation_bound(ASYM, x, xd, d), np.abs(f).max(axis=0), rtol=1e-9
    )


def _first_entry(rhs, y0, s_of, target: float, T: float) -> float:
    """First time |s(y)| <= target along solve_ivp(rhs) from y0 (inf if not before T)."""
    ev = lambda t, y: abs(s_of(y)) - target  # noqa: E731
    ev.terminal, ev.direction = True, -1
    sol = solve_ivp(
        rhs, (0.0, T), y0, events=ev, method="DOP853", rtol=1e-10, atol=1e-12, max_step=1e-3
    )
    return float(sol.t_events[0][0]) if sol.t_events[0].size else np.inf


def test_reaching_time_bound_from_the_s_dynamics() -> None:
    """The bound is the exact reaching time of the comparison system d|s|/dt = -eta |s| - c
    (integrated here), and bounds the reaching time of the controller's own closed-loop error
    dynamics under the worst perturbation allowed (|f| = f_m, always pushing s away)."""
    f_m = np.array([3.0, 3.0, 4.0])
    g = SMCGains(gamma=15.0, eta=2.0, beta=30.0, eps=(8.0, 8.0, 10.0), boundary=0.02)
    ctrl = SlidingModeController(Params(), g, perturbation_bound=f_m)
    e0, ed0 = np.array([0.05, -0.03, 0.01]), np.array([0.4, 0.6, -0.5])
    s0 = ed0 + 15.0 * e0
    bound = ctrl.reaching_time_bound(s0)
    ref = _ref()
    for k in range(3):
        c = g.eps[k] - f_m[k]
        t_cmp = _first_entry(
            lambda t, y, c=c: [-2.0 * y[0] - c * np.sign(y[0])], [s0[k]], lambda y: y[0], 0.02, 5.0
        )
        assert t_cmp == pytest.approx(bound[k], rel=1e-6)  # event location to rtol 1e-10

        def rhs(t, y, k=k):  # axis k of the error system, the others at rest
            e, ed = np.zeros(3), np.zeros(3)
            e[k], ed[k] = y
            out = ctrl.compute(t, TaskState(x=ref.x + e, xd=ref.xd + ed), ref)
            s = out.s[k]
            return [y[1], out.xdd_star[k] - ref.xdd[k] + f_m[k] * np.sign(s)]

        t_hit = _first_entry(rhs, [e0[k], ed0[k]], lambda y: y[1] + 15.0 * y[0], 0.02, 5.0)
        assert t_hit <= bound[k] * (1 + 1e-6)
        assert t_hit > 0.2 * bound[k]  # the bound is not vacuous
    assert np.all(np.isinf(ctrl.reaching_time_bound(s0, f_m=(9.0, 9.0, 11.0))))
    np.testing.assert_array_equal(ctrl.reaching_time_bound([0.01, 0.0, -0.015]), 0.0)


# --------------------------------------------------------------------------------------------
# batches
# --------------------------------------------------------------------------------------------
B_PARAMS = [Params(), ASYM, Params.paper_uncertain()]


@pytest.mark.parametrize("kind", ["fl", "smc"])
def test_batch_equals_runs_one_by_one(kind: str) -> None:
    """Per-run states, references, gains and controller-model parameters in one call give the
    same outputs as each run with its own controller (bit for bit: same kernel, same order)."""
    rng = np.random.default_rng(9)
    x, xd = _states(rng, 3)
    ref = ReferenceSample(
        x=x + rng.normal(0, 0.02, (3, 3)),
        xd=xd + rng.normal(0, 0.1, (3, 3)),
        xdd=rng.normal(0, 0.5, (3, 3)),
    )
    if kind == "fl":
        kp = np.array([[100.0, 150.0, 200.0], [225.0, 225.0, 225.0], [50.0, 60.0, 70.0]])
        gains = FLGains(kp=kp, kd=2.0 * np.sqrt(kp))
        one = [FLGains(kp=tuple(kp[i]), kd=tuple(2.0 * np.sqrt(kp[i]))) for i in range(3)]
        make = FeedbackLinearization
    else:
        eps = np.array([[8.0, 8.0, 10.0], [6.0, 7.0, 8.0], [9.0, 9.0, 9.0]])
        gains = SMCGains(gamma=15.0, eta=2.0, beta=30.0, eps=eps, boundary=0.02)
        one = [
            SMCGains(gamma=15.0, eta=2.0, beta=30.0, eps=tuple(eps[i]), boundary=0.02)
            for i in range(3)
        ]
        make = SlidingModeController
    out = make(B_PARAMS, gains).compute(0.1, TaskState(x=x, xd=xd), ref)
    assert out.F.shape == out.e.shape == out.s.shape == out.S_dot_star.shape == (3, 3)
    for i in range(3):
        o = make(B_PARAMS[i], one[i]).compute(
            0.1, TaskState(x=x[i], xd=xd[i]), ReferenceSample(ref.x[i], ref.xd[i], ref.xdd[i])
        )
        for field in ("F", "e", "e_dot", "s", "xdd_star", "S_dot_star"):
            np.testing.assert_array_equal(getattr(out, field)[i], getattr(o, field))


def test_batch_broadcasts_one_reference_and_one_model() -> None:
    rng = np.random.default_rng(10)
    x, xd = _states(rng, 5)
    ctrl = SlidingModeController(ASYM, SMC)
    out = ctrl.compute(0.0, TaskState(x=x, xd=xd), _ref())
    for i in range(5):
        np.testing.assert_array_equal(
            out.F[i], ctrl.compute(0.0, TaskState(x=x[i], xd=xd[i]), _ref()).F
        )


def test_single_state_forces_match_the_oracle_model() -> None:
    """F = M~ (J_x x''* + J_x' x') + V~ with the replaced scalar TaskModel's terms."""
    state = TaskState(x=np.array([0.08, -0.06, 0.48]), xd=np.array([0.1, 0.3, -0.02]))
    for ctrl in (
        FeedbackLinearization(ASYM, FLGains.critically_damped(15.0)),
        SlidingModeController(ASYM, SMC),
    ):
        out = ctrl.compute(0.3, state, _ref())
        m = OracleTaskModel(ASYM).terms(state.x, state.xd)
        Mt, Vt = OracleTaskModel.reduced(m)
        S_dot = m.J @ out.xdd_star + m.Jd_xd
        # rounding of two evaluations of the same closed forms: 1e-12 relative
        np.testing.assert_allclose(out.S_dot_star, S_dot, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(out.F, Mt @ S_dot + Vt, rtol=1e-12)


def test_per_run_gain_conditions_name_the_run() -> None:
    with pytest.raises(ValueError, match=r"beta > eta required .* on theta \(run \[1\]\)"):
        SMCGains(gamma=1.0, eta=2.0, beta=np.array([[3.0, 3.0, 3.0], [3.0, 1.0, 3.0]]), eps=8.0)
    with pytest.raises(ValueError, match=r"kp must be finite and > 0 .* on Zc \(run \[0\]\)"):
        FLGains(kp=np.array([[1.0, 1.0, 0.0]]), kd=1.0)
    with pytest.raises(TypeError, match=r"params must be a rps3_mj\.Params or a sequence"):
        FeedbackLinearization(3.0, FLGains.critically_damped(1.0))


@pytest.mark.parametrize("switching", list(Switching))
def test_law_numpy_and_numba_paths_agree(switching) -> None:
    """The error law is one source run compiled or as numpy (core.backend): same outputs."""
    from rps3_mj.model import core

    rng = np.random.default_rng(11)
    x, xd = _states(rng, 6)
    g = SMCGains(gamma=15.0, eta=2.0, beta=30.0, eps=8.0, boundary=0.02, switching=switching)
    for ctrl in (
        SlidingModeController(B_PARAMS * 2, g),
        FeedbackLinearization(ASYM, FLGains.critically_damped(15.0)),
    ):
        a = ctrl.compute(0.0, TaskState(x=x, xd=xd), _ref())
        with core.backend("numpy"):
            b = ctrl.compute(0.0, TaskState(x=x, xd=xd), _ref())
        for field in ("e", "e_dot", "s", "xdd_star", "S_dot_star", "F"):
            # libm vs numpy's SIMD tanh/sin/cos: an ulp, amplified by cond(J_x) < 30
            np.testing.assert_allclose(
                getattr(a, field), getattr(b, field), rtol=1e-13, atol=1e-13, err_msg=field
            )
