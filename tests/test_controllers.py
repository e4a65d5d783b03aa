"""FL / SMC controllers and the fast single-state TaskModel.

TaskModel is checked against the batched reference implementation (rps3_mj.kinematics,
rps3_mj.dynamics) -- a second algorithm for the same quantities -- with Ixx != Iyy so that
errors in the (Ixx - Iyy) terms cannot hide.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rps3_mj import Params
from rps3_mj import dynamics as dyn
from rps3_mj import kinematics as kin
from rps3_mj.controllers import (
    FeedbackLinearization,
    FLGains,
    SlidingModeController,
    SMCGains,
    Switching,
    TaskModel,
    TaskState,
    matched_perturbation_bound,
)
from rps3_mj.trajectories import ReferenceSample

# Ixx != Iyy, non-paper geometry: every term of the model matters.
ASYM = Params(R=0.42, r=0.27, m_p=37.0, Ixx=3.0, Iyy=5.5, Izz=7.0)


def _states(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    x = np.column_stack([rng.uniform(-0.35, 0.35, n), rng.uniform(-0.35, 0.35, n),
                         rng.uniform(0.3, 0.7, n)])
    xd = rng.normal(0.0, [1.0, 1.0, 0.3], (n, 3))
    return x, xd


@pytest.mark.parametrize("params", [Params(), ASYM], ids=["paper", "asymmetric"])
def test_task_model_matches_reference_implementation(params: Params) -> None:
    rng = np.random.default_rng(4)
    x, xd = _states(rng, 40)
    tm = TaskModel(params)
    q, qd, qdd0 = kin.full_pose_accelerations(x, xd, np.zeros_like(x), params)
    S = kin.leg_rates(q, qd, params)
    J = kin.task_jacobian(q, params)
    Jd_xd = kin.leg_accelerations(q, qd, qdd0, params)
    Mt, Vt = dyn.reduced_model(q, S, params)
    for k in range(len(x)):
        m = tm.terms(x[k], xd[k])
        Mt_k, Vt_k = TaskModel.reduced(m)
        # kinematics: same closed-form quantities, so agreement to rounding (1e-12)
        np.testing.assert_allclose(m.q, q[k], atol=1e-12)
        np.testing.assert_allclose(m.qd, qd[k], atol=1e-12)
        np.testing.assert_allclose(m.S, S[k], atol=1e-12)
        np.testing.assert_allclose(m.J, J[k], atol=1e-12)
        np.testing.assert_allclose(m.Jd_xd, Jd_xd[k], atol=1e-11)
        # dynamics: the reference inverts the 6x6 J^-1, TaskModel solves a 3x3 system; the
        # difference is rounding amplified by cond(J^-1) (< 1e3 here): 1e-9 relative
        np.testing.assert_allclose(Mt_k, Mt[k], rtol=1e-9, atol=1e-9 * np.abs(Mt[k]).max())
        np.testing.assert_allclose(Vt_k, Vt[k], rtol=1e-9, atol=1e-9 * np.abs(Vt[k]).max())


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
        np.testing.assert_allclose(m.J @ xdd + m.Jd_xd, S_dot[k], rtol=1e-9,
                                   atol=1e-9 * np.abs(S_dot[k]).max())


def _ref() -> ReferenceSample:
    return ReferenceSample(x=np.array([0.05, -0.03, 0.52]), xd=np.array([0.2, -0.1, 0.05]),
                           xdd=np.array([-0.4, 0.3, 0.1]))


SMC = SMCGains(gamma=15.0, eta=2.0, beta=30.0, eps=(8.0, 8.0, 10.0), boundary=0.02)


@pytest.mark.parametrize("ctrl", [FeedbackLinearization(ASYM, FLGains.critically_damped(15.0)),
                                  SlidingModeController(ASYM, SMC)], ids=["fl", "smc"])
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


def test_error_laws() -> None:
    ref = _ref()
    state = TaskState(x=ref.x + [0.01, -0.02, 0.003], xd=ref.xd + [0.05, 0.0, -0.01])
    e = state.x - ref.x
    ed = state.xd - ref.xd
    fl = FeedbackLinearization(Params(), FLGains(kp=(100, 200, 300), kd=(20, 25, 30)))
    out = fl.compute(0.0, state, ref)
    np.testing.assert_allclose(out.xdd_star - ref.xdd,
                               -np.array([20, 25, 30]) * ed - np.array([100, 200, 300]) * e,
                               rtol=1e-14, atol=1e-14)
    assert np.all(np.isnan(out.s))
    for sw in Switching:
        g = SMCGains(gamma=15.0, eta=2.0, beta=30.0, eps=8.0, boundary=0.02, switching=sw)
        out = SlidingModeController(Params(), g).compute(0.0, state, ref)
        s = ed + 15.0 * e
        np.testing.assert_allclose(out.s, s, rtol=1e-14)
        # eq. 44 solved: e'' = -(eta+gamma) e' - beta e sw(s e) - eps sw(s), with
        # e sgn(s e) = |e| sgn(s) (exact for sign; the implemented form for the others)
        want = -(17.0) * ed - (30.0 * np.abs(e) + 8.0) * sw(s, np.full(3, 0.02))
        np.testing.assert_allclose(out.xdd_star - ref.xdd, want, rtol=1e-13, atol=1e-13)
        if sw is Switching.SIGN:
            np.testing.assert_allclose(
                want, -17.0 * ed - 30.0 * e * np.sign(s * e) - 8.0 * np.sign(s), rtol=1e-14)


def test_switching_functions() -> None:
    s = np.array([-1.0, -0.01, 0.0, 0.005, 0.5])
    w = np.full(5, 0.02)
    np.testing.assert_array_equal(Switching.SIGN(s, w), [-1, -1, 0, 1, 1])
    np.testing.assert_allclose(Switching.SATURATION(s, w), [-1, -0.5, 0, 0.25, 1])
    np.testing.assert_allclose(Switching.SIGMOID(s, w), np.tanh(s / 0.02))


@pytest.mark.parametrize("kwargs, match", [
    (dict(gamma=15.0, eta=2.0, beta=2.0, eps=8.0), "beta > eta"),
    (dict(gamma=15.0, eta=2.0, beta=20.0, eps=8.0), "beta >= eta \\* gamma"),
    (dict(gamma=0.0, eta=2.0, beta=30.0, eps=8.0), "gamma must be finite and > 0"),
    (dict(gamma=15.0, eta=-1.0, beta=30.0, eps=8.0), "eta must be finite and > 0"),
    (dict(gamma=15.0, eta=2.0, beta=30.0, eps=(8.0, 8.0)), "eps must be a scalar or 3"),
    (dict(gamma=15.0, eta=2.0, beta=30.0, eps=8.0, boundary=0.0), "boundary"),
])
def test_bad_smc_gains_raise(kwargs, match) -> None:
    with pytest.raises(ValueError, match=match):
        SMCGains(**kwargs)


def test_eps_must_exceed_perturbation_bound() -> None:
    with pytest.raises(ValueError, match="eps > f_m .* on Zc"):
        SlidingModeController(Params(), SMC, perturbation_bound=(1.0, 1.0, 12.0))
    c = SlidingModeController(Params(), SMC, perturbation_bound=(1.0, 2.0, 5.0))
    np.testing.assert_allclose(c.margin, [8.0, 4.0, 2.0])
    assert c.describe()["eps_margin"] == [8.0, 4.0, 2.0]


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
    np.testing.assert_allclose(matched_perturbation_bound(ASYM, x, xd, d),
                               np.abs(f).max(axis=0), rtol=1e-9)


def test_reaching_time_bound_formula() -> None:
    c = SlidingModeController(Params(), SMC)
    s0 = np.array([1.0, -0.5, 0.01])
    # t_r = ln((|s0| + eps/eta) / (Phi + eps/eta)) / eta; 0 inside the layer
    want = [math.log((1.0 + 4.0) / (0.02 + 4.0)) / 2.0,
            math.log((0.5 + 4.0) / (0.02 + 4.0)) / 2.0, 0.0]
    np.testing.assert_allclose(c.reaching_time_bound(s0), want, rtol=1e-14)
    assert np.all(np.isinf(c.reaching_time_bound(s0, f_m=(9.0, 9.0, 11.0))))
